"""Adaptive stages: what the controller cannot know about the rig, estimated online, and a schedule on it.

    stiffness     the contact stiffness along each force DOF of {C}, estimated from the sensed
                  force and the hand position there; 15b's Kfp scheduled on it   (hook schedule)

The controller's model of the rig (``params.model``, ``RigModel``) gives the PRIOR contact
stiffness, K0 = Kw Kr / (Kw + Kr) (the wrist and surface springs in series); the truth of a run
(``--set sim.plant.Kr=3e6``) may differ by a factor of 3 either way.  Along a force DOF j of {C},
with the surface still, the sensed force and the hand position the encoders give move together,

    F_j = K (x_j - x_surface)          so        dF_j = K dx_j,

so K is the ratio of their changes.  Both are band-passed alike (a first-order washout at
``highpass_hz`` takes out the unknown surface offset and the preload; two first-order low-passes
at ``lowpass_hz`` take out the sensor noise and the wrist-hand mode of eq 18, where F / x is not
K), and K is estimated as sqrt(S_ff / S_xx) over an exponentially forgetting window of
``memory_s`` (the geometric-mean regression: both signals carry noise, the 1 um encoder quantum
and the gauge noise; the least-squares slope of either on the other is biased towards its own
noise).  While the surface moves (the surface-velocity estimate ``c.v_s`` of the damping stage
beyond ``speed_gate``; Fig 8's table) dF = K (dx - dx_surface) does not give K, and the estimate
is frozen; it is frozen too out of contact (F below ``min_force``) and until the band-passed
position has moved ``min_motion`` RMS (the estimate stays at the prior: the nominal gains).

Schedule.  The force loop's gain from 15b's torque to the sensed force grows with K (above the
contact mode, F / tau ~ K / (m s^2)), so on a stiffer surface the same Kfp crosses over higher,
into the wrist-hand mode (~400 Hz at Kr 3e6), where the sampled loop's lag makes it a limit cycle.
With K above K0 (1 + ``deadband``), 15b's Kfp is scaled by ((1 + deadband) K0 / K)^``exponent``
(at least ``min_scale``); never raised (a softer surface keeps the nominal gains).

Per cycle: plain float arithmetic on preallocated lists, no allocation.  Why it exists and what
it measured: docs/controller.md.
"""
from __future__ import annotations

import math
from dataclasses import dataclass

from hybrid_hil.hil.control.params import check_pos
from hybrid_hil.hil.control.stages import Stage, StageParams


@dataclass(frozen=True)
class StiffnessParams(StageParams):
    highpass_hz: float = 0.5
    """Corner of the first-order washout on F and x, Hz."""
    lowpass_hz: float = 10.0
    """Corner of each of the two first-order low-passes on F and x, Hz."""
    memory_s: float = 1.0
    """Time constant of the exponentially forgetting sums, s."""
    min_motion: float = 1.5e-6
    """RMS of the band-passed position over the memory, m, below which the estimate does not move."""
    speed_gate: float = 0.001
    """|surface-velocity estimate| along the DOF, m/s, above which the estimate is frozen."""
    gate_hold_s: float = 0.2
    """The estimate stays frozen this long after the surface-velocity estimate is back inside the gate, s."""
    min_force: float = 0.5
    """|F| along the DOF, N, below which (out of contact, the approach) the estimate is frozen."""
    min_ratio: float = 0.3
    """The estimate stays in [min_ratio, max_ratio] x the model's contact stiffness."""
    max_ratio: float = 4.0
    deadband: float = 0.2
    """Kfp keeps its value while K <= (1 + deadband) K0."""
    exponent: float = 2.0
    """Kfp x ((1 + deadband) K0 / K)^exponent above the deadband (0: estimate only, no schedule)."""
    min_scale: float = 0.3
    """The smallest Kfp scale."""

    def __post_init__(self) -> None:
        super().__post_init__()
        check_pos(self, "highpass_hz", "lowpass_hz", "memory_s", "min_motion", "speed_gate", "min_force",
                  "min_ratio", "max_ratio", "min_scale")
        check_pos(self, "deadband", "exponent", "gate_hold_s", zero_ok=True)
        if self.highpass_hz >= self.lowpass_hz:
            raise ValueError(f"lowpass_hz: must be above highpass_hz ({self.highpass_hz!r}), got {self.lowpass_hz!r}")
        if not self.min_ratio <= 1.0 <= self.max_ratio:
            raise ValueError(f"max_ratio: min_ratio <= 1 <= max_ratio needed, got {self.min_ratio!r}, "
                             f"{self.max_ratio!r}")
        if self.min_scale > 1.0:
            raise ValueError(f"min_scale: must be <= 1, got {self.min_scale!r}")


class ContactStiffness(Stage):
    """Online estimate of the contact stiffness along each force DOF, and 15b's Kfp scheduled on it.

    ``k`` (per task DOF; the prior along position DOFs) and ``scale`` (the last Kfp scale) are
    what it publishes; ``excited`` says per DOF whether the estimate has left the prior.
    """

    Params = StiffnessParams

    def __init__(self, *a) -> None:
        super().__init__(*a)
        p, dt, n = self.p, self.dt, self.n
        self.k0 = float(self.model.contact_stiffness)
        self._kmin, self._kmax = p.min_ratio * self.k0, p.max_ratio * self.k0
        self._kref = (1.0 + p.deadband) * self.k0
        self._ah = 1.0 - math.exp(-2.0 * math.pi * p.highpass_hz * dt)
        self._al = 1.0 - math.exp(-2.0 * math.pi * p.lowpass_hz * dt)
        self._lam = math.exp(-dt / p.memory_s)
        # mean square over the memory: S_xx (1 - lam); the excitation threshold on S_xx itself
        self._sxx_min = p.min_motion * p.min_motion / (1.0 - self._lam)
        self._idx = ()
        # per DOF: washout states, two low-pass states each, the sums (preallocated)
        self._hf = [0.0] * n
        self._hx = [0.0] * n
        self._f1 = [0.0] * n
        self._f2 = [0.0] * n
        self._x1 = [0.0] * n
        self._x2 = [0.0] * n
        self._sff = [0.0] * n
        self._sxx = [0.0] * n
        self._sfx = [0.0] * n
        self.k = [self.k0] * n
        self.excited = [False] * n
        self.scale = 1.0
        self._kfp = [0.0] * n
        self._hold_n = int(round(p.gate_hold_s / dt))
        self._gate = [0] * n

    def bind(self, law) -> None:
        super().bind(law)
        self._idx = tuple(j for j in range(self.n) if law.s[j])

    def reset(self, c) -> None:
        n = self.n
        for j in range(n):
            self._hf[j] = float(c.f_c[j])
            self._hx[j] = float(c.x_c[j])
            self._f1[j] = self._f2[j] = self._x1[j] = self._x2[j] = 0.0
            self._sff[j] = self._sxx[j] = self._sfx[j] = 0.0
            self.k[j] = self.k0
            self.excited[j] = False
            self._gate[j] = 0
        self.scale = 1.0

    def schedule(self, c) -> None:
        f_c, x_c, vs = c.f_c, c.x_c, c.v_s
        ah, al, lam = self._ah, self._al, self._lam
        hf, hx, f1, f2, x1, x2 = self._hf, self._hx, self._f1, self._f2, self._x1, self._x2
        sff, sxx, sfx, k = self._sff, self._sxx, self._sfx, self.k
        p = self.p
        kmax = self.k0
        for j in self._idx:
            f = f_c[j]
            x = x_c[j]
            moving = vs is not None and not -p.speed_gate < vs[j] < p.speed_gate
            if moving or -p.min_force < f < p.min_force:
                # the surface moves (or no contact): restart the band-pass from here, hold the sums
                if moving:
                    self._gate[j] = self._hold_n
                hf[j], hx[j] = f, x
                f1[j] = f2[j] = x1[j] = x2[j] = 0.0
            elif self._gate[j]:
                self._gate[j] -= 1
                hf[j], hx[j] = f, x
            else:
                hf[j] += ah * (f - hf[j])
                hx[j] += ah * (x - hx[j])
                f1[j] += al * (f - hf[j] - f1[j])
                x1[j] += al * (x - hx[j] - x1[j])
                f2[j] += al * (f1[j] - f2[j])
                x2[j] += al * (x1[j] - x2[j])
                fb, xb = f2[j], x2[j]
                sff[j] = lam * sff[j] + fb * fb
                sxx[j] = lam * sxx[j] + xb * xb
                sfx[j] = lam * sfx[j] + fb * xb
                if sxx[j] > self._sxx_min and sfx[j] > 0.0:
                    est = math.sqrt(sff[j] / sxx[j])
                    k[j] = self._kmin if est < self._kmin else (self._kmax if est > self._kmax else est)
                    self.excited[j] = True
            if k[j] > kmax:
                kmax = k[j]
        if p.exponent > 0.0 and kmax > self._kref:
            s = (self._kref / kmax) ** p.exponent
            s = p.min_scale if s < p.min_scale else s
        else:
            s = 1.0
        self.scale = s
        if s < 1.0:
            out, kfp = self._kfp, c.kfp
            for i in range(self.n):
                out[i] = kfp[i] * s
            c.kfp = out
