"""Simulated force-sensing wrist: the Scheinman "Maltese cross" of Fig 4.

Raibert & Craig (1981), Fig 4 and the experiments section: one strain gauge on
each of the 16 faces of the cross webbing, operated as 8 voltage-divider pairs
that measure the 6-axis wrench in the hand frame {H}.  This module is a pure
numeric model (no I/O, no clocks): a wrench in, 8 raw ADC counts out.

Geometry.  Four webs leave the central hub along +x, +y, -x, -y of the sensor
frame ({H} with z normal to the plane of motion), at load radius R
(``hub_radius``).  Each web has two gauge pairs: one for bending in the x-y
plane (the web's tangential load, gauges 1, 3, 5, 7 in Craig's 1-based
numbering) and one for bending out of the plane (its z load, gauges 2, 4, 6,
8).  The flexured outer ends release the radial load, so a wrench on the hub
is shared by the webs as

    tangential load on web i   f_t,i = (t_i . F_xy) / 2 + Mz / (4 R)
    z load on web i            f_z,i = Fz / 4 + (u_i,y Mx - u_i,x My) / (2 R)

(u_i the web's radial direction, t_i = z x u_i).  The nominal sensitivity is
that share times one gauge gain per bending plane, so its pseudo-inverse has
the classic sparse pattern (Craig, Introduction to Robotics): Fx from gauges
3, 7; Fy from 1, 5; Fz from 2, 4, 6, 8; Mx from 4, 8; My from 2, 6; Mz from
1, 3, 5, 7.  In code gauges are 0-based: Craig's gauge k is index k - 1.

Raw counts (one sample):

    g = clip(round(midscale + bias + (I + X) diag(1 + e) S_nominal (w + w_hand) + n))

with X the cross-talk (off-diagonal, ~1 %), e the per-gauge gain error
(~2 %), bias ~ +/-50 counts, n Gaussian noise (~1.5 counts RMS), rounding
half-up to the ADC's integer counts and clipping at 0 .. 2**adc_bits - 1.

Gauge gains are chosen so that the worst corner of the full-scale box (every
axis at +/- full scale at once, worst signs) plus the largest bias uses
``range_use`` (default 70 %) of the half range around midscale: the wrist's
whole full-scale range is usable, saturation is reachable with overloads.  A
single axis at full scale uses less (Fx alone ~30 %, Mx alone ~56 %).

Sign convention (notes/common.md): the wrench is the SENSED one, the wrench
the wrist applies to the hand, in the sensor frame.  The hand's own weight
(``hand_weight``, default on) therefore adds w_hand = -(m g d, r x m g d)
with d the gravity direction in the sensor frame (default -z, so Fz = +m g)
and r the hand's centre of mass (its small x, y offset gives Mx, My).  It is
constant, so a fit with known external loads folds it into the bias, and a
tare removes it from a calibration made without the hand.

Bus limit: the wrist frame carries 12-bit unsigned counts, so ``adc_bits``
is validated to 4..12.
"""
from __future__ import annotations

import math
from dataclasses import dataclass
from typing import Annotated

import numpy as np

from hybrid_hil.drivers.config import NON_NEGATIVE, POSITIVE, Range, check_fields
from hybrid_hil.drivers.wrist_design import (AXES, DESIGN, N_GAUGES, SPARSITY,  # noqa: F401 - the design's
                                           load_share, nominal_sensitivity)                # facts, shared

_NOISE_BLOCK = 512          # samples of 8 gauges pre-drawn per refill


@dataclass(frozen=True)
class WristParams:
    """Parameters of the simulated Maltese-cross wrist (Fig 4)."""

    seed: Annotated[int, NON_NEGATIVE] = 0
    """Seeds the true matrices (cross-talk, gain error, bias) and the noise."""
    adc_bits: Annotated[int, Range(ge=4, le=12)] = DESIGN.adc_bits
    """ADC width; counts are 0 .. 2**adc_bits - 1, midscale 2**(adc_bits-1).  <= 12 (bus frame)."""
    full_scale: Annotated[tuple[float, ...], Range(gt=0, n=6)] = DESIGN.full_scale
    """Full scale per axis (Fx, Fy, Fz in N; Mx, My, Mz in N*m)."""
    range_use: Annotated[float, Range(gt=0, lt=1)] = DESIGN.range_use
    """Fraction of the half range used by the worst full-scale corner plus the largest bias."""
    hub_radius: Annotated[float, POSITIVE] = DESIGN.hub_radius
    """R, the radius at which the webs carry the hub's load, m (sets the force/moment mix)."""
    crosstalk: Annotated[float, NON_NEGATIVE] = 0.01
    """RMS of the off-diagonal gauge cross-talk X (fraction)."""
    gain_error: Annotated[float, Range(ge=0, lt=0.2)] = 0.02
    """RMS of the per-gauge gain error e (fraction)."""
    bias_range: Annotated[float, NON_NEGATIVE] = DESIGN.bias_range
    """Gauge bias drawn uniformly in +/- bias_range, counts."""
    noise_rms: Annotated[float, NON_NEGATIVE] = 1.5
    """Gaussian noise per gauge and sample, counts RMS (before quantization)."""
    hand_weight: bool = True
    """Add the hand's constant weight to every sensed wrench."""
    hand_mass: Annotated[float | None, NON_NEGATIVE] = None
    """Mass of the hand beyond the sensor, kg.  None: the plant's hand M3 (PlantParams, the one
    value); the rig's config (sim_node/config.py) sets it from its plant's M3."""
    hand_com: Annotated[tuple[float, ...], Range(n=3)] = DESIGN.hand_com
    """Hand's centre of mass in the sensor frame, m."""
    gravity_dir: Annotated[tuple[float, ...], Range(n=3)] = (0.0, 0.0, -1.0)
    """Direction of gravity in the sensor frame (normalized here)."""
    gravity: Annotated[float, NON_NEGATIVE] = 9.81
    """g, m/s^2."""

    def __post_init__(self) -> None:
        check_fields(self)
        half = 2 ** (self.adc_bits - 1)
        if self.bias_range >= self.range_use * half:
            raise ValueError(f"bias_range: {self.bias_range} counts leaves no signal range "
                             f"(range_use * half range = {self.range_use * half})")
        if math.hypot(*self.gravity_dir) == 0.0:
            raise ValueError(f"gravity_dir: expected a non-zero 3-vector, got {self.gravity_dir}")

    @property
    def counts_max(self) -> int:
        return 2 ** self.adc_bits - 1

    @property
    def midscale(self) -> int:
        return 2 ** (self.adc_bits - 1)


def _true_parts(params: WristParams) -> tuple[np.ndarray, np.ndarray]:
    """(S_true 8x6, bias 8) drawn deterministically from params.seed."""
    rng = np.random.default_rng(np.random.SeedSequence(params.seed).spawn(2)[0])
    x = rng.normal(0.0, params.crosstalk, (N_GAUGES, N_GAUGES)) if params.crosstalk > 0 \
        else np.zeros((N_GAUGES, N_GAUGES))
    np.fill_diagonal(x, 0.0)
    e = rng.normal(0.0, params.gain_error, N_GAUGES) if params.gain_error > 0 else np.zeros(N_GAUGES)
    bias = rng.uniform(-params.bias_range, params.bias_range, N_GAUGES) if params.bias_range > 0 \
        else np.zeros(N_GAUGES)
    s = (np.eye(N_GAUGES) + x) @ np.diag(1.0 + e) @ nominal_sensitivity(params)
    return s, bias


def hand_mass(params: WristParams) -> float:
    """The hand's mass, kg: ``params.hand_mass``, or the plant's M3 when None (one value)."""
    if params.hand_mass is not None:
        return float(params.hand_mass)
    from hybrid_hil.sim_node.plant import PlantParams
    return float(PlantParams.M3)


def hand_wrench(params: WristParams) -> np.ndarray:
    """The hand weight's share of the sensed wrench: -(m g d, r x m g d); zeros if off."""
    mass = hand_mass(params)
    if not params.hand_weight or mass == 0.0:
        return np.zeros(6)
    d = np.asarray(params.gravity_dir, float)
    f = mass * params.gravity * d / np.linalg.norm(d)
    m = np.cross(np.asarray(params.hand_com, float), f)
    return 0.0 - np.concatenate([f, m])     # 0.0 - x: no negative zeros


class WristSensor:
    """The simulated wrist: a sensed wrench in, 8 raw gauge counts out (one sample per call).

    Both ``counts`` and ``counts_from_planar`` draw from the same seeded noise
    stream, 8 numbers per sample, so mixing them keeps runs reproducible.
    """

    def __init__(self, params: WristParams = WristParams()) -> None:
        self.params = params
        self._s, self._bias = _true_parts(params)
        self._hand = hand_wrench(params)
        self._base = params.midscale + self._bias + self._s @ self._hand   # no-load reading
        self._lo, self._hi = 0, params.counts_max
        # plain-float copies for the per-cycle path
        self._base_l = [float(v) for v in self._base]
        self._sx_l = [float(v) for v in self._s[:, 0]]
        self._sy_l = [float(v) for v in self._s[:, 1]]
        self._stuck: list[int | None] = [None] * N_GAUGES
        self._stuck_arr = np.full(N_GAUGES, -1, dtype=np.int64)
        """The stuck gauges as the node's compiled SYNC answer reads them (-1: free)."""
        self._any_stuck = False
        self.reseed(params.seed)

    # --- truth, for checking a calibration ------------------------------------------------
    def true_sensitivity(self) -> np.ndarray:
        """S_true (8x6): (I + X) diag(1 + e) S_nominal, counts per N or N*m."""
        return self._s.copy()

    def true_bias(self) -> np.ndarray:
        """b_true (8,): the reading at zero TOTAL wrench, midscale + bias, counts."""
        return self.params.midscale + self._bias

    def true_calibration(self) -> np.ndarray:
        """C_true = pinv(S_true) (6x8): total wrench = C (g - true_bias()) without noise or clipping."""
        return np.linalg.pinv(self._s)

    def hand_wrench(self) -> np.ndarray:
        """The constant hand-weight wrench added to every input wrench (zeros if off)."""
        return self._hand.copy()

    def true_no_load_counts(self) -> np.ndarray:
        """Noise-free reading with no external load: true_bias() + S_true hand_wrench().

        This is the bias a fit with known external loads (or a tare) should find.
        """
        return self._base.copy()

    # --- noise stream ---------------------------------------------------------------------
    def reseed(self, seed: int) -> None:
        """Restart the noise stream from ``seed`` (the true matrices stay those of params.seed)."""
        self._rng = np.random.default_rng(np.random.SeedSequence(seed).spawn(2)[1])
        self._buf = np.zeros(0)
        """The pre-drawn noise, counts (an array: the node's compiled SYNC answer reads it too)."""
        self._k = 0

    def _refill(self) -> None:
        sigma = self.params.noise_rms
        if sigma > 0:
            self._buf = self._rng.standard_normal(N_GAUGES * _NOISE_BLOCK) * sigma
        else:
            self._buf = np.zeros(N_GAUGES * _NOISE_BLOCK)
        self._k = 0

    # --- faults ---------------------------------------------------------------------------
    def stuck(self, index: int, value: int | None) -> None:
        """Freeze gauge ``index`` (0-based) at ``value`` counts; None releases it."""
        if not (isinstance(index, int) and 0 <= index < N_GAUGES):
            raise ValueError(f"stuck: gauge index must be 0..7, got {index!r}")
        if value is not None:
            if isinstance(value, bool) or not isinstance(value, (int, np.integer)) \
                    or not self._lo <= value <= self._hi:
                raise ValueError(f"stuck: value must be an integer 0..{self._hi} or None, got {value!r}")
            value = int(value)
        self._stuck[index] = value
        self._stuck_arr[index] = -1 if value is None else value
        self._any_stuck = any(v is not None for v in self._stuck)

    # --- sampling -------------------------------------------------------------------------
    def counts(self, wrench6) -> np.ndarray:
        """One sample of the 8 raw counts (int64, shape (8,)) for the sensed wrench (Fx..Mz)."""
        w = np.asarray(wrench6, dtype=float)
        if w.shape != (6,):
            raise ValueError(f"counts: wrench must have shape (6,), got {w.shape}")
        if not np.all(np.isfinite(w)):
            raise ValueError("counts: wrench is not finite")
        if self._k + N_GAUGES > len(self._buf):
            self._refill()
        k = self._k
        self._k = k + N_GAUGES
        v = self._base + self._s @ w + self._buf[k:k + N_GAUGES]
        g = np.clip(np.floor(v + 0.5), self._lo, self._hi).astype(np.int64)
        if self._any_stuck:
            for i, s in enumerate(self._stuck):
                if s is not None:
                    g[i] = s
        return g

    def samples(self, wrench6, n: int) -> np.ndarray:
        """n consecutive samples (n x 8) for one constant wrench: what a calibration averages."""
        if n < 1:
            raise ValueError(f"samples: n must be >= 1, got {n}")
        return np.stack([self.counts(wrench6) for _ in range(n)])

    def counts_from_planar(self, fx_h: float, fy_h: float) -> tuple[int, ...]:
        """Per-cycle path: the 8 counts for the planar sensed force (^H Fx, ^H Fy), N.

        Same model and noise stream as ``counts((fx, fy, 0, 0, 0, 0))``, in plain floats.
        """
        if self._k + N_GAUGES > len(self._buf):
            self._refill()
        k = self._k
        self._k = k + N_GAUGES
        lo, hi = self._lo, self._hi
        floor = math.floor
        out = [lo if q < lo else hi if q > hi else q
               for q in [floor(b + sx * fx_h + sy * fy_h + e + 0.5)
                         for b, sx, sy, e in zip(self._base_l, self._sx_l, self._sy_l, self._buf[k:k + N_GAUGES].tolist())]]
        if self._any_stuck:
            for i, s in enumerate(self._stuck):
                if s is not None:
                    out[i] = s
        return tuple(out)
