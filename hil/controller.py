"""The hybrid position/force controller of Raibert & Craig (1981), eqs (12)-(16): a pure model.

No I/O, no clock: ``HybridController.step`` takes the measured joint positions,
the sensed force in {H} and the artificial constraints of this cycle, and
returns the actuator forces.  The control period dt is fixed when the
controller is built (the configured servo rate); the joint velocity is
estimated inside from consecutive position samples (the device sends only
positions).

Frames and signs (notes/common.md).  {B} the base, {H} the hand (turns with
joint 1), {C} the constraint frame: origin o and rotation R_BC (columns: the
C axes in {B}), R_CB = R_BC^T.  The sensed force ^H F is the force the wrist
applies to the hand; statically tau = J^T ^B F produces sensed force ^B F.

One servo cycle (equation numbers of the paper):

    ^C X  = R_CB (Lambda(q) - o),  J_C = R_CB J(q),  ^C F = R_CB R(q1) ^H F     (3a, 3b)
    dX    = ^C X_d - ^C X                                                      (12a)
    dXdot = ^C Xdot_d - J_C qdot                                               (12b)
    dF    = ^C F_d - ^C F                                                      (12c)
    X_e = (I - S) dX,  Xdot_e = (I - S) dXdot,  F_e = S dF                      (13a-c)
    q_e = J_C^-1 X_e,  qdot_e = J_C^-1 Xdot_e,  tau_e = J_C^T F_e                (14a, 14b)
    tau_p = Kpp q_e + Kpi int q_e dt + Kpd qdot_e                               (15a)
    tau_f = J_C^T S F_d + Kfp tau_e + Kfi int tau'_e dt,
            tau'_e = clip(tau_e, -tau_max, tau_max)                             (15b)
    tau   = tau_p + tau_f                                                      (16)

The feed-forward of (15b) is J^T ^C F_d; S F_d keeps it to the force-controlled
DOFs (the same thing for a consistent set of artificial constraints).

The controller is written for N task DOFs (N = number of joints <= 6) against
a small kinematics protocol (``Kinematics``: forward, jacobian,
force_rotation); ``PlanarArm`` wraps drivers/arm.py for the paper's 2-DOF arm
with the controller's own ArmGeometry (it may differ from the simulator's).
The per-cycle path is plain floats in lists (no numpy temporaries) because it
runs at up to 1 kHz in Python.

Guards.  A non-finite value in any input, a non-finite internal state, or a
Jacobian whose condition number exceeds ``cond_max`` (J_C near singular, e.g.
q2 -> 0) gives a fault code and zero torque; the fault LATCHES until
``reset(q, wrench_H)`` (the runtime's re-enable after a safe stop).  A torque
beyond ``tau_limit`` is clipped and flagged (``saturated``), not a fault.  The
output is never NaN.

Presets (``presets()``):

``paper``: eqs (12)-(16) and Appendix A's gains exactly as printed, 60 Hz
servo, raw finite-difference velocity, no filters.  Kept as the paper's
reference; never tuned.

``default``: the same hybrid architecture (same errors, same selection, same
joint-space laws 15a/15b, same sum 16), with these additions, each for a
reason found on the simulated rig (sim_node/plant.py, Kr = 9e5 N/m):

1. Servo rate 1 kHz.  The arm-on-contact mode (arm mass on the wrist and
   surface springs in series, ~36 Hz) is too close to a 60-120 Hz sampling
   rate: the sample-and-hold and finite-difference lag there is ~110 deg at
   120 Hz, so no sampled feedback of this structure damps it (a linear
   discrete model of the arm-wrist-hand-surface chain, not shipped, finds
   every damping gain destabilizing at 120 Hz).
2. Active damping in the force-controlled subspace: tau_fd = -J_C^T S D v_rel
   (``force.damping``, added to 15b's output).  While a joint slides, Coulomb
   friction gives no damping and the P/I force loop rings at the contact mode.
   v_rel is the hand velocity RELATIVE to the surface, so the damping does not
   resist following a moving surface (Fig 8): v_rel = v - LPF(v_s), with v =
   J_C qdot from the encoders and v_s = v - (d/dt ^C F) / K_contact an estimate
   of the surface velocity, low-passed at ``damping_crossover_hz`` (10 Hz).
   Above the crossover the damping acts on the encoder velocity (the wrist
   mode is invisible there: it moves the 7 kg arm by ~0.05 um/N, below the
   1 um encoder quantum), below it on the force rate.
3. A low-pass on the sensed force (2nd-order Butterworth at
   ``force_cutoff_hz`` = 100 Hz) in front of 15b and of the force rate: the
   272 Hz wrist-hand mode of eq (18) has no damping in the plant, and the
   force loop's P and D gains with their ~1 sample lag pump it while a joint
   slides; attenuated 7x it stays neutral.  (Filters at or above 0.45 x the
   servo rate are left out: they could not act.)
4. Anti-windup: an integrator does not integrate on a cycle whose output is
   clipped at tau_limit (conditional integration), and each integral term is
   bounded (``integral_limit``, ``position_integral_limit``); 15b's limiter is
   widened (tau_max 0.02 N*m / 0.5 N): with static friction (4.6 N) the paper's
   0.1 N lets the integral climb only 22 N/s, too slow for a 1 N step.
5. Friction compensation (``friction_comp`` = Appendix A's Coulomb friction):
   fed forward in the direction of the joint velocity the constraints ask for,
   J_C^-1 (  (I - S) Xdot_d  +  S v_s  ) (eq 14a applied to the rate; v_s the
   surface-velocity estimate of 2 along force DOFs), ramped in over
   ``friction_band``.  Without it the position servo lags by tau_c / Kpp
   whenever the trajectory moves a joint, and the joint-2 friction of the Fig 9
   motion shows up as a force error.
6. Position gains raised to a ~15 Hz joint servo (Kpp 2e4, Kpi 1e3, Kpd 300 on
   both joints; the paper: 460/1650, 1.3/1200, 30/250): the static-friction
   band of a stuck joint becomes a 0.3 mm position error and Fig 9's
   sinusoid is tracked to 0.25 mm RMS.
7. A second gain set for slow servos (``low_rate``, used below 500 Hz): the
   1 kHz gains are unstable at 120 Hz.  There: a ~6 Hz position servo, an
   integral-only force loop, no damping (see 1).  It keeps the loops stable;
   it does NOT keep contact on Fig 8 / Fig 9 at 120 Hz (the undamped contact
   mode rings while the joints slide); measured by bench/tune_default.py --rate 120.
8. (Built, OFF in the preset: ``low_rate.observer.enabled``.)  A model-based contact
   observer and a force loop designed on the sampled model, for slow servos.  Per
   force DOF a 5-state model (arm on the wrist spring, hand between wrist and
   surface springs, eqs 5-9 linearized in contact, a random-walk disturbance d for
   friction and the rest), discretized at the servo period (ZOH, so the 272 Hz
   wrist mode of eq 18 is modelled where it aliases: ~35 Hz at 120 Hz, next to the
   ~39 Hz contact mode); a steady-state Kalman gain (once per SYNC force sample,
   noise model in ContactObserverParams) and an LQR gain on [F, w1, Fc, w2,
   int(F_d - F)] are solved at construction (numpy there only; the step stays
   plain floats).  The LQR's gains on F and on the integral become 15b's Kfp /
   Kfi (same on every joint, so J^-T Kf J^T = Kf), the estimated force replaces
   the raw one in 15b, the gains on the estimated relative velocities and contact
   force are the damping term of 2, and the surface-velocity estimate for 5 is the
   secant task velocity less the estimated relative one.
9. (With 8.)  Decoupling: the position loop's torques accelerate the hand along
   the force DOFs too (J M^-1 tau_p, M a diagonal joint-inertia model), the Fig 9
   Y servo's ~25 N by the equivalent of ~4 N along C-X; a force along the force
   DOFs cancels that, and the observer's input is the hand acceleration of the
   whole tau over the DOF's mobility.
   Why 8-9 are off: on the offline harness (with 0.18 N force noise) the best
   weights found (those below, with low_rate.force.tau_max = (1, 1)) keep Fig 8 in contact (moving 2.6 N, after 0.28 N) but Fig 9 loses
   contact (0.25 s, force error 6.6 N); on the bus stack Fig 8 loses 33 ms and
   Fig 9 grows a ~15 Hz oscillation once the joints slide and safe-stops on the
   60 N force limit.  Fig 8's limit at 120 Hz: with the 50 ms speed ramp the force
   falls from 5 N to 0 within 13.5 ms of the surface starting if the arm does not
   move, i.e. within 1.6 samples, and a stuck q2 sits anywhere in its +/-4.6 N
   static band (the force integrator walks it there while the error is ~0.1 N).
10. Quiet force hold (``hold``, ``ForceHold``).  Found on the bus stack with the wrist's real
   gauge noise (~0.17 N RMS per 1 kHz sample through the live calibration): holding a force,
   the force-controlled joint (q2) is stuck in its static band (4.6 N static, 3.5 N Coulomb)
   and the force changes only by micro-slips (< 1 um, under the encoder quantum), each when
   the net joint force crosses the breakaway level.  The torque's sample-to-sample noise
   (Kfp 3 x the 100 Hz filtered noise: ~0.25 N RMS) then RATCHETS the force: every new noise
   peak pushes it a little further, past F_d, and going back takes the integrator across the
   whole 9 N static band (~0.5-1 s at Kfi e); the true force wandered +/-0.1-0.15 N, the
   1 N step's "overshoot" (max of the 12 Hz filtered force after the step) was 16 %.  So near
   the setpoint and with nothing moving, 15b's P and I act on a 15 Hz filtered force with
   Kfp 1 and Kfi 40 (torque noise ~0.03 N; the quasi-static creep then converges at
   Kfi / (1 + Kfp) ~ 20 rad/s, no stability question while the joint is stuck); the main
   gains come back at once on a force error (0.6 N on the 15 Hz force, 1.2 N on the 100 Hz
   one), on a surface-velocity estimate or on a trajectory speed (2 mm/s), and go back to
   the hold gains over 20 ms.  The blend is linear; the integral is kept as its torque
   (Kfi int tau'_e dt), so a gain change does not bump it (same as before for a constant
   Kfi).  Main gains only (not at 120 Hz).  Limit of the figure: with the true force exactly
   at F_d, the 12 Hz filtered sensor noise alone peaks at ~0.06-0.09 N over the 1.8 s after
   the step (~0.024 N RMS), so a 1 N step's overshoot <= 10 % leaves ~0.01-0.04 N for the
   true force; over wrist seeds 0-5 the stack gives 9-12 % (seed 0, the shipped one: 9.1 %).
"""
from __future__ import annotations

import math
from dataclasses import dataclass, field, replace
from enum import IntEnum
from typing import NamedTuple, Protocol, Sequence

from hybrid_hil.drivers.arm import ArmGeometry, hand_position, hand_rotation, jacobian


class Fault(IntEnum):
    """Why the controller output zero torque (0: it did not)."""

    OK = 0
    NONFINITE_INPUT = 1
    """NaN or inf in q, wrench, or a setpoint."""
    SINGULAR = 2
    """J_C's condition number beyond cond_max (14a cannot be inverted reliably)."""
    NONFINITE_STATE = 3
    """An integrator, filter or the kinematics produced NaN/inf."""


# ------------------------------------------------------------------------------ parameters

def _vec(name: str, v: tuple, n: int | None = None, nonneg: bool = False) -> None:
    if not isinstance(v, tuple):
        raise ValueError(f"{name}: must be a tuple of numbers, got {type(v).__name__}")
    if n is not None and len(v) != n:
        raise ValueError(f"{name}: needs {n} values, got {len(v)}")
    for x in v:
        if isinstance(x, bool) or not isinstance(x, (int, float)) or not math.isfinite(x):
            raise ValueError(f"{name}: values must be finite numbers, got {v!r}")
        if nonneg and x < 0.0:
            raise ValueError(f"{name}: values must be >= 0, got {v!r}")


@dataclass(frozen=True)
class ConstraintFrame:
    """{C} relative to {B}: origin (in {B}) and angle of the C-X axis from B-X (planar)."""

    origin: tuple[float, ...] = (0.0, -0.30)
    """m, in {B} (the experiments: (0, -0.30))."""
    angle: float = 0.0
    """rad; rotates the first two task axes (the plane); further DOFs keep {B}'s axes."""

    def __post_init__(self) -> None:
        _vec("origin", self.origin)
        if not self.origin:
            raise ValueError("origin: needs at least one value")
        if not math.isfinite(self.angle):
            raise ValueError(f"angle: must be finite, got {self.angle!r}")

    def r_cb(self) -> list[list[float]]:
        """R_CB: rotates a {B} vector into {C} (N x N, plain lists)."""
        n = len(self.origin)
        r = [[1.0 if i == j else 0.0 for j in range(n)] for i in range(n)]
        if n >= 2:
            c, s = math.cos(self.angle), math.sin(self.angle)
            r[0][0], r[0][1], r[1][0], r[1][1] = c, s, -s, c
        return r


@dataclass(frozen=True)
class PositionGains:
    """Eq (15a), joint space, one value per joint (Appendix A units: N*m/rad, N/m ...)."""

    kp: tuple[float, ...] = (460.0, 1650.0)
    ki: tuple[float, ...] = (1.3, 1200.0)
    kd: tuple[float, ...] = (30.0, 250.0)

    def __post_init__(self) -> None:
        for name in ("kp", "ki", "kd"):
            _vec(name, getattr(self, name), nonneg=True)
        if not (len(self.kp) == len(self.ki) == len(self.kd)):
            raise ValueError(f"ki: kp, ki, kd need the same length, got {len(self.kp)}, {len(self.ki)}, {len(self.kd)}")


@dataclass(frozen=True)
class ForceGains:
    """Eq (15b), joint space, one value per joint; plus the default preset's force-rate damping."""

    kp: tuple[float, ...] = (0.4, 0.3)
    ki: tuple[float, ...] = (240.0, 220.0)
    """1/s."""
    tau_max: tuple[float, ...] = (0.004, 0.1)
    """The limiter of tau'_e (15b), N*m and N."""
    damping: tuple[float, ...] = (0.0, 0.0)
    """Active damping along each TASK DOF of {C}, N*s/m: tau_fd = -J_C^T S diag(damping) v_rel,
    v_rel the hand's velocity relative to the surface (addition 2 of the module docstring)."""

    def __post_init__(self) -> None:
        for name in ("kp", "ki", "tau_max", "damping"):
            _vec(name, getattr(self, name), nonneg=True)
        if not (len(self.kp) == len(self.ki) == len(self.tau_max)):
            raise ValueError(f"tau_max: kp, ki, tau_max need the same length, got "
                             f"{len(self.kp)}, {len(self.ki)}, {len(self.tau_max)}")


@dataclass(frozen=True)
class ForceHold:
    """Quiet force-hold gains of the default preset (addition 10 of the module docstring).

    Near the setpoint, with the surface and the position trajectory at rest, 15b runs on a
    more heavily filtered force with its own Kfp / Kfi; far from it (|F_d - F| >= ``error_band``
    on the hold filter's force, or >= 2 ``error_band`` on the main filter's) or while the
    surface or the trajectory moves (|v_s| or |Xdot_d| >= ``velocity_band``) the main gains.
    Blended linearly in between (one blend for all joints: the largest over the DOFs).
    kp = (): off (15b always uses the main gains).  Not used with the low_rate gains.
    """

    kp: tuple[float, ...] = ()
    ki: tuple[float, ...] = ()
    """1/s."""
    force_cutoff_hz: float = 15.0
    """2nd-order Butterworth low-pass on ^C F for the hold gains, Hz."""
    error_band: float = 0.3
    """|F_d - F| (on the hold filter's force), N, at which the main gains are fully in."""
    velocity_band: float = 0.002
    """|v_s| (the surface-velocity estimate of addition 2) along force DOFs, or |Xdot_d| along
    position DOFs, m/s, at which the main gains are fully in."""
    release_s: float = 0.02
    """Time for the blend to go back from the main gains to the hold gains, s (it goes to the
    main gains at once)."""

    def __post_init__(self) -> None:
        _vec("kp", self.kp, nonneg=True)
        _vec("ki", self.ki, nonneg=True)
        if len(self.kp) != len(self.ki):
            raise ValueError(f"ki: needs as many values as kp ({len(self.kp)}), got {len(self.ki)}")
        for name in ("force_cutoff_hz", "error_band", "velocity_band", "release_s"):
            v = getattr(self, name)
            if not (math.isfinite(v) and v > 0.0):
                raise ValueError(f"{name}: must be finite and > 0, got {v!r}")


@dataclass(frozen=True)
class ContactObserverParams:
    """Model-based contact observer and discrete-time force-loop design for slow servos (addition 8).

    The sampled model, per force-controlled task DOF of {C}: the arm (``arm_mass``, its
    task-space inertia along that DOF) on the wrist spring, the hand (``hand_mass``) between
    the wrist and the surface spring, eqs (5)-(9) linearized in contact, friction and every
    other unmodelled force on the arm as a random-walk disturbance d.  States
    [F, w1, Fc, w2, d]: sensed force Kw (e1 - e2), arm velocity relative to the surface,
    contact force Kr e2, hand velocity relative to the surface, d.  Measured: F, once per
    servo cycle.  At construction the model is discretized (zero-order hold at the servo
    period), a steady-state Kalman gain is solved for the noise model below and an LQR gain
    for the weights below on [F, w1, Fc, w2, int (F_d - F) dt]; the LQR gains on F and on the
    integral become 15b's Kfp and Kfi, the rest an estimated-state damping term.
    """

    enabled: bool = False
    arm_mass: float = 6.5
    """Arm inertia along the force DOF, kg (the 2-DOF arm in the experiments' workspace: 6 to 7 kg)."""
    hand_mass: float = 0.58
    """M3 of Appendix A, kg."""
    wrist_stiffness: float = 8e5
    """Kw, N/m."""
    surface_stiffness: float = 9e5
    """Kr, N/m (the printed surface)."""
    force_noise: float = 0.18
    """Sensed-force noise, N RMS per sample (the wrist's gauges through the live calibration)."""
    disturbance_walk: float = 0.3
    """Random-walk step of d per sample, N RMS (friction changes, coupling from the other DOFs)."""
    hand_walk: float = 1e-3
    """Random-walk step of the hand's relative velocity per sample, m/s RMS (keeps the wrist mode observable)."""
    weight_force: float = 1.0
    """LQR weight on the sensed-force error, 1/N^2."""
    weight_contact: float = 1.0
    """LQR weight on the contact-force error, 1/N^2."""
    weight_velocity: float = 0.0
    """LQR weight on the relative velocities, (s/m)^2."""
    weight_integral: float = 1e4
    """LQR weight on the force-error integral, 1/(N s)^2."""
    weight_input: float = 1.0
    """LQR weight on the task force command, 1/N^2."""
    joint_inertia: tuple[float, ...] = (3.5, 6.68)
    """Diagonal joint-inertia model (N*m*s^2/rad, kg) for the decoupling of addition 9 and the
    observer's input; () turns both off (the input is then J_C^-T tau)."""

    def __post_init__(self) -> None:
        for name in ("arm_mass", "hand_mass", "wrist_stiffness", "surface_stiffness", "force_noise",
                     "disturbance_walk", "hand_walk", "weight_input"):
            v = getattr(self, name)
            if not (math.isfinite(v) and v > 0.0):
                raise ValueError(f"{name}: must be finite and > 0, got {v!r}")
        _vec("joint_inertia", self.joint_inertia)
        if any(x <= 0.0 for x in self.joint_inertia):
            raise ValueError(f"joint_inertia: values must be > 0, got {self.joint_inertia!r}")
        for name in ("weight_force", "weight_contact", "weight_velocity", "weight_integral"):
            v = getattr(self, name)
            if not (math.isfinite(v) and v >= 0.0):
                raise ValueError(f"{name}: must be finite and >= 0, got {v!r}")


@dataclass(frozen=True)
class LowRateGains:
    """Gains used instead of ``position`` / ``force`` when the servo runs below ``below_hz``.

    Loop gains that the 1 kHz servo supports make a 120 Hz servo unstable (the
    sampling lag at the ~36 Hz contact mode); a preset can carry a second set for
    slow servos (addition 7 of the module docstring).  below_hz = 0: never used.
    """

    below_hz: float = 0.0
    position: PositionGains = field(default_factory=PositionGains)
    force: ForceGains = field(default_factory=ForceGains)
    observer: ContactObserverParams = field(default_factory=ContactObserverParams)
    """Addition 8: when enabled, the force loop's Kfp / Kfi come from its design (force.kp / ki
    must then be 0) and its estimates replace the raw force and the force-rate damping."""

    def __post_init__(self) -> None:
        if not (math.isfinite(self.below_hz) and self.below_hz >= 0.0):
            raise ValueError(f"below_hz: must be finite and >= 0, got {self.below_hz!r}")
        if self.observer.enabled and (any(self.force.kp) or any(self.force.ki) or any(self.force.damping)):
            raise ValueError("force: kp, ki and damping must be 0 with observer.enabled (the observer's design sets them)")


@dataclass(frozen=True)
class ControllerParams:
    """Everything the hybrid controller needs; one frozen tree (presets() gives the shipped ones)."""

    rate_hz: float = 60.0
    """Servo rate the preset is meant for, Hz (the runtime may run it at another)."""
    selection: tuple[int, ...] = (1, 0)
    """S of eq (13): 1 = force-controlled task DOF, 0 = position-controlled."""
    frame: ConstraintFrame = field(default_factory=ConstraintFrame)
    geometry: ArmGeometry = field(default_factory=ArmGeometry)
    """The controller's model of the arm (may differ from the simulator's truth)."""
    position: PositionGains = field(default_factory=PositionGains)
    force: ForceGains = field(default_factory=ForceGains)
    low_rate: LowRateGains = field(default_factory=LowRateGains)
    """A second gain set for servo rates below low_rate.below_hz (off by default)."""
    hold: ForceHold = field(default_factory=ForceHold)
    """Quiet force-hold gains near the setpoint (addition 10; off by default)."""
    tau_limit: tuple[float, ...] = (100.0, 200.0)
    """Actuator limits, N*m and N (not in the paper; well inside the bus's +/-524)."""
    cond_max: float = 100.0
    """Largest condition number (Frobenius) of J_C accepted; beyond it: Fault.SINGULAR."""
    velocity_cutoff_hz: float = 0.0
    """First-order low-pass on the finite-difference joint velocity, Hz (0: raw)."""
    force_cutoff_hz: float = 0.0
    """2nd-order Butterworth low-pass on ^C F for the force loop, Hz (0: none). Ignored
    (no filter) when it is not below 0.45 x the servo rate."""
    damping_crossover_hz: float = 5.0
    """Low-pass (2nd-order Butterworth) of the surface-velocity estimate used by the damping, Hz."""
    contact_stiffness: float = 4.235e5
    """Model of the wrist and surface springs in series, N/m (8e5 and 9e5: 4.235e5); turns the
    force rate into a relative velocity for the damping."""
    anti_windup: bool = False
    """Conditional integration while the output is clipped at tau_limit."""
    integral_limit: tuple[float, ...] = (0.0, 0.0)
    """Bound on each joint's force-integral contribution |Kfi int tau'_e|, N*m / N (0: none)."""
    position_integral_limit: tuple[float, ...] = (0.0, 0.0)
    """Bound on each joint's |Kpi int q_e|, N*m / N (0: none)."""
    friction_comp: tuple[float, ...] = (0.0, 0.0)
    """Coulomb friction fed forward along the position trajectory's joint velocity, N*m / N."""
    friction_band: tuple[float, ...] = (0.01, 0.005)
    """Joint speed (rad/s, m/s) at which friction_comp is fully on (linear below)."""

    def __post_init__(self) -> None:
        n = len(self.selection)
        if not 1 <= n <= 6:
            raise ValueError(f"selection: needs 1 to 6 task DOFs, got {n}")
        if any(isinstance(s, bool) or s not in (0, 1) for s in self.selection):
            raise ValueError(f"selection: entries must be 0 or 1, got {self.selection!r}")
        if not (math.isfinite(self.rate_hz) and self.rate_hz > 0.0):
            raise ValueError(f"rate_hz: must be finite and > 0, got {self.rate_hz!r}")
        if len(self.frame.origin) != n:
            raise ValueError(f"frame: origin needs {n} values (one per task DOF), got {len(self.frame.origin)}")
        lr = self.low_rate
        low = ((("low_rate.position.kp", lr.position.kp), ("low_rate.force.kp", lr.force.kp),
                ("low_rate.force.damping", lr.force.damping)) if lr.below_hz > 0.0 else ())
        for name, v in (("position.kp", self.position.kp), ("force.kp", self.force.kp),
                        ("force.damping", self.force.damping), ("tau_limit", self.tau_limit), *low,
                        ("integral_limit", self.integral_limit),
                        ("position_integral_limit", self.position_integral_limit),
                        ("friction_comp", self.friction_comp), ("friction_band", self.friction_band)):
            if len(v) != n:
                raise ValueError(f"{name}: needs {n} values (one per DOF), got {len(v)}")
        if self.hold.kp and len(self.hold.kp) != n:
            raise ValueError(f"hold: kp, ki need {n} values (one per joint) or none, got {len(self.hold.kp)}")
        _vec("tau_limit", self.tau_limit, nonneg=True)
        if any(x <= 0.0 for x in self.tau_limit):
            raise ValueError(f"tau_limit: values must be > 0, got {self.tau_limit!r}")
        for name in ("integral_limit", "position_integral_limit", "friction_comp"):
            _vec(name, getattr(self, name), nonneg=True)
        _vec("friction_band", self.friction_band, nonneg=True)
        if any(x <= 0.0 for x in self.friction_band):
            raise ValueError(f"friction_band: values must be > 0, got {self.friction_band!r}")
        if not (math.isfinite(self.cond_max) and self.cond_max > 1.0):
            raise ValueError(f"cond_max: must be finite and > 1, got {self.cond_max!r}")
        if not (math.isfinite(self.contact_stiffness) and self.contact_stiffness > 0.0):
            raise ValueError(f"contact_stiffness: must be finite and > 0, got {self.contact_stiffness!r}")
        for name in ("velocity_cutoff_hz", "force_cutoff_hz", "damping_crossover_hz"):
            v = getattr(self, name)
            if not (math.isfinite(v) and v >= 0.0):
                raise ValueError(f"{name}: must be finite and >= 0, got {v!r}")

    @property
    def n(self) -> int:
        return len(self.selection)


# ------------------------------------------------------------------------------ kinematics

class Kinematics(Protocol):
    """What the controller needs of an arm with N joints and N task DOFs (all in {B})."""

    n: int

    def forward(self, q: Sequence[float]) -> Sequence[float]:
        """Lambda(q): the hand's task coordinates in {B} (eq 3a)."""

    def jacobian(self, q: Sequence[float]) -> Sequence[Sequence[float]]:
        """d Lambda / d q, N x N (rows: task DOFs)."""

    def force_rotation(self, q: Sequence[float]) -> Sequence[Sequence[float]]:
        """Rotates a force in {H} into {B} (eq 3b's ^C_H T with {C} = {B}), N x N."""


class PlanarArm:
    """The paper's 2-DOF arm (Fig 3, 5): kinematics from drivers/arm.py only."""

    n = 2

    def __init__(self, geometry: ArmGeometry = ArmGeometry()) -> None:
        self.geometry = geometry
        self._l = geometry.link_offset

    def forward(self, q: Sequence[float]) -> tuple[float, float]:
        return hand_position(q[0], q[1], self._l)

    def jacobian(self, q: Sequence[float]) -> list[list[float]]:
        return jacobian(q[0], q[1], self._l).tolist()

    def force_rotation(self, q: Sequence[float]) -> list[list[float]]:
        return hand_rotation(q[0]).tolist()


# ------------------------------------------------------------------------------ output

class ControlOutput(NamedTuple):
    """One servo cycle's result (vectors as tuples: joint space for tau*, {C} for the rest)."""

    tau: tuple[float, ...]
    """Actuator forces to send, eq (16), after the tau_limit clip (N*m, N)."""
    tau_p: tuple[float, ...]
    """Position subsystem's contribution, eq (15a) (+ friction feed-forward)."""
    tau_f: tuple[float, ...]
    """Force subsystem's contribution, eq (15b) (+ force-rate damping)."""
    x_C: tuple[float, ...]
    """Hand position in {C}, ^C X (m)."""
    f_C: tuple[float, ...]
    """Sensed force in {C}, ^C F (N), unfiltered."""
    x_err: tuple[float, ...]
    """dX = ^C X_d - ^C X (12a), every task DOF."""
    f_err: tuple[float, ...]
    """dF = ^C F_d - ^C F (12c), every task DOF (unfiltered force)."""
    fault: int
    """Fault code (0: ok; see Fault)."""
    saturated: bool
    """Some joint's output was clipped at tau_limit this cycle."""


# ------------------------------------------------------------------------------ helpers

def _invert(a: list[list[float]]) -> list[list[float]] | None:
    """Inverse of a small square matrix (plain lists), None when singular."""
    n = len(a)
    if n == 1:
        return None if a[0][0] == 0.0 else [[1.0 / a[0][0]]]
    if n == 2:
        (p, q), (r, s) = a
        det = p * s - q * r
        if det == 0.0:
            return None
        inv = 1.0 / det
        return [[s * inv, -q * inv], [-r * inv, p * inv]]
    m = [list(row) + [1.0 if i == j else 0.0 for j in range(n)] for i, row in enumerate(a)]
    for col in range(n):
        piv = max(range(col, n), key=lambda r: abs(m[r][col]))
        if m[piv][col] == 0.0:
            return None
        m[col], m[piv] = m[piv], m[col]
        inv = 1.0 / m[col][col]
        m[col] = [x * inv for x in m[col]]
        for r in range(n):
            if r != col and m[r][col] != 0.0:
                f = m[r][col]
                m[r] = [x - f * y for x, y in zip(m[r], m[col])]
    return [row[n:] for row in m]


class _Biquad2:
    """2nd-order Butterworth low-pass (bilinear, pre-warped) for one channel."""

    __slots__ = ("b0", "b1", "b2", "a1", "a2", "x1", "x2", "y1", "y2")

    def __init__(self, fs: float, fc: float) -> None:
        k = math.tan(math.pi * fc / fs)
        q = 1.0 / math.sqrt(2.0)
        norm = 1.0 / (1.0 + k / q + k * k)
        self.b0 = k * k * norm
        self.b1 = 2.0 * self.b0
        self.b2 = self.b0
        self.a1 = 2.0 * (k * k - 1.0) * norm
        self.a2 = (1.0 - k / q + k * k) * norm
        self.seed(0.0)

    def seed(self, x: float) -> None:
        self.x1 = self.x2 = self.y1 = self.y2 = x

    def __call__(self, x: float) -> float:
        y = self.b0 * x + self.b1 * self.x1 + self.b2 * self.x2 - self.a1 * self.y1 - self.a2 * self.y2
        self.x2 = self.x1
        self.x1 = x
        self.y2 = self.y1
        self.y1 = y
        return y


# ------------------------------------------------------------------------------ observer design

def _expm(m):
    """Matrix exponential (scaling and squaring of a Taylor series); numpy, construction time only."""
    import numpy as np
    norm = float(np.abs(m).sum(axis=0).max())
    sq = max(0, int(math.ceil(math.log2(norm))) + 1) if norm > 0.0 else 0
    a = m / 2.0 ** sq
    out = np.eye(len(m))
    term = np.eye(len(m))
    for k in range(1, 24):
        term = term @ a / k
        out = out + term
    for _ in range(sq):
        out = out @ out
    return out


def _dare(a, b, q, r):
    """Stabilizing solution P of the discrete algebraic Riccati equation, and K = (R + B'PB)^-1 B'PA.

    By the stable invariant subspace of the symplectic matrix (a is invertible: a ZOH model)."""
    import numpy as np
    n = a.shape[0]
    ait = np.linalg.inv(a).T
    g = b @ np.linalg.solve(r, b.T)
    z = np.block([[a + g @ ait @ q, -g @ ait], [-ait @ q, ait]])
    w, v = np.linalg.eig(z)
    idx = np.argsort(np.abs(w))[:n]
    if not np.all(np.abs(w[idx]) < 1.0):
        raise ValueError("observer: the design has no stabilizing solution (a mode on the unit circle)")
    p = np.real(v[n:, idx] @ np.linalg.inv(v[:n, idx]))
    p = 0.5 * (p + p.T)
    k = np.linalg.solve(r + b.T @ p @ b, b.T @ p @ a)
    return p, k


class ObserverDesign(NamedTuple):
    """The sampled contact model and its gains (addition 8); plain lists, states [F, w1, Fc, w2, d]."""

    ad: list[list[float]]
    bd: list[float]
    gain: list[float]
    """Kalman filter gain L (measurement update x += L (F_meas - F_pred))."""
    feedback: list[float]
    """LQR gain K on [F, w1, Fc, w2, int(F_d - F) dt]: u = -K (x - x*)."""


def design_contact_observer(obs: ContactObserverParams, dt: float) -> ObserverDesign:
    """Discretize the arm-wrist-hand-surface model at dt (ZOH) and solve the Kalman and LQR gains."""
    import numpy as np
    m, mh, kw, kr = obs.arm_mass, obs.hand_mass, obs.wrist_stiffness, obs.surface_stiffness
    a = np.zeros((5, 5))
    b = np.zeros((5, 1))
    a[0, 1], a[0, 3] = kw, -kw                  # F' = Kw (w1 - w2)
    a[1, 0], a[1, 4] = -1.0 / m, 1.0 / m        # m w1' = u + d - F       (5)-(6) along the DOF
    a[2, 3] = kr                                # Fc' = Kr w2
    a[3, 0], a[3, 2] = 1.0 / mh, -1.0 / mh      # mh w2' = F - Fc         (7)-(8)
    b[1, 0] = 1.0 / m
    big = np.zeros((6, 6))
    big[:5, :5], big[:5, 5:] = a, b
    e = _expm(big * dt)
    ad, bd = e[:5, :5], e[:5, 5:]
    c = np.array([[1.0, 0.0, 0.0, 0.0, 0.0]])
    # Kalman: random walks of d and of the hand's velocity, white force noise
    qn = np.diag([0.0, 0.0, 0.0, obs.hand_walk ** 2, obs.disturbance_walk ** 2])
    rn = np.array([[obs.force_noise ** 2]])
    p, _ = _dare(ad.T, c.T, qn, rn)
    gain = (p @ c.T / float((c @ p @ c.T + rn)[0, 0])).ravel()
    # LQR on the controllable part plus 15b's integrator z_{k+1} = z_k + dt (F_d - F_k)
    aa = np.zeros((5, 5))
    aa[:4, :4] = ad[:4, :4]
    aa[4, 0], aa[4, 4] = -dt, 1.0
    ba = np.zeros((5, 1))
    ba[:4] = bd[:4]
    wv = obs.weight_velocity
    q = np.diag([obs.weight_force, wv, obs.weight_contact, wv, obs.weight_integral])
    _, k = _dare(aa, ba, q, np.array([[obs.weight_input]]))
    return ObserverDesign(ad.tolist(), bd.ravel().tolist(), gain.tolist(), k.ravel().tolist())


# ------------------------------------------------------------------------------ controller

class HybridController:
    """Eqs (12)-(16) with the preset's additions (module docstring).  Pure: step() only computes."""

    def __init__(self, params: ControllerParams, rate_hz: float | None = None,
                 kinematics: Kinematics | None = None) -> None:
        if not isinstance(params, ControllerParams):
            raise ValueError(f"params: must be ControllerParams, got {type(params).__name__}")
        rate = params.rate_hz if rate_hz is None else rate_hz
        if isinstance(rate, bool) or not isinstance(rate, (int, float)) or not (math.isfinite(rate) and rate > 0.0):
            raise ValueError(f"rate_hz: must be finite and > 0, got {rate!r}")
        kin = PlanarArm(params.geometry) if kinematics is None else kinematics
        n = params.n
        if getattr(kin, "n", None) != n:
            raise ValueError(f"kinematics: has {getattr(kin, 'n', None)} DOFs, the selection has {n}")
        self.params = params
        self.rate_hz = float(rate)
        self.dt = 1.0 / float(rate)
        self.kin = kin
        self.n = n
        p = params
        self._s = [float(s) for s in p.selection]
        self._ns = [1.0 - s for s in self._s]
        self._o = [float(x) for x in p.frame.origin]
        self._rcb = p.frame.r_cb()
        self._rot_identity = all(self._rcb[i][j] == (1.0 if i == j else 0.0) for i in range(n) for j in range(n))
        slow = self.rate_hz < p.low_rate.below_hz
        g = (p.low_rate.position, p.low_rate.force) if slow else (p.position, p.force)
        self.gains_in_use = "low_rate" if slow else "main"
        self._kpp, self._kpi, self._kpd = list(g[0].kp), list(g[0].ki), list(g[0].kd)
        self._kfp, self._kfi, self._tmax = list(g[1].kp), list(g[1].ki), list(g[1].tau_max)
        self._kfd = [k * s for k, s in zip(g[1].damping, self._s)]
        self._damp = any(k > 0.0 for k in self._kfd)
        # addition 8: the contact observer and the force loop designed on the sampled model
        self.observer_design = None
        if slow and p.low_rate.observer.enabled:
            des = design_contact_observer(p.low_rate.observer, self.dt)
            self.observer_design = des
            k = des.feedback
            self._kfp = [-k[0] * 1.0 for _ in range(n)]      # 15b's P and I: same on every joint, so
            self._kfi = [-k[4] * 1.0 for _ in range(n)]      # J^-T Kf J^T = Kf in task space
            self._obs_ad = des.ad
            self._obs_bd = des.bd
            self._obs_l = des.gain
            self._obs_k = (k[1], k[2], k[3])
            self._damp = True
        self._obs = self.observer_design is not None
        ji = p.low_rate.observer.joint_inertia
        self._minv = [1.0 / x for x in ji] if self._obs and ji else None
        self._kc_inv = 1.0 / p.contact_stiffness
        xc = p.damping_crossover_hz
        self._vsfilt = [_Biquad2(self.rate_hz, xc) for _ in range(n)] \
            if self._damp and 0.0 < xc < 0.45 * self.rate_hz else None
        self._lim = list(p.tau_limit)
        self._ilim = [x if x > 0.0 else math.inf for x in p.integral_limit]
        self._pilim = [x if x > 0.0 else math.inf for x in p.position_integral_limit]
        self._fc = list(p.friction_comp)
        self._fband = list(p.friction_band)
        self._friction = any(x > 0.0 for x in self._fc)
        self._cond2 = p.cond_max * p.cond_max
        vc = p.velocity_cutoff_hz
        self._valpha = 1.0 - math.exp(-2.0 * math.pi * vc * self.dt) if vc > 0.0 else 1.0
        fc = p.force_cutoff_hz
        self.force_filter_active = 0.0 < fc < 0.45 * self.rate_hz
        self._ffilt = [_Biquad2(self.rate_hz, fc) for _ in range(n)] if self.force_filter_active else None
        # addition 10: quiet hold gains near the setpoint (main gains only)
        h = p.hold
        self._hold = bool(h.kp) and not slow and not self._obs
        if self._hold:
            self._hkp, self._hki = list(h.kp), list(h.ki)
            hc = h.force_cutoff_hz
            self._hfilt = [_Biquad2(self.rate_hz, hc) if hc < 0.45 * self.rate_hz else (lambda x: x)
                           for _ in range(n)]
            self._heb, self._hvb = 1.0 / h.error_band, 1.0 / h.velocity_band
            self._hrel = self.dt / h.release_s
        self.hold_weight = 1.0
        """Last cycle's blend of the main gains (1) and the hold gains (0), addition 10."""
        self._zero = tuple(0.0 for _ in range(n))
        self._fault = Fault.OK
        self._started = False
        self.reset([0.0] * n, [0.0] * n)

    # -- state ------------------------------------------------------------------------------
    @property
    def fault(self) -> Fault:
        """The latched fault (OK until a guard trips; cleared by reset)."""
        return self._fault

    def reset(self, q: Sequence[float], wrench_H: Sequence[float]) -> None:
        """Re-seed the state from the measured state (re-enable after a safe stop).

        Integrators to zero, velocity estimate to zero with q as the previous
        sample, force filters and the force-rate term seeded with the measured
        force (no start-up transient), fault cleared.
        """
        n = self.n
        if len(q) != n or len(wrench_H) != n:
            raise ValueError(f"reset: q and wrench_H need {n} values each, got {len(q)} and {len(wrench_H)}")
        vals = [float(x) for x in q] + [float(x) for x in wrench_H]
        if not all(math.isfinite(x) for x in vals):
            raise ValueError(f"reset: q and wrench_H must be finite, got {list(q)!r}, {list(wrench_H)!r}")
        self._qprev = vals[:n]
        self._qd = [0.0] * n
        self._ip = [0.0] * n
        self._if = [0.0] * n
        f_c = self._force_c(self._qprev, vals[n:])
        self._fprev = f_c if f_c is not None else [0.0] * n
        if self._ffilt is not None:
            for flt, x in zip(self._ffilt, self._fprev):
                flt.seed(x)
        if self._vsfilt is not None:
            for flt in self._vsfilt:
                flt.seed(0.0)
        self._vsl = [0.0] * n
        if self._hold:
            for flt, x in zip(self._hfilt, self._fprev):
                if isinstance(flt, _Biquad2):
                    flt.seed(x)
        self.hold_weight = 1.0
        # observer at rest in equilibrium with the measured force: F = Fc, no motion, d = F (u = 0)
        self._ox = [[f, 0.0, f, 0.0, f] for f in self._fprev]
        try:
            lam = self.kin.forward(self._qprev)
            self._xprev = [lam[i] - self._o[i] for i in range(n)] if self._rot_identity else \
                [sum(self._rcb[i][k] * (lam[k] - self._o[k]) for k in range(n)) for i in range(n)]
        except (ValueError, ArithmeticError):
            self._xprev = [0.0] * n
        self._uprev = [0.0] * n
        self._fault = Fault.OK

    def _force_c(self, q: list[float], f_h: list[float]) -> list[float] | None:
        """^C F = R_CB R(q1) ^H F (12c)."""
        try:
            rbh = self.kin.force_rotation(q)
        except (ValueError, ArithmeticError):
            return None
        n = self.n
        fb = [sum(rbh[i][j] * f_h[j] for j in range(n)) for i in range(n)]
        if self._rot_identity:
            return fb
        r = self._rcb
        return [sum(r[i][j] * fb[j] for j in range(n)) for i in range(n)]

    def _faulted(self, code: Fault, x_c=None, f_c=None) -> ControlOutput:
        self._fault = code
        z = self._zero
        return ControlOutput(z, z, z, tuple(x_c) if x_c else z, tuple(f_c) if f_c else z, z, z, int(code), False)

    def _mobility(self, jc, tau):
        """diag(J_C M^-1 J_C^T) and J_C M^-1 tau, M the diagonal joint-inertia model (addition 9)."""
        n = self.n
        mi = self._minv
        mob = [sum(jc[i][k] * jc[i][k] * mi[k] for k in range(n)) for i in range(n)]
        acc = [sum(jc[i][k] * mi[k] * tau[k] for k in range(n)) for i in range(n)]
        return mob, acc

    # -- one servo cycle -------------------------------------------------------------------------
    def step(self, q: Sequence[float], wrench_H: Sequence[float], x_d: Sequence[float],
             xd_d: Sequence[float], f_d: Sequence[float]) -> ControlOutput:
        """One cycle of eqs (12)-(16).

        q: joint positions (rad, m); wrench_H: the sensed planar force ^H F (N);
        x_d, xd_d: ^C X_d and ^C Xdot_d (position DOFs); f_d: ^C F_d (force DOFs).
        """
        n = self.n
        if self._fault:
            return self._faulted(self._fault)
        if not (len(q) == len(wrench_H) == len(x_d) == len(xd_d) == len(f_d) == n):
            raise ValueError(f"step: every input needs {n} values")
        isf = math.isfinite
        for vec in (q, wrench_H, x_d, xd_d, f_d):
            for x in vec:
                if not isf(x):
                    return self._faulted(Fault.NONFINITE_INPUT)
        dt = self.dt
        s, ns = self._s, self._ns
        q = [float(x) for x in q]

        # ^C X = R_CB (Lambda(q) - o), J_C = R_CB J (3a); ^C F (3b, 12c)
        try:
            lam = self.kin.forward(q)
            jb = self.kin.jacobian(q)
        except (ValueError, ArithmeticError):
            return self._faulted(Fault.NONFINITE_STATE)
        d = [lam[i] - self._o[i] for i in range(n)]
        if self._rot_identity:
            x_c = d
            jc = [list(row) for row in jb]
        else:
            r = self._rcb
            x_c = [sum(r[i][k] * d[k] for k in range(n)) for i in range(n)]
            jc = [[sum(r[i][k] * jb[k][j] for k in range(n)) for j in range(n)] for i in range(n)]
        f_c = self._force_c(q, list(wrench_H))
        if f_c is None or not all(isf(x) for x in x_c) or not all(isf(x) for x in f_c):
            return self._faulted(Fault.NONFINITE_STATE)

        # singularity guard: Frobenius condition number of J_C
        jinv = _invert(jc)
        if jinv is None:
            return self._faulted(Fault.SINGULAR, x_c, f_c)
        nj = sum(v * v for row in jc for v in row)
        ni = sum(v * v for row in jinv for v in row)
        if not nj * ni <= self._cond2:
            return self._faulted(Fault.SINGULAR, x_c, f_c)

        # joint velocity: finite difference over dt, optionally low-passed
        a = self._valpha
        qd = self._qd
        qp = self._qprev
        for i in range(n):
            qd[i] += a * ((q[i] - qp[i]) / dt - qd[i])
        self._qprev = q

        # (12a-c) errors in {C}; (13a-c) selection
        x_err = [x_d[i] - x_c[i] for i in range(n)]
        vel = [sum(jc[i][j] * qd[j] for j in range(n)) for i in range(n)]
        xe = [ns[i] * x_err[i] for i in range(n)]
        xde = [ns[i] * (xd_d[i] - vel[i]) for i in range(n)]
        if self._obs:
            # addition 8: predict with last cycle's task force, correct with this sample's force
            f_use = list(f_c)
            ad, bd, lg = self._obs_ad, self._obs_bd, self._obs_l
            for i in range(n):
                if s[i]:
                    x = self._ox[i]
                    u = self._uprev[i]
                    xp = [ad[r][0] * x[0] + ad[r][1] * x[1] + ad[r][2] * x[2] + ad[r][3] * x[3]
                          + ad[r][4] * x[4] + bd[r] * u for r in range(5)]
                    inn = f_c[i] - xp[0]
                    self._ox[i] = x = [xp[r] + lg[r] * inn for r in range(5)]
                    f_use[i] = x[0]
        elif self._ffilt is not None:
            f_use = [flt(x) for flt, x in zip(self._ffilt, f_c)]
        else:
            f_use = f_c
        f_err = [f_d[i] - f_c[i] for i in range(n)]
        kfp, kfi = self._kfp, self._kfi
        if self._hold:
            # addition 10: near the setpoint with the surface at rest, 15b's P and I act on the
            # hold filter's force with the hold gains (blend w: 1 main, 0 hold)
            fh = [flt(x) for flt, x in zip(self._hfilt, f_c)]
            w = 0.0
            heb = self._heb
            for i in range(n):
                if s[i]:
                    # the fast filter's error (at twice the band: its noise) sees a sudden change first
                    w = max(w, abs(f_d[i] - fh[i]) * heb, abs(f_d[i] - f_use[i]) * 0.5 * heb,
                            abs(self._vsl[i]) * self._hvb)
                else:
                    w = max(w, abs(xd_d[i]) * self._hvb)    # the trajectory slides the joints
            # attack at once, release over ``release_s``
            w = min(1.0, max(w, self.hold_weight - self._hrel))
            wq = 1.0 - w
            self.hold_weight = w
            f_pi = [w * f_use[i] + wq * fh[i] for i in range(n)]
            kfp = [w * kfp[i] + wq * self._hkp[i] for i in range(n)]
            kfi = [w * kfi[i] + wq * self._hki[i] for i in range(n)]
        else:
            f_pi = f_use
        fe = [s[i] * (f_d[i] - f_pi[i]) for i in range(n)]

        # (14a) q_e = J_C^-1 X_e, qdot_e = J_C^-1 Xdot_e; (14b) tau_e = J_C^T F_e
        qe = [sum(jinv[i][j] * xe[j] for j in range(n)) for i in range(n)]
        qde = [sum(jinv[i][j] * xde[j] for j in range(n)) for i in range(n)]
        tau_e = [sum(jc[j][i] * fe[j] for j in range(n)) for i in range(n)]
        # feed-forward J_C^T S F_d (15b) and the force-rate damping (addition 2)
        fff = [s[j] * f_d[j] for j in range(n)]
        if self._obs:
            # addition 8: state feedback on the estimated relative velocities and contact force;
            # the surface velocity (friction feed-forward) is the encoder velocity less w1
            kw1, kfc, kw2 = self._obs_k
            vs = list(vel)
            for j in range(n):
                if s[j]:
                    x = self._ox[j]
                    fff[j] -= kw1 * x[1] + kw2 * x[3] + kfc * (x[2] - f_d[j])
                    # the secant (x_k - x_k-1) / dt, not J qdot: at 120 Hz on a curved path J(q_k) times
                    # the backward difference is off by ~dt/2 * centripetal acceleration (mm/s in Fig 9)
                    vs[j] = (x_c[j] - self._xprev[j]) / dt - x[1]
            if self._vsfilt is not None:
                vs = [flt(x) for flt, x in zip(self._vsfilt, vs)]
        elif self._damp:
            # v_rel = v - LPF(v_s), v_s = v - dF/dt / K_contact the surface velocity estimate
            kfd = self._kfd
            fp = self._fprev
            kci = self._kc_inv / dt
            vs = [vel[j] - (f_use[j] - fp[j]) * kci for j in range(n)]
            if self._vsfilt is not None:
                vs = [flt(x) for flt, x in zip(self._vsfilt, vs)]
            fff = [fff[j] - kfd[j] * (vel[j] - vs[j]) for j in range(n)]
        else:
            vs = None
        self._fprev = f_use
        self._xprev = x_c
        if vs is not None:
            self._vsl = vs
        tau_ff = [sum(jc[j][i] * fff[j] for j in range(n)) for i in range(n)]

        # friction feed-forward along the position trajectory's joint rate (addition 5)
        if self._friction:
            # the task velocity the constraints ask for: Xdot_d along position DOFs, the
            # surface-velocity estimate along force DOFs (where the damping runs)
            if vs is not None:
                xdd = [ns[j] * xd_d[j] + s[j] * vs[j] for j in range(n)]
            else:
                xdd = [ns[j] * xd_d[j] for j in range(n)]
            qdd = [sum(jinv[i][j] * xdd[j] for j in range(n)) for i in range(n)]
            tfr = [self._fc[i] * max(-1.0, min(1.0, qdd[i] / self._fband[i])) for i in range(n)]
        else:
            tfr = None

        # (15a), (15b), (16)
        ip, if_ = self._ip, self._if
        kpp, kpi, kpd = self._kpp, self._kpi, self._kpd
        tmax = self._tmax
        ilim, pilim, lim = self._ilim, self._pilim, self._lim
        tau_p = [0.0] * n
        tau_f = [0.0] * n
        tau = [0.0] * n
        saturated = False
        ipn = [0.0] * n
        tpv = [0.0] * n
        for i in range(n):
            ip_new = ip[i] + qe[i] * dt
            pl = pilim[i]
            if kpi[i] > 0.0 and pl < math.inf:
                b = pl / kpi[i]
                ip_new = max(-b, min(b, ip_new))
            ipn[i] = ip_new
            tpv[i] = kpp[i] * qe[i] + kpi[i] * ip_new + kpd[i] * qde[i]
        if self._obs and self._minv is not None:
            # addition 9: decoupling.  The position loop's torques accelerate the hand along the
            # force DOFs too (J M^-1 tau_p); cancel that with a force along them, so the force loop
            # sees only its own input (the Fig 9 sinusoid's Y servo force otherwise acts on C-X)
            mob, a_p = self._mobility(jc, tpv)
            dec = [(-a_p[j] / mob[j]) if s[j] else 0.0 for j in range(n)]
            tau_ff = [tau_ff[i] + sum(jc[j][i] * dec[j] for j in range(n)) for i in range(n)]
        for i in range(n):
            ip_new = ipn[i]
            tp = tpv[i]
            if tfr is not None:
                tp += tfr[i]
            te = tau_e[i]
            tcl = max(-tmax[i], min(tmax[i], te))          # tau'_e, the limiter of (15b)
            # the integral is kept as its torque, Kfi int tau'_e dt, so a gain change is bumpless
            if_new = if_[i] + kfi[i] * tcl * dt
            il = ilim[i]
            if il < math.inf:
                if_new = max(-il, min(il, if_new))
            tf = tau_ff[i] + kfp[i] * te + if_new
            t = tp + tf
            if t > lim[i] or t < -lim[i]:
                saturated = True
                t = lim[i] if t > 0.0 else -lim[i]
                if not self.params.anti_windup:
                    ip[i], if_[i] = ip_new, if_new
            else:
                ip[i], if_[i] = ip_new, if_new
            tau_p[i] = tp
            tau_f[i] = tf
            tau[i] = t
        if not all(isf(x) for x in tau) or not all(isf(x) for x in tau_p) or not all(isf(x) for x in tau_f):
            return self._faulted(Fault.NONFINITE_STATE, x_c, f_c)
        if self._obs:
            # the task force the actuators apply until the next sample: J_C^-T tau (the observer's input)
            if self._minv is not None:
                # the input along each force DOF as the model sees it: the hand acceleration that
                # the whole tau gives there, (J M^-1 tau)_i, over the DOF's mobility (J M^-1 J^T)_ii
                mob, a = self._mobility(jc, tau)
                self._uprev = [a[i] / mob[i] for i in range(n)]
            else:
                self._uprev = [sum(jinv[j][i] * tau[j] for j in range(n)) for i in range(n)]
        return ControlOutput(tuple(tau), tuple(tau_p), tuple(tau_f), tuple(x_c), tuple(f_c),
                             tuple(x_err), tuple(f_err), 0, saturated)


# ------------------------------------------------------------------------------ presets

def _paper_params() -> ControllerParams:
    """Eqs (12)-(16) and Appendix A exactly as printed, 60 Hz servo."""
    return ControllerParams(
        rate_hz=60.0,
        position=PositionGains(kp=(460.0, 1650.0), ki=(1.3, 1200.0), kd=(30.0, 250.0)),
        force=ForceGains(kp=(0.4, 0.3), ki=(240.0, 220.0), tau_max=(0.004, 0.1), damping=(0.0, 0.0)),
    )


def _default_params() -> ControllerParams:
    """The project's controller (module docstring, additions 1-10)."""
    return ControllerParams(
        rate_hz=1000.0,
        # 6: ~15 Hz joint-space position servo (q1: I1 ~ 3.4 kg m^2), was 460 / 1.3 / 30
        position=PositionGains(kp=(20000.0, 20000.0), ki=(1000.0, 1000.0), kd=(300.0, 300.0)),
        # 15b's PI with a stiffer P (3 vs 0.4/0.3) now that 2 damps the contact mode, and a wider
        # limiter (tau'_e integrates at up to Kfi tau_max = 110 N/s on joint 2, paper: 22 N/s)
        force=ForceGains(kp=(3.0, 3.0), ki=(240.0, 220.0), tau_max=(0.02, 0.5), damping=(3000.0, 0.0)),
        low_rate=LowRateGains(
            below_hz=500.0,
            # 7: 120 Hz: position servo at ~6 Hz, force loop integral-only, no damping (unstable there)
            position=PositionGains(kp=(4400.0, 4400.0), ki=(200.0, 200.0), kd=(170.0, 170.0)),
            force=ForceGains(kp=(0.0, 0.0), ki=(50.0, 50.0), tau_max=(0.004, 0.1), damping=(0.0, 0.0)),
            # 8, 9: built but OFF -- on the bus stack it still loses contact and Fig 9 safe-stops
            # (module docstring); enable with kp = ki = 0 to experiment
            observer=ContactObserverParams(enabled=False, weight_input=10.0, disturbance_walk=0.3,
                                           hand_walk=1e-3)),
        # 10: quiet hold gains near the setpoint: ~3 Hz creep loop on a 15 Hz filtered force
        hold=ForceHold(kp=(1.0, 1.0), ki=(40.0, 40.0), force_cutoff_hz=15.0, error_band=0.6,
                       velocity_band=0.002, release_s=0.02),
        force_cutoff_hz=100.0,          # 3
        damping_crossover_hz=10.0,      # 2
        contact_stiffness=4.235e5,      # 2: Kw Kr / (Kw + Kr), 8e5 and 9e5 N/m
        anti_windup=True,               # 4
        integral_limit=(20.0, 50.0),    # 4
        position_integral_limit=(20.0, 50.0),
        friction_comp=(5.0, 3.5),       # 5: Appendix A's Coulomb friction
        friction_band=(0.01, 0.005),
    )


def presets() -> dict[str, ControllerParams]:
    """The shipped controller presets: ``paper`` and ``default``."""
    return {"paper": _paper_params(), "default": _default_params()}


def make_controller(preset: str | ControllerParams = "default", rate_hz: float | None = None,
                    kinematics: Kinematics | None = None) -> HybridController:
    """A controller from a preset name (or params), at the preset's rate unless rate_hz is given."""
    if isinstance(preset, str):
        table = presets()
        if preset not in table:
            raise ValueError(f"preset: {preset!r} is not one of {', '.join(map(repr, table))}")
        preset = table[preset]
    return HybridController(preset, rate_hz=rate_hz, kinematics=kinematics)


__all__ = ["Fault", "ConstraintFrame", "PositionGains", "ForceGains", "ForceHold", "LowRateGains", "ControllerParams", "Kinematics",
           "PlanarArm", "ControlOutput", "HybridController", "presets", "make_controller", "replace"]
