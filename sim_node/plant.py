r"""The simulated 2-DOF arm, wrist, hand and reaction surface: eqs (5)-(11) (a pure model).

No I/O and no clock: ``ArmPlant.advance(tau, duration)`` integrates the model
over ``duration`` simulated seconds with the joint forces held (zero-order hold).

Model and derivation
--------------------
Coordinates: arm joints q = (q1 rad, q2 m), and the hand position p in the base
frame {B} (inertial coordinates, so the hand's kinetic energy has no q terms).
The hand is the point mass M3, tied to the arm tip Lambda(q) (drivers/arm.py,
eq 10) by the isotropic wrist spring Kw; its deflection in {H} is
w = R(q1)^T (p - Lambda(q)).  One Lagrangian

    L = 1/2 Ia(q2) q1d^2 + 1/2 M2 q2d^2 + 1/2 M3 |pd|^2
        - 1/2 Kw |p - Lambda(q)|^2 - 1/2 Kr max(delta, 0)^2,

with delta = p . d - x_r(t) the penetration into the surface (sim_node/surface.py,
eq 9), gives, with the friction B_i of eq (11) and actuator forces tau_i:

    Ia q1dd = tau1 + B1 + J1(q) . Kw (p - Lambda) - Ia'(q2) q1d q2d            (5)
    M2 q2dd = tau2 + B2 + J2(q) . Kw (p - Lambda) + 1/2 Ia'(q2) q1d^2          (6)
    M3 pdd  = -Kw (p - Lambda) - Kr max(delta, 0) d                          (7)-(8)

J1, J2 are the columns of J = dLambda/dq.  Because p - Lambda = R w,
J1 . R w = q2 w2 + l w1 and J2 . R w = w1: the coupling terms are exactly
q2 Kw w2 + l Kw w1 of eq (5) and Kw w1 of eq (6).  Ia is the arm's share of eq (5)'s
I1 (below); with the hand's M3 (q2^2 + l^2) it is eq (5)'s I1.  The Ia' terms are the
Coriolis/centrifugal terms of the configuration-dependent inertia, which the
paper leaves out.  With the arm still (R, Lambda constant), M3 wdd = R^T M3 pdd
gives M3 w1dd = -Kw w1 - f_x cos q1 and M3 w2dd = -Kw w2 + f_x sin q1 for the
default surface (d = +X, f_x = Kr delta): eqs (7)-(8).  With the joints held
and the hand in contact the hand oscillates at sqrt((Kr + Kw)/M3)/2pi: eq (18).

Reading of the paper's parameters: I1(q2) = 3.98 - 5.25 q2 + 6.47 q2^2 is, as eq (5)
writes it, the WHOLE joint-1 inertia, the hand included.  The hand's M3 is carried by
its own coordinates p, where it contributes M3 |d Lambda/d q1|^2 = M3 (q2^2 + l^2) to
joint 1 (exactly, with a rigid wrist), so the arm's own share in the Lagrangian is

    Ia(q2) = I1(q2) - M3 (q2^2 + l^2)  = (3.98 - M3 l^2) - 5.25 q2 + (6.47 - M3) q2^2

(``PlantParams.arm_I1``); with the wrist stiff, joint 1 then feels eq (5)'s I1(q2).  In
the same way M2 is the prismatic inertia of the arm alone and the hand rides along, so
the radial inertia is eq (6)'s M2 + M3.  M1 (14.7 kg) enters no equation and is not a
parameter here.

Sensed force (common.md): the force the wrist applies to the hand, in {H}:
^H F = -Kw w = Kw R^T (Lambda - p).  In static contact it equals the push of the
hand on the surface.

Friction, eq (11): B_i = -sgn(qd_i) min(tau_s,i, |tau_i|) for small qd_i, -sgn(qd_i) tau_c,i
otherwise; "small" is the band |hand speed| < stick_band (q1: stick_band / sqrt(q2^2 + l^2)
rad/s, q2: stick_band m/s).  With F_i the net generalized force on the joint without
friction (tau_i + J_i . Kw (p - Lambda) + the Ia' term), per step (exact, Karnopp-style):

- at rest (stuck, velocity exactly 0): the joint stays at rest while |tau| <= tau_s (the
  friction is -F_i, bounded by tau_s and by the applied force: min(tau_s, |tau|)); this
  holds at any step size.  Beyond, it breaks away with the static level tau_s opposing.
- sliding inside the band: the friction is the static level tau_s against the motion;
  outside the band the Coulomb level tau_c (plus the optional viscous b_i qd_i).  (Read
  word for word, eq (11) would give min(tau_s, |tau|) here too: ``band_sliding =
  "bounded"``; then a joint with no applied force coasts at its in-band speed, and the
  paper preset's Fig 7 overshoots 47-87 % even noise-free: docs/rig.md.)
- a sliding joint whose velocity would reach zero within the step comes to rest there
  (the friction needed is at most its level); if then |tau| > tau_s it turns round for the
  rest of the step, otherwise it sticks.  No step ever applies more friction than its
  level: there is no impulsive stop.

What |tau| reads (``FrictionParams.stick_force``): "net" (default) the net force F_i, so
the friction is always within its level; "actuator" the actuator's tau_i alone (the
paper's "tau = actuator torque"): then a stuck joint also holds any wrist load while its
actuator is below tau_s.  A joint with tau_s = tau_c = 0 is frictionless (viscous only).

Integration: fixed-step semi-implicit (symplectic) Euler.  ``step_hz``
(48 kHz) is the slowest integration rate allowed; a plant built for a control
rate (``ArmPlant(..., tick_hz=rate)``, as the node builds it) takes
n = ceil(step_hz / rate) steps of exactly 1 / (n rate) per control period, so
every servo rate runs on a whole number of steps per tick (48 kHz itself at
60, 80, 120 and 1000 Hz; 700 Hz runs 69 steps of 1/48300 s).  ``step_hz`` is
refused at load when h = 1/step_hz would leave the stiffest mode,
omega_max = sqrt((Kw + Kr)/M3 + Kw/M2), at omega_max h > 0.5 (symplectic Euler
is stable to omega h < 2; 0.5 keeps its frequency error, ~(omega h)^2/24,
near 1 %), or above 10 MHz (a tick would cost 10^4 steps and more).  Forces
at step k use positions and velocities at k; velocities are updated first and
positions with the new velocities, so the undamped 272.5 Hz mode of eq (18)
(omega h = 0.036) keeps its amplitude (no numerical damping; frequency error
~(omega h)^2/24).  Within one kernel call the surface moves linearly; advance()
cuts calls at the scenario's velocity jumps and into chords for sinusoids.
The kernel is compiled by numba on its first call (cached on disk), and is the
same code in pure Python under NUMBA_DISABLE_JIT=1.
"""
from __future__ import annotations

import math
from dataclasses import dataclass, field
from typing import Annotated, NamedTuple

import numpy as np
from numba import njit

from hybrid_hil.drivers.config import NON_NEGATIVE, POSITIVE, Range, check_fields
from hybrid_hil.drivers.arm import ArmGeometry, hand_position, inverse_kinematics, jacobian
from hybrid_hil.sim_node.surface import SurfaceScenario


# ---------------------------------------------------------------------------------- params
MAX_OMEGA_H = 0.5
"""Largest omega_max * h accepted (symplectic Euler is stable below 2)."""
MAX_STEP_HZ = 10_000_000


def steps_per_tick(step_hz: int, tick_hz: float) -> int:
    """n = ceil(step_hz / tick_hz): integration steps in one control period (>= 1)."""
    if not (math.isfinite(tick_hz) and tick_hz > 0.0):
        raise ValueError(f"tick_hz: must be finite and > 0, got {tick_hz!r}")
    return max(1, math.ceil(step_hz / tick_hz - 1e-9))


@dataclass(frozen=True)
class FrictionParams:
    """Joint friction of eq (11), per joint (q1 N*m, q2 N); Appendix A defaults."""

    tau_c: Annotated[tuple[float, ...], Range(ge=0.0, n=2)] = (5.00, 3.5)
    """Coulomb (sliding) friction."""
    tau_s: Annotated[tuple[float, ...], Range(ge=0.0, n=2)] = (5.75, 4.6)
    """Static (breakaway) friction, >= tau_c."""
    viscous: Annotated[tuple[float, ...], Range(ge=0.0, n=2)] = (0.0, 0.0)
    """Viscous coefficient (N*m*s/rad, N*s/m), not in the paper."""
    stick_band: Annotated[float, NON_NEGATIVE] = 1e-3
    """Hand speed of eq (11)'s "small qdot" band, m/s (q1: divided by the radius): inside it the
    friction level is tau_s, outside tau_c."""
    stick_force: str = "net"
    """What eq (11)'s |tau| reads for the stick decision: "net" (the net generalized force on the
    joint, actuator + wrist + inertial: friction never exceeds tau_s) or "actuator" (the
    actuator's tau alone, the paper's word: a stuck joint also holds any wrist load)."""

    band_sliding: str = "static"
    """The friction on a joint SLIDING inside the band: "static" (default) the level tau_s, or
    "bounded" min(tau_s, |tau|) read literally (a joint with no applied force then coasts)."""

    def __post_init__(self) -> None:
        check_fields(self)
        if any(s < c for s, c in zip(self.tau_s, self.tau_c)):
            raise ValueError(f"tau_s: must be >= tau_c {self.tau_c!r}, got {self.tau_s!r}")
        if self.band_sliding not in ("static", "bounded"):
            raise ValueError(f"band_sliding: must be 'static' or 'bounded', got {self.band_sliding!r}")
        if self.stick_force not in ("net", "actuator"):
            raise ValueError(f"stick_force: must be 'net' or 'actuator', got {self.stick_force!r}")


NO_FRICTION = FrictionParams(tau_c=(0.0, 0.0), tau_s=(0.0, 0.0))


@dataclass(frozen=True)
class PlantParams:
    """Arm, wrist, hand and surface constants (Appendix A defaults)."""

    geometry: ArmGeometry = field(default_factory=ArmGeometry)
    """Link offset l (0.153 m): the simulator's truth."""
    I1_coeffs: Annotated[tuple[float, ...], Range(n=3)] = (3.98, -5.25, 6.47)
    """I1(q2) = c0 + c1 q2 + c2 q2^2, kg*m^2: eq (5)'s whole joint-1 inertia, the hand included
    (the arm's own share is I1 - M3 (q2^2 + l^2): ``arm_I1``)."""
    M2: Annotated[float, POSITIVE] = 6.68
    """Prismatic inertia of the arm without the hand, kg (eq 6 divides by M2 + M3)."""
    M3: Annotated[float, POSITIVE] = 0.58
    """Hand mass, kg: the one value (the wrist's hand weight takes it, sim_node/config.py)."""
    Kw: Annotated[float, POSITIVE] = 8e5
    """Wrist (force sensor) stiffness, N/m, isotropic in the plane."""
    Kr: Annotated[float, NON_NEGATIVE] = 9e5
    """Reaction-surface stiffness, N/m (eq 9)."""
    friction: FrictionParams = field(default_factory=FrictionParams)
    step_hz: Annotated[int, POSITIVE] = 48000
    """Slowest integration rate, Hz: each control period takes ceil(step_hz / rate) equal steps."""

    def __post_init__(self) -> None:
        check_fields(self)
        c0, c1, c2 = self.I1_coeffs
        # I1 must stay > 0 for every extension q2 >= 0.
        if c2 < 0.0 or (c2 == 0.0 and c1 < 0.0):
            raise ValueError(f"I1_coeffs: I1(q2) turns negative for large q2, got {self.I1_coeffs!r}")
        q2min = -c1 / (2.0 * c2) if c2 > 0.0 and c1 < 0.0 else 0.0
        if c0 + c1 * q2min + c2 * q2min * q2min <= 0.0:
            raise ValueError(f"I1_coeffs: I1(q2) must be > 0 for q2 >= 0, got {self.I1_coeffs!r}")
        # the arm's own share I1 - M3 (q2^2 + l^2) must stay > 0 too (the hand cannot outweigh eq 5)
        a0, a1, a2 = self.arm_I1_coeffs()
        q2min = -a1 / (2.0 * a2) if a2 > 0.0 and a1 < 0.0 else 0.0
        if a2 < 0.0 or (a2 == 0.0 and a1 < 0.0) or a0 + a1 * q2min + a2 * q2min * q2min <= 0.0:
            raise ValueError(f"I1_coeffs: I1(q2) - M3 (q2^2 + l^2), the arm without the hand, must be > 0 "
                             f"for q2 >= 0 (M3 = {self.M3!r}), got {self.I1_coeffs!r}")
        w_max = self.max_mode_rad_s()
        if w_max / self.step_hz > MAX_OMEGA_H:
            raise ValueError(f"step_hz: {self.step_hz} Hz is too slow for the stiffest mode "
                             f"(sqrt((Kw + Kr)/M3 + Kw/M2) = {w_max:.4g} rad/s needs >= "
                             f"{math.ceil(w_max / MAX_OMEGA_H):d} Hz for a stable, accurate integration)")
        if self.step_hz > MAX_STEP_HZ:
            raise ValueError(f"step_hz: {self.step_hz} Hz above the {MAX_STEP_HZ:d} Hz this integrator runs "
                             f"(10^4 steps or more per control tick)")

    def max_mode_rad_s(self) -> float:
        """An upper bound of the plant's stiffest mode, rad/s: sqrt((Kw + Kr)/M3 + Kw/M2)."""
        return math.sqrt((self.Kw + self.Kr) / self.M3 + self.Kw / self.M2)

    def I1(self, q2: float) -> float:
        """Eq (5)'s I1(q2): the whole joint-1 inertia, the hand (as if rigid) included, kg*m^2."""
        c0, c1, c2 = self.I1_coeffs
        return c0 + q2 * (c1 + c2 * q2)

    def arm_I1_coeffs(self) -> tuple[float, float, float]:
        """(c0, c1, c2) of the arm's own share I1(q2) - M3 (q2^2 + l^2)."""
        c0, c1, c2 = self.I1_coeffs
        l = self.geometry.link_offset
        return (c0 - self.M3 * l * l, c1, c2 - self.M3)

    def arm_I1(self, q2: float) -> float:
        """The arm's own joint-1 inertia (the hand is carried by its own coordinates), kg*m^2."""
        c0, c1, c2 = self.arm_I1_coeffs()
        return c0 + q2 * (c1 + c2 * q2)


# ---------------------------------------------------------------------------------- outputs
class PlantState(NamedTuple):
    q1: float
    q2: float
    q1d: float
    q2d: float
    hand_x: float
    hand_y: float
    hand_vx: float
    hand_vy: float
    stuck1: bool
    stuck2: bool


class PlantOutputs(NamedTuple):
    t: float
    q1: float
    q2: float
    q1d: float
    q2d: float
    hand_x: float
    hand_y: float
    wrist_force_Hx: float
    """Sensed force ^H F = -Kw w, x (common.md), N."""
    wrist_force_Hy: float
    contact_force: float
    """Surface push on the hand along its outward normal, >= 0, N."""
    in_contact: bool
    surface_x: float
    """Surface placement along the push direction (base X of the plane by default), m."""
    stuck1: bool
    stuck2: bool


# ---------------------------------------------------------------------------------- kernel
# Layout of the parameter vector handed to the kernel.
_P_C0, _P_C1, _P_C2, _P_M2, _P_M3, _P_KW, _P_KR, _P_L, _P_TC1, _P_TC2, _P_TS1, _P_TS2, \
    _P_B1, _P_B2, _P_BAND, _P_STICK_ACT, _P_BAND_BOUNDED = range(17)


@njit(cache=True)
def _joint_velocity(v, stuck, f, fa, m, h, tc, ts, b, band, bounded):
    """One joint's velocity update under eq (11) stick-slip; returns (v_new, stuck_new).

    f: the net generalized force without friction; fa: the force the stick decision reads
    (f itself, or the actuator's tau alone: FrictionParams.stick_force).  The friction
    never exceeds its level (ts inside the band, tc outside) in any step.
    """
    if ts <= 0.0 and tc <= 0.0:
        return v + h * (f - b * v) / m, False
    if stuck:
        # at rest: static friction min(ts, |tau|) holds the joint exactly (any step size)
        if abs(fa) <= ts or abs(f) <= ts:
            return 0.0, True
        # break away; inside the band the static level ts opposes the motion
        fr = ts if f > 0.0 else -ts
        return h * (f - fr) / m, False
    # sliding: ts inside the band, tc outside, opposing the motion
    sv = 1.0 if v > 0.0 else -1.0
    av = v * sv
    lvl = (min(ts, abs(fa)) if bounded else ts) if av < band else tc
    vn = v + h * (f - sv * (lvl + b * av)) / m
    if vn * sv > 0.0:
        return vn, False
    # the bounded friction brings the joint to rest within this step, at h0 <= h ...
    h0 = m * av / (lvl + b * av - sv * f)
    if abs(fa) <= ts or abs(f) <= ts:
        return 0.0, True              # ... and holds it there
    # ... and the net force turns it round for the rest of the step (static level opposing)
    fr = ts if f > 0.0 else -ts
    return (h - h0) * (f - fr) / m, False


@njit(cache=True)
def _integrate(n, h, x, stuck, tau1, tau2, p, s0, sv, dx, dy):
    """n symplectic-Euler steps of eqs (5)-(9), (11); x (8 floats), stuck (2 ints) in place."""
    q1 = x[0]; q2 = x[1]; q1d = x[2]; q2d = x[3]
    hx = x[4]; hy = x[5]; vx = x[6]; vy = x[7]
    st1 = stuck[0] != 0
    st2 = stuck[1] != 0
    c0 = p[_P_C0]; c1 = p[_P_C1]; c2 = p[_P_C2]
    m2 = p[_P_M2]; m3 = p[_P_M3]; kw = p[_P_KW]; kr = p[_P_KR]; l = p[_P_L]
    tc1 = p[_P_TC1]; tc2 = p[_P_TC2]; ts1 = p[_P_TS1]; ts2 = p[_P_TS2]
    b1 = p[_P_B1]; b2 = p[_P_B2]; band = p[_P_BAND]
    act = p[_P_STICK_ACT] != 0.0
    bounded = p[_P_BAND_BOUNDED] != 0.0
    hm3 = h / m3
    for k in range(n):
        c = math.cos(q1)
        s = math.sin(q1)
        # Wrist spring force on the arm tip: Kw (p - Lambda(q)), eq (10) for Lambda.
        fx = kw * (hx - (q2 * c + l * s))
        fy = kw * (hy - (q2 * s - l * c))
        i1 = c0 + q2 * (c1 + c2 * q2)
        di1 = c1 + 2.0 * c2 * q2
        # Net generalized forces without friction: actuator + J^T (wrist) + inertial, eqs (5)-(6).
        f1 = tau1 + (l * c - q2 * s) * fx + (q2 * c + l * s) * fy - di1 * q1d * q2d
        f2 = tau2 + c * fx + s * fy + 0.5 * di1 * q1d * q1d
        q1d, st1 = _joint_velocity(q1d, st1, f1, tau1 if act else f1, i1, h, tc1, ts1, b1,
                                   band / math.sqrt(q2 * q2 + l * l), bounded)
        q2d, st2 = _joint_velocity(q2d, st2, f2, tau2 if act else f2, m2, h, tc2, ts2, b2, band, bounded)
        # Hand, eqs (7)-(9): wrist reaction and the unilateral contact spring.
        ax = -fx
        ay = -fy
        pen = hx * dx + hy * dy - (s0 + sv * (k * h))
        if pen > 0.0:
            ax -= kr * pen * dx
            ay -= kr * pen * dy
        vx += hm3 * ax
        vy += hm3 * ay
        q1 += h * q1d
        q2 += h * q2d
        hx += h * vx
        hy += h * vy
    x[0] = q1; x[1] = q2; x[2] = q1d; x[3] = q2d
    x[4] = hx; x[5] = hy; x[6] = vx; x[7] = vy
    stuck[0] = 1 if st1 else 0
    stuck[1] = 1 if st2 else 0


# ---------------------------------------------------------------------------------- plant
def _pair(name: str, v) -> tuple[float, float]:
    try:
        a, b = v
        a, b = float(a), float(b)
    except (TypeError, ValueError):
        raise ValueError(f"{name}: needs 2 numbers, got {v!r}") from None
    if not (math.isfinite(a) and math.isfinite(b)):
        raise ValueError(f"{name}: must be finite, got {v!r}")
    return a, b


class ArmPlant:
    """The simulated arm (module docstring).  Starts at q = (0, 0.7) at rest, t = 0.

    ``tick_hz``: the control rate the plant is advanced at; the integration
    step is then 1 / (n tick_hz) with n = ceil(step_hz / tick_hz), so one
    period is exactly n steps.  None: steps of 1 / step_hz.
    """

    def __init__(self, params: PlantParams = PlantParams(), surface: SurfaceScenario = SurfaceScenario(),
                 tick_hz: float | None = None):
        if not isinstance(params, PlantParams):
            raise ValueError(f"params: must be PlantParams, got {type(params).__name__}")
        self._params = params
        if tick_hz is None:
            self._rate = float(params.step_hz)
            self.steps_per_tick = 0
        else:
            self.steps_per_tick = steps_per_tick(params.step_hz, tick_hz)
            self._rate = self.steps_per_tick * float(tick_hz)
        self._h = 1.0 / self._rate
        fr = params.friction
        self._p = np.array([*params.arm_I1_coeffs(), params.M2, params.M3, params.Kw, params.Kr,
                            params.geometry.link_offset, fr.tau_c[0], fr.tau_c[1],
                            fr.tau_s[0], fr.tau_s[1], fr.viscous[0], fr.viscous[1],
                            fr.stick_band, 1.0 if fr.stick_force == "actuator" else 0.0,
                            1.0 if fr.band_sliding == "bounded" else 0.0],
                           dtype=np.float64)
        self._has_friction = (fr.tau_s[0] > 0.0, fr.tau_s[1] > 0.0)
        self._x = np.zeros(8, dtype=np.float64)
        self._stuck = np.zeros(2, dtype=np.int64)
        self._k = 0
        self.set_surface(surface)
        self.reset((0.0, 0.7))

    # -- configuration -------------------------------------------------------------------
    @property
    def params(self) -> PlantParams:
        return self._params

    @property
    def surface(self) -> SurfaceScenario:
        return self._surface

    def set_surface(self, surface: SurfaceScenario) -> None:
        """Replace the surface scenario (its time is the plant's time)."""
        if not isinstance(surface, SurfaceScenario):
            raise ValueError(f"surface: must be SurfaceScenario, got {type(surface).__name__}")
        self._surface = surface
        self._dir = surface.direction()
        hz = self._rate
        self._bp_steps = tuple(sorted({round(t * hz) for t in surface.breakpoints() if t > 0.0}))
        span = surface.max_linear_span()
        self._span_steps = max(1, int(span * hz)) if math.isfinite(span) else 0
        self._fixed_surface = surface.is_fixed() and not self._bp_steps and not self._span_steps
        """The surface stands still at ``surface.offset``: a period is one ``_integrate`` call with s0 = offset
        (the node's compiled SYNC answer, sim_node/sync_kernel.py, integrates it itself)."""

    def reset(self, q, qd=(0.0, 0.0), hand_offset_H=(0.0, 0.0)) -> None:
        """Start at joints q, rates qd, hand at Lambda(q) + R(q1) w (w = hand_offset_H, m); t = 0.

        The hand moves with the arm tip (w constant at first).  A joint with
        static friction and qd_i == 0 starts stuck.
        """
        q1, q2 = _pair("q", q)
        q1d, q2d = _pair("qd", qd)
        w1, w2 = _pair("hand_offset_H", hand_offset_H)
        l = self._params.geometry.link_offset
        lx, ly = hand_position(q1, q2, l)
        c, s = math.cos(q1), math.sin(q1)
        j = jacobian(q1, q2, l)
        # Hand velocity = J qd + q1d dR/dq1 w, so the wrist deflection starts constant.
        vx = j[0, 0] * q1d + j[0, 1] * q2d + q1d * (-s * w1 - c * w2)
        vy = j[1, 0] * q1d + j[1, 1] * q2d + q1d * (c * w1 - s * w2)
        self._x[:] = (q1, q2, q1d, q2d, lx + c * w1 - s * w2, ly + s * w1 + c * w2, vx, vy)
        self._stuck[0] = 1 if (q1d == 0.0 and self._has_friction[0]) else 0
        self._stuck[1] = 1 if (q2d == 0.0 and self._has_friction[1]) else 0
        self._k = 0

    def place_touching(self, c_y: float, frame_origin=(0.0, -0.30), preload: float = 0.0) -> tuple[float, float]:
        """Reset at rest with the hand on the surface at C-Y = c_y ({C}: origin frame_origin, axes of {B}).

        preload (N, >= 0): start in static contact, the hand pushing the surface
        with that force (penetration preload/Kr, wrist deflection preload/Kw).
        Returns the joint forces J^T F that hold this state (zero net force on the joints).
        """
        ox, oy = _pair("frame_origin", frame_origin)
        if not math.isfinite(c_y):
            raise ValueError(f"c_y: must be finite, got {c_y!r}")
        if not (math.isfinite(preload) and preload >= 0.0):
            raise ValueError(f"preload: must be finite and >= 0, got {preload!r}")
        dx, dy = self._dir
        if abs(dx) < 1e-9:
            raise ValueError("surface: normal_angle makes the surface parallel to base X; no point at that C-Y")
        y = oy + c_y
        x = (self._surface.position(0.0) - dy * y) / dx
        p = self._params
        pen = preload / p.Kr if p.Kr > 0.0 else 0.0
        hx, hy = x + pen * dx, y + pen * dy
        # Arm tip beyond the hand by preload/Kw along d: the wrist pushes the hand with F d.
        tip = preload / p.Kw
        l = p.geometry.link_offset
        q1, q2 = inverse_kinematics(hx + tip * dx, hy + tip * dy, l)
        c, s = math.cos(q1), math.sin(q1)
        ex, ey = -tip * dx, -tip * dy
        self.reset((q1, q2), hand_offset_H=(c * ex + s * ey, -s * ex + c * ey))
        j = jacobian(q1, q2, l)
        return (float(preload * (j[0, 0] * dx + j[1, 0] * dy)), float(preload * (j[0, 1] * dx + j[1, 1] * dy)))

    # -- stepping ------------------------------------------------------------------------
    @property
    def step_rate(self) -> float:
        """The integration rate actually used, Hz (1 / h)."""
        return self._rate

    @property
    def steps(self) -> int:
        """Integration steps taken since the last reset."""
        return self._k

    def advance(self, tau, duration: float) -> None:
        """Integrate over duration s (a whole number of steps) with joint forces tau (N*m, N) held."""
        if not math.isfinite(duration) or duration < 0.0:
            raise ValueError(f"duration: must be finite and >= 0, got {duration!r}")
        hz = self._rate
        nf = duration * hz
        n = round(nf)
        if abs(nf - n) > 1e-6:
            raise ValueError(f"duration: {duration!r} s is not a whole number of {hz:g} Hz steps")
        self.advance_steps(tau, n)

    def advance_steps(self, tau, n: int) -> None:
        """Integrate n steps of h = 1 / step_rate with joint forces tau (N*m, N) held."""
        t1, t2 = _pair("tau", tau)
        if n <= 0:
            return
        h = self._h
        pos = self._surface.position
        dx, dy = self._dir
        k = self._k
        k_end = k + n
        if not self._bp_steps and not self._span_steps:
            s0 = pos(k * h)
            _integrate(n, h, self._x, self._stuck, t1, t2, self._p, s0, 0.0, dx, dy)
        else:
            while k < k_end:
                kb = k_end
                for b in self._bp_steps:
                    if b > k:
                        kb = min(kb, b)
                        break
                if self._span_steps:
                    kb = min(kb, k + self._span_steps)
                m = kb - k
                s0 = pos(k * h)
                sv = (pos(kb * h) - s0) / (m * h)   # the chord: exact at both ends
                _integrate(m, h, self._x, self._stuck, t1, t2, self._p, s0, sv, dx, dy)
                k = kb
        self._k = k_end

    def tap(self, impulse_N_s) -> None:
        """An instantaneous impulse on the hand (base frame, N*s): its velocity jumps by impulse/M3."""
        ix, iy = _pair("impulse_N_s", impulse_N_s)
        self._x[6] += ix / self._params.M3
        self._x[7] += iy / self._params.M3

    set_external_impulse = tap

    # -- reading -------------------------------------------------------------------------
    @property
    def time(self) -> float:
        return self._k / self._rate

    @property
    def state(self) -> PlantState:
        x = self._x
        return PlantState(float(x[0]), float(x[1]), float(x[2]), float(x[3]), float(x[4]), float(x[5]),
                          float(x[6]), float(x[7]), bool(self._stuck[0]), bool(self._stuck[1]))

    def _geometry(self, x=None):
        q1, q2, _, _, hx, hy, _, _ = self._x.tolist() if x is None else x
        lx, ly = hand_position(q1, q2, self._params.geometry.link_offset)
        xs = self._surface.position(self._k / self._rate)
        pen = hx * self._dir[0] + hy * self._dir[1] - xs
        return q1, hx - lx, hy - ly, pen, xs

    def outputs(self) -> PlantOutputs:
        # the state as Python floats in one call (tolist), not a numpy scalar per element: per SYNC
        x = self._x.tolist()
        q1, ex, ey, pen, xs = self._geometry(x)
        p = self._params
        kw = p.Kw
        c, s = math.cos(q1), math.sin(q1)
        st1, st2 = self._stuck.tolist()
        return PlantOutputs(
            self._k / self._rate, q1, x[1], x[2], x[3], x[4], x[5],
            # ^H F = -Kw R^T (p - Lambda)
            -kw * (c * ex + s * ey), -kw * (-s * ex + c * ey),
            p.Kr * pen if pen > 0.0 else 0.0, pen > 0.0, xs, st1 != 0, st2 != 0)

    def energy(self) -> float:
        """Kinetic + wrist spring + contact spring energy, J."""
        _, ex, ey, pen, _ = self._geometry()
        x = self._x
        p = self._params
        kin = 0.5 * (p.arm_I1(float(x[1])) * x[2] ** 2 + p.M2 * x[3] ** 2 + p.M3 * (x[6] ** 2 + x[7] ** 2))
        pot = 0.5 * p.Kw * (ex * ex + ey * ey) + (0.5 * p.Kr * pen * pen if pen > 0.0 else 0.0)
        return float(kin + pot)
