"""The controller's stages: each addition to the law of hil/control/law.py, a small part of its own.

A stage has its parameters (a frozen dataclass, built from the preset's YAML), its own state,
``reset(cycle)`` (re-seed from the measured state in the ``Cycle`` record: q, x_c, f_c) and one
method per hook point of the law it acts at (law.py's module docstring: ``reference``, ``measure``, ``schedule``,
``task_force``, ``integrals``, ``joint_torque``, ``after``), each one call per cycle that reads
what it needs from the cycle record and adds its contribution.  ``bind(law)`` runs once at
construction (a stage may replace the law's gains there).  A preset lists its stages in order as
a mapping name -> parameters (``kind`` defaults to the name); every stage takes
``enabled: false`` (ablation: ``--set controller.stages.damping.enabled=false``) and an active
servo-rate range ``min_rate_hz <= rate < max_rate_hz`` (0: no bound).  Rig constants come from
``params.model`` only.  Why each stage exists and what it measured: docs/controller.md.

Per cycle the hooks are plain float arithmetic: the 2-DOF case written out beside the general
loop (the same floats: tests/hil/test_controller_equivalence.py runs the original code beside
it), the filters as one ``Biquads`` bank per stage, ``clip`` for max(-b, min(b, x)).  A stage may
name the Cycle fields its hooks read (``reads``, optional; docs/controller.md "Cost of a step").

    force_filter  2nd-order Butterworth low-pass on ^C F for 15b            (hook measure)
    velocity_filter  2nd-order low-pass on the task velocity for (12b)      (hook measure)
    governor      scales 15b's Kfp down while the sensed force rings        (hook schedule)
    gain_set      another set of 15a / 15b gains (e.g. for slow servos)     (bind only)
    hold          quiet force-hold gains near the setpoint, blended         (hook schedule)
    damping       -J_C^T S D v_rel: damping in the force subspace           (hook task_force)
    friction_ff   Coulomb friction fed forward along the asked joint rate   (hook joint_torque)
    anti_windup   conditional integration + bounded integrals               (bind, hook integrals)
    observer      contact observer + force loop designed on the sampled model (observer.py)
    washout       damping along S on the encoder velocity through a washout  (hook task_force)
    inertia_ff    the trajectory's joint accelerations times the model inertia (hook joint_torque)
    prefilter     low-pass on the force reference                          (hook reference)
"""
from __future__ import annotations

import math
from dataclasses import dataclass, field
from typing import Literal

from hybrid_hil.hil.control.linalg import clip, matvec
from hybrid_hil.hil.control.params import ForceGains, PositionGains, check_pos, check_vec


# ------------------------------------------------------------------------------ filters

class Biquad:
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


NYQUIST_FRACTION = 0.45
"""A low-pass at or above this fraction of the servo rate could not act: it is left out."""


def can_filter(cutoff_hz: float, rate_hz: float) -> bool:
    return 0.0 < cutoff_hz < NYQUIST_FRACTION * rate_hz


class _Pass:
    """The identity, where a filter could not act."""

    __slots__ = ()

    def seed(self, x: float) -> None:
        pass

    def __call__(self, x: float) -> float:
        return x


def lowpass(cutoff_hz: float, rate_hz: float) -> Biquad | _Pass:
    return Biquad(rate_hz, cutoff_hz) if can_filter(cutoff_hz, rate_hz) else _Pass()


class Biquads:
    """``n`` channels of one ``Biquad`` design, stepped together: ``step(xs)`` filters one sample
    of each channel into a new list (``Biquad``'s arithmetic, the same floats; n = 2 written out)."""

    __slots__ = ("n", "coef", "state")

    def __init__(self, fs: float, fc: float, n: int) -> None:
        b = Biquad(fs, fc)
        self.n = n
        self.coef = (b.b0, b.b1, b.b2, b.a1, b.a2)
        self.seed([0.0] * n)

    def seed(self, xs) -> None:
        """Each channel at rest at its value of ``xs``."""
        # (x1, x2, y1, y2) of each channel, one flat tuple
        self.state = tuple(v for x in xs for v in (x, x, x, x))

    def step(self, xs) -> list[float]:
        b0, b1, b2, a1, a2 = self.coef
        if self.n == 2:
            u0, u1 = xs
            p1, p2, r1, r2, q1, q2, t1, t2 = self.state
            y0 = b0 * u0 + b1 * p1 + b2 * p2 - a1 * r1 - a2 * r2
            y1 = b0 * u1 + b1 * q1 + b2 * q2 - a1 * t1 - a2 * t2
            self.state = (u0, p1, y0, r1, u1, q1, y1, t1)
            return [y0, y1]
        out, state, st = [], [], self.state
        for i, x in enumerate(xs):
            x1, x2, y1, y2 = st[4 * i: 4 * i + 4]
            y = b0 * x + b1 * x1 + b2 * x2 - a1 * y1 - a2 * y2
            state += (x, x1, y, y1)
            out.append(y)
        self.state = tuple(state)
        return out


class _Passes:
    """The identity on n channels, where a filter could not act."""

    __slots__ = ()

    def seed(self, xs) -> None:
        pass

    def step(self, xs) -> list[float]:
        return list(xs)


def lowpasses(cutoff_hz: float, rate_hz: float, n: int) -> Biquads | _Passes:
    """``lowpass`` on n channels."""
    return Biquads(rate_hz, cutoff_hz, n) if can_filter(cutoff_hz, rate_hz) else _Passes()


# ------------------------------------------------------------------------------ base

@dataclass(frozen=True)
class StageParams:
    """What every stage takes."""

    kind: str = ""
    enabled: bool = True
    min_rate_hz: float = 0.0
    """Active from this servo rate up, Hz (0: no lower bound)."""
    max_rate_hz: float = 0.0
    """Active below this servo rate, Hz (0: no upper bound)."""

    def __post_init__(self) -> None:
        check_pos(self, "min_rate_hz", "max_rate_hz", zero_ok=True)

    def check(self, n: int, model) -> None:
        """Lengths against the N task DOFs / joints and the rig model it reads (ValueError naming the field)."""

    def active_at(self, rate_hz: float) -> bool:
        return self.enabled and rate_hz >= self.min_rate_hz and (self.max_rate_hz <= 0.0 or rate_hz < self.max_rate_hz)


def _len(name: str, v: tuple, n: int) -> None:
    if len(v) != n:
        raise ValueError(f"{name}: needs {n} values (one per DOF), got {len(v)}")


class Stage:
    """A part of the controller with its own state; hooks are the methods a subclass defines."""

    Params = StageParams
    reads: tuple[str, ...] | None = None
    """The Cycle fields the stage's hooks read, or None: any (optional).  Where every stage names
    them, the law leaves the fields no stage reads unfilled (None) on the 2-DOF path, so a hook
    that reads a field its stage does not name fails at once (a subclass that reads more than its
    parent names extends ``reads``, or sets it to None)."""

    def __init__(self, name: str, p: StageParams, params, rate_hz: float) -> None:
        """params: the whole ControllerParams (for n and the rig model)."""
        self.name = name
        self.p = p
        self.n = params.n
        self.rate_hz = rate_hz
        self.dt = 1.0 / rate_hz
        self.model = params.model
        self.law = None

    @classmethod
    def acts_at(cls, p: StageParams, rate_hz: float) -> bool:
        """Whether the stage could act at this servo rate (beyond its min/max range)."""
        return True

    def bind(self, law) -> None:
        """Once, at the law's construction (after the law's own gains are set)."""
        self.law = law

    def reset(self, c) -> None:
        """Re-seed from the measured state (c.q, c.x_c, c.f_c)."""

    def implements(self, hook: str) -> bool:
        return callable(getattr(type(self), hook, None))


# ------------------------------------------------------------------------------ force_filter

@dataclass(frozen=True)
class ForceFilterParams(StageParams):
    cutoff_hz: float = 100.0
    """Hz; the stage is left out at servo rates where it could not act (cutoff >= 0.45 x rate)."""

    def __post_init__(self) -> None:
        super().__post_init__()
        check_pos(self, "cutoff_hz")


class ForceFilter(Stage):
    """^C F through a 2nd-order Butterworth low-pass for 15b (and the stages after it)."""

    Params = ForceFilterParams
    reads = ("f",)

    @classmethod
    def acts_at(cls, p, rate_hz):
        return can_filter(p.cutoff_hz, rate_hz)

    def __init__(self, *a) -> None:
        super().__init__(*a)
        self._flt = Biquads(self.rate_hz, self.p.cutoff_hz, self.n)

    def reset(self, c) -> None:
        self._flt.seed(c.f_c)

    def measure(self, c) -> None:
        c.f = self._flt.step(c.f)


# ------------------------------------------------------------------------------ velocity_filter

@dataclass(frozen=True)
class VelocityFilterParams(StageParams):
    cutoff_hz: float = 60.0
    """2nd-order Butterworth low-pass on the task velocity J_C qdot that (12b) acts on, Hz; the
    stage is left out where it could not act (cutoff >= 0.45 x the servo rate)."""

    def __post_init__(self) -> None:
        super().__post_init__()
        check_pos(self, "cutoff_hz")


class VelocityFilter(Stage):
    """The finite-difference task velocity through a low-pass before (12b): keeps the position
    loop's D term from pumping the wrist-hand mode across the position DOFs (~210-270 Hz, eq 18
    without the surface), which a 250-600 Hz servo samples ~150 deg late."""

    Params = VelocityFilterParams
    reads = ("vel",)

    @classmethod
    def acts_at(cls, p, rate_hz):
        return can_filter(p.cutoff_hz, rate_hz)

    def __init__(self, *a) -> None:
        super().__init__(*a)
        self._flt = Biquads(self.rate_hz, self.p.cutoff_hz, self.n)

    def reset(self, c) -> None:
        self._flt.seed([0.0] * self.n)

    def measure(self, c) -> None:
        c.vel = self._flt.step(c.vel)


# ------------------------------------------------------------------------------ governor

@dataclass(frozen=True)
class GovernorParams(StageParams):
    band_hz: float = 50.0
    """The sensed force above this (F - its 2nd-order low-pass), Hz, is what the governor watches."""
    window_hz: float = 5.0
    """First-order smoothing of its mean square, Hz."""
    level: float = 0.5
    """RMS of that band, N, above which 15b's Kfp is scaled down by level / RMS (the sensor's
    own noise there: ~0.16 N at 1 kHz)."""
    min_scale: float = 0.33
    """The smallest Kfp scale."""
    recover_s: float = 2.0
    """Time for the scale to climb from min_scale back to 1 once the band is quiet, s."""
    reference_gate: float = 0.5
    """No detuning while F_d is more than this away from its 2 Hz low-pass, N, and for
    ``gate_hold_s`` after: a force step and the impact after it ring that band too, and the step
    needs the full gain."""
    gate_hold_s: float = 0.3

    def __post_init__(self) -> None:
        super().__post_init__()
        check_pos(self, "band_hz", "window_hz", "level", "min_scale", "recover_s", "reference_gate")
        check_pos(self, "gate_hold_s", zero_ok=True)
        if self.min_scale > 1.0:
            raise ValueError(f"min_scale: must be <= 1, got {self.min_scale!r}")


class Governor(Stage):
    """Detunes 15b's proportional gain when the sensed force rings above ``band_hz``.

    On a surface stiffer than the model (Kr 3e6 instead of 9e5) the wrist-hand mode of eq (18)
    moves up (~400 Hz) and the force loop's P term, with the force filter's lag, drives a limit
    cycle there (aliased ~310 Hz at 1 kHz) that bounces the hand off; with Kfp x 0.33 it is stable.
    The governor measures that band and scales Kfp by level / RMS (at once), climbing back over
    ``recover_s`` once it is quiet: gain scheduling on what the controller can see, not on a
    stiffness it cannot know."""

    Params = GovernorParams
    reads = ("f_c", "f_d", "kfp")

    @classmethod
    def acts_at(cls, p, rate_hz):
        return can_filter(p.band_hz, rate_hz)

    def __init__(self, *a) -> None:
        super().__init__(*a)
        self._lp = Biquads(self.rate_hz, self.p.band_hz, self.n)
        self._a = 1.0 - math.exp(-2.0 * math.pi * self.p.window_hz * self.dt)
        self._rise = (1.0 - self.p.min_scale) * self.dt / self.p.recover_s
        self._l2 = self.p.level * self.p.level
        self.scale = 1.0
        self._ms = [0.0] * self.n
        self._hold_n = int(round(self.p.gate_hold_s / self.dt))
        self._gate = 0
        self._ra = 1.0 - math.exp(-2.0 * math.pi * 2.0 * self.dt)
        self._ref = [0.0] * self.n

    def reset(self, c) -> None:
        self._lp.seed(c.f_c)
        self._ms = [0.0] * self.n
        self.scale = 1.0
        self._gate = 0
        self._ref = None

    def schedule(self, c) -> None:
        s, f_c, f_d, a = self.law.s, c.f_c, c.f_d, self._a
        ms = self._ms
        if self._ref is None:
            self._ref = list(f_d)
        ref, ra = self._ref, self._ra
        lp = self._lp.step(f_c)
        worst = 0.0
        gated = False
        for i in range(self.n):
            h = f_c[i] - lp[i]
            ms[i] += a * (h * h - ms[i])
            ref[i] += ra * (f_d[i] - ref[i])
            if s[i]:
                worst = max(worst, ms[i])
                gated = gated or abs(f_d[i] - ref[i]) > self.p.reference_gate
        if gated:
            self._gate = self._hold_n
        elif self._gate:
            self._gate -= 1
        target = math.sqrt(self._l2 / worst) if worst > self._l2 and not self._gate else 1.0
        scale = min(1.0, self.scale + self._rise)
        self.scale = scale = max(self.p.min_scale, min(scale, target))
        if scale < 1.0:
            c.kfp = [k * scale for k in c.kfp]


# ------------------------------------------------------------------------------ gain_set

@dataclass(frozen=True)
class GainSetParams(StageParams):
    position: PositionGains = field(default_factory=PositionGains)
    force: ForceGains = field(default_factory=ForceGains)

    def check(self, n: int, model) -> None:
        _len("position.kp", self.position.kp, n)
        _len("force.kp", self.force.kp, n)


class GainSet(Stage):
    """Replaces the law's 15a / 15b gains (in its rate range): loop gains a 1 kHz servo supports
    make a 120 Hz servo unstable."""

    Params = GainSetParams
    reads = ()

    def bind(self, law) -> None:
        super().bind(law)
        g, f = self.p.position, self.p.force
        law.kpp, law.kpi, law.kpd = list(g.kp), list(g.ki), list(g.kd)
        law.kfp, law.kfi, law.tau_max = list(f.kp), list(f.ki), list(f.tau_max)


# ------------------------------------------------------------------------------ hold

@dataclass(frozen=True)
class HoldParams(StageParams):
    kp: tuple[float, ...] = (1.0, 1.0)
    """15b's Kfp while holding, per joint."""
    ki: tuple[float, ...] = (40.0, 40.0)
    """15b's Kfi while holding, 1/s."""
    cutoff_hz: float = 15.0
    """2nd-order Butterworth low-pass on ^C F for the hold gains, Hz."""
    error_band: float = 0.3
    """|F_d - F| (on the hold filter's force), N, at which the main gains are fully in."""
    velocity_band: float = 0.002
    """|v_s| (the surface-velocity estimate) along force DOFs, or |Xdot_d| along position
    DOFs, m/s, at which the main gains are fully in."""
    release_s: float = 0.02
    """Time for the blend to go back to the hold gains, s (it goes to the main gains at once)."""

    def __post_init__(self) -> None:
        super().__post_init__()
        check_vec("kp", self.kp, nonneg=True)
        check_vec("ki", self.ki, nonneg=True)
        if len(self.kp) != len(self.ki):
            raise ValueError(f"ki: needs as many values as kp ({len(self.kp)}), got {len(self.ki)}")
        check_pos(self, "cutoff_hz", "error_band", "velocity_band", "release_s")

    def check(self, n: int, model) -> None:
        _len("kp", self.kp, n)


class Hold(Stage):
    """Quiet force hold: near the setpoint with nothing moving, 15b's P and I act on a more
    heavily filtered force with the hold gains; a force error, a surface-velocity estimate or a
    trajectory speed brings the main gains back at once (blend w: 1 main, 0 hold; the largest
    over the DOFs), and they go back over ``release_s``.  The integral is kept as its torque, so
    the gain change does not bump it."""

    Params = HoldParams
    reads = ("f_d", "xd_d", "f", "f_c", "v_s", "kfp", "kfi")

    def __init__(self, *a) -> None:
        super().__init__(*a)
        p = self.p
        self._kp, self._ki = list(p.kp), list(p.ki)
        self._flt = lowpasses(p.cutoff_hz, self.rate_hz, self.n)
        self._eb, self._vb = 1.0 / p.error_band, 1.0 / p.velocity_band
        self._rel = self.dt / p.release_s
        self.weight = 1.0
        """Last cycle's blend of the main gains (1) and the hold gains (0)."""

    def reset(self, c) -> None:
        self._flt.seed(c.f_c)
        self.weight = 1.0

    def bind(self, law) -> None:
        super().bind(law)
        self._s = law.s

    def schedule(self, c) -> None:
        n = self.n
        s = self._s
        f_d, xd_d, f_main = c.f_d, c.xd_d, c.f
        fh = self._flt.step(c.f_c)
        vs = c.v_s      # the surface-velocity estimate: last cycle's (None: no stage estimates it)
        eb, vb = self._eb, self._vb
        if n == 2:
            # the loop below, written out; ``x if x > w else w`` is max(w, x) as the builtin picks
            # it (the same float, NaN and signed zeros included) without its ~0.25 us of argument
            # parsing, and ``d if d >= 0.0 else -d`` stands for abs(d): they differ only for d = -0.0
            # (and a NaN's sign), which never beat w >= 0.0 in ``x > w`` (bit-identical w)
            (fd0, fd1), (fm0, fm1), (fh0, fh1) = f_d, f_main, fh
            v0, v1 = vs if vs is not None else (0.0, 0.0)
            s0, s1 = s
            w = 0.0
            if s0:
                d = fd0 - fh0
                x = (d if d >= 0.0 else -d) * eb
                w = x if x > w else w
                d = fd0 - fm0
                x = (d if d >= 0.0 else -d) * 0.5 * eb
                w = x if x > w else w
                x = (v0 if v0 >= 0.0 else -v0) * vb
                w = x if x > w else w
            else:
                d = xd_d[0]
                x = (d if d >= 0.0 else -d) * vb
                w = x if x > w else w
            if s1:
                d = fd1 - fh1
                x = (d if d >= 0.0 else -d) * eb
                w = x if x > w else w
                d = fd1 - fm1
                x = (d if d >= 0.0 else -d) * 0.5 * eb
                w = x if x > w else w
                x = (v1 if v1 >= 0.0 else -v1) * vb
                w = x if x > w else w
            else:
                d = xd_d[1]
                x = (d if d >= 0.0 else -d) * vb
                w = x if x > w else w
            x = self.weight - self._rel
            w = x if x > w else w
            w = w if w < 1.0 else 1.0       # min(1.0, w)
            self.weight = w
            wq = 1.0 - w
            (kp0, kp1), (ki0, ki1), (hp0, hp1), (hi0, hi1) = c.kfp, c.kfi, self._kp, self._ki
            c.f_pi = [w * fm0 + wq * fh0, w * fm1 + wq * fh1]
            c.kfp = [w * kp0 + wq * hp0, w * kp1 + wq * hp1]
            c.kfi = [w * ki0 + wq * hi0, w * ki1 + wq * hi1]
            return
        w = 0.0
        for i in range(n):
            if s[i]:
                # the main filter's error (at twice the band: its noise) sees a sudden change first
                w = max(w, abs(f_d[i] - fh[i]) * eb, abs(f_d[i] - f_main[i]) * 0.5 * eb,
                        abs(vs[i] if vs is not None else 0.0) * vb)
            else:
                w = max(w, abs(xd_d[i]) * vb)     # the trajectory slides the joints
        w = min(1.0, max(w, self.weight - self._rel))
        wq = 1.0 - w
        self.weight = w
        kfp, kfi, hkp, hki = c.kfp, c.kfi, self._kp, self._ki
        c.f_pi = [w * f_main[i] + wq * fh[i] for i in range(n)]
        c.kfp = [w * kfp[i] + wq * hkp[i] for i in range(n)]
        c.kfi = [w * kfi[i] + wq * hki[i] for i in range(n)]


# ------------------------------------------------------------------------------ damping

@dataclass(frozen=True)
class DampingParams(StageParams):
    gain: tuple[float, ...] = (3000.0, 0.0)
    """Damping along each TASK DOF of {C} (used along force DOFs only), N*s/m."""
    crossover_hz: float = 10.0
    """Low-pass (2nd-order Butterworth) of the surface-velocity estimate, Hz."""

    def __post_init__(self) -> None:
        super().__post_init__()
        check_vec("gain", self.gain, nonneg=True)
        check_pos(self, "crossover_hz", zero_ok=True)

    def check(self, n: int, model) -> None:
        _len("gain", self.gain, n)


class Damping(Stage):
    """Active damping in the force subspace: f_ff -= S D v_rel (so tau_f gains -J_C^T S D v_rel).

    v_rel is the hand velocity RELATIVE to the surface, so the damping does not resist following
    a moving surface: v_rel = v - LPF(v_s), v = J_C qdot, v_s = v - (d/dt F) / K_contact an
    estimate of the surface velocity (K_contact from the rig model: the wrist and surface springs
    in series), low-passed at ``crossover_hz``.  Sets ``c.v_s``."""

    Params = DampingParams
    reads = ("vel", "f", "f_ff")

    def __init__(self, *a) -> None:
        super().__init__(*a)
        self._kfd = [0.0] * self.n
        self._flt = lowpasses(self.p.crossover_hz, self.rate_hz, self.n)
        self._kci = (1.0 / self.model.contact_stiffness) / self.dt
        self._fp = [0.0] * self.n

    def bind(self, law) -> None:
        super().bind(law)
        self._kfd = [k * s for k, s in zip(self.p.gain, law.s)]

    def reset(self, c) -> None:
        self._fp = list(c.f_c)
        self._flt.seed([0.0] * self.n)

    def task_force(self, c) -> None:
        n = self.n
        vel, f, fp, kci, kfd = c.vel, c.f, self._fp, self._kci, self._kfd
        if n == 2:      # as below, written out
            (v0, v1), (f0, f1), (p0, p1), (k0, k1), (ff0, ff1) = vel, f, fp, kfd, c.f_ff
            c.v_s = vs = self._flt.step([v0 - (f0 - p0) * kci, v1 - (f1 - p1) * kci])
            c.f_ff = [ff0 - k0 * (v0 - vs[0]), ff1 - k1 * (v1 - vs[1])]
            self._fp = f
            return
        vs = self._flt.step([vel[j] - (f[j] - fp[j]) * kci for j in range(n)])
        ff = c.f_ff
        c.f_ff = [ff[j] - kfd[j] * (vel[j] - vs[j]) for j in range(n)]
        c.v_s = vs
        self._fp = f


# ------------------------------------------------------------------------------ friction_ff

@dataclass(frozen=True)
class FrictionParams(StageParams):
    band: tuple[float, ...] = (0.01, 0.005)
    """Joint speed (rad/s, m/s) at which the feed-forward is fully on (linear below)."""
    scale: float = 1.0
    """Fraction of the rig model's Coulomb friction fed forward."""
    breakaway: float = 0.0
    """While a joint is measured at rest (|qdot| below its band) feed this fraction of the
    model's static-over-Coulomb excess forward on top (0: Coulomb only, 1: the static level)."""

    def __post_init__(self) -> None:
        super().__post_init__()
        check_vec("band", self.band, positive=True)
        check_pos(self, "scale", "breakaway", zero_ok=True)
        if self.breakaway > 1.0:
            raise ValueError(f"breakaway: must be <= 1, got {self.breakaway!r}")

    def check(self, n: int, model) -> None:
        _len("band", self.band, n)
        _len("model.friction", model.friction, n)


class FrictionFF(Stage):
    """Coulomb friction (the rig model's) fed forward in the direction of the joint velocity the
    constraints ask for, J_C^-1 ((I - S) Xdot_d + S v_s) (eq 14a applied to the rate; v_s the
    surface-velocity estimate where a stage gives one), ramped in over ``band``; added to tau_p.
    Without it the position servo lags by tau_c / Kpp whenever the trajectory moves a joint."""

    Params = FrictionParams
    reads = ("xd_d", "v_s", "jinv", "qd", "tau_p")

    def __init__(self, *a) -> None:
        super().__init__(*a)
        self._fc = [self.p.scale * x for x in self.model.friction] if self.p.scale != 1.0 else list(self.model.friction)
        self._band = list(self.p.band)
        b = self.p.breakaway
        self._fs = [self.p.scale * (c + b * (s - c)) for c, s in zip(self.model.friction, self.model.static_friction)] \
            if b > 0.0 else None
        self._s = self._ns = None

    def bind(self, law) -> None:
        super().bind(law)
        self._s, self._ns = law.s, law.ns

    def joint_torque(self, c) -> None:
        n = self.n
        if n == 2:      # as below, written out
            (s0, s1), (n0, n1), (xd0, xd1), vs = self._s, self._ns, c.xd_d, c.v_s
            if vs is not None:
                a0, a1 = n0 * xd0 + s0 * vs[0], n1 * xd1 + s1 * vs[1]
            else:
                a0, a1 = n0 * xd0, n1 * xd1
            (i00, i01), (i10, i11) = c.jinv
            (b0, b1), (f0, f1), (tp0, tp1) = self._band, self._fc, c.tau_p
            if self._fs is not None:
                qd0, qd1 = c.qd
                if abs(qd0) < b0:
                    f0 = self._fs[0]
                if abs(qd1) < b1:
                    f1 = self._fs[1]
            # clip(r, 1.0) inlined (linalg.clip's two comparisons, the same float)
            r = (i00 * a0 + i01 * a1) / b0
            r = r if r < 1.0 else 1.0
            r0 = r if r > -1.0 else -1.0
            r = (i10 * a0 + i11 * a1) / b1
            r = r if r < 1.0 else 1.0
            r1 = r if r > -1.0 else -1.0
            c.tau_p = [tp0 + f0 * r0, tp1 + f1 * r1]
            return
        rn = range(n)
        s, ns = self.law.s, self.law.ns
        xd_d, vs, jinv = c.xd_d, c.v_s, c.jinv
        if vs is not None:
            xdd = [ns[j] * xd_d[j] + s[j] * vs[j] for j in rn]
        else:
            xdd = [ns[j] * xd_d[j] for j in rn]
        qdd = matvec(jinv, xdd)
        fc, band, tp = self._fc, self._band, c.tau_p
        if self._fs is not None:
            qd = c.qd
            fc = [self._fs[i] if abs(qd[i]) < band[i] else fc[i] for i in rn]
        c.tau_p = [tp[i] + fc[i] * clip(qdd[i] / band[i], 1.0) for i in rn]


# ------------------------------------------------------------------------------ anti_windup

@dataclass(frozen=True)
class AntiWindupParams(StageParams):
    integral_limit: tuple[float, ...] = (0.0, 0.0)
    """Bound on each joint's force-integral torque |Kfi int tau'_e|, N*m / N (0: none)."""
    position_integral_limit: tuple[float, ...] = (0.0, 0.0)
    """Bound on each joint's |Kpi int q_e|, N*m / N (0: none)."""

    def __post_init__(self) -> None:
        super().__post_init__()
        check_vec("integral_limit", self.integral_limit, nonneg=True)
        check_vec("position_integral_limit", self.position_integral_limit, nonneg=True)

    def check(self, n: int, model) -> None:
        _len("integral_limit", self.integral_limit, n)
        _len("position_integral_limit", self.position_integral_limit, n)


class AntiWindup(Stage):
    """Conditional integration (neither integral moves on a cycle whose output is clipped at
    tau_limit) and bounded integral terms."""

    Params = AntiWindupParams
    reads = ("ip_new", "if_new")

    def __init__(self, *a) -> None:
        super().__init__(*a)
        self._fl = [x if x > 0.0 else math.inf for x in self.p.integral_limit]
        self._pl = [x if x > 0.0 else math.inf for x in self.p.position_integral_limit]

    def bind(self, law) -> None:
        super().bind(law)
        law.conditional_integration = True

    def integrals(self, c) -> None:
        kpi = self.law.kpi
        ip, if_ = c.ip_new, c.if_new
        if self.n == 2:     # the loop below, written out (clip: max(-b, min(b, x)), the same float)
            (k0, k1), (p0, p1), (f0, f1) = kpi, self._pl, self._fl
            inf = math.inf
            # clip(x, b) inlined: m = x if x < b else b; m if m > -b else -b (the same float)
            if k0 > 0.0 and p0 < inf:
                b = p0 / k0
                m = ip[0]
                m = m if m < b else b
                ip[0] = m if m > -b else -b
            if k1 > 0.0 and p1 < inf:
                b = p1 / k1
                m = ip[1]
                m = m if m < b else b
                ip[1] = m if m > -b else -b
            if f0 < inf:
                m = if_[0]
                m = m if m < f0 else f0
                if_[0] = m if m > -f0 else -f0
            if f1 < inf:
                m = if_[1]
                m = m if m < f1 else f1
                if_[1] = m if m > -f1 else -f1
            return
        for i in range(self.n):
            pl = self._pl[i]
            if kpi[i] > 0.0 and pl < math.inf:
                b = pl / kpi[i]
                ip[i] = clip(ip[i], b)
            fl = self._fl[i]
            if fl < math.inf:
                if_[i] = clip(if_[i], fl)


# ------------------------------------------------------------------------------ washout

@dataclass(frozen=True)
class WashoutParams(StageParams):
    gain: tuple[float, ...] = (300.0, 0.0)
    """Gain along each TASK DOF of {C} (used along force DOFs only): N*s/m on the velocity, N/m
    on the position.  Negative: the opposite sign (positive feedback), for sampled-loop phase."""
    signal: Literal["velocity", "position"] = "velocity"
    """What is washed out: J_C qdot, or ^C X (its change: the washout removes the offset)."""
    washout_hz: float = 2.0
    """Corner of each first-order washout (high-pass), Hz."""
    order: int = 1
    """Washouts in cascade: 2 also takes out a steady ramp (a surface at constant speed)."""

    def __post_init__(self) -> None:
        super().__post_init__()
        check_vec("gain", self.gain)
        check_pos(self, "washout_hz")
        if self.order not in (1, 2):
            raise ValueError(f"order: must be 1 or 2, got {self.order!r}")

    def check(self, n: int, model) -> None:
        _len("gain", self.gain, n)


class Washout(Stage):
    """Feedback along S of the hand's velocity (or position) through a washout:
    f_ff -= S D HPF(J_C qdot)  (or S K HPF(^C X)).

    Needs no force rate (which the wrist mode aliases into at slow servos) and no contact
    stiffness; the washout lets the hand follow a surface moving at a steady speed.  At slow
    servos the ~1-sample lag of the sampled loop shifts the contact mode's phase by 80-150 deg,
    where velocity feedback no longer damps it; the position through a washout, with a negative
    gain (positive feedback), is then in damping phase over the whole 25-50 Hz band."""

    Params = WashoutParams
    reads = ("x_c", "vel", "f_ff")

    def __init__(self, *a) -> None:
        super().__init__(*a)
        self._a = 1.0 - math.exp(-2.0 * math.pi * self.p.washout_hz * self.dt)
        self._pos = self.p.signal == "position"
        self.reads = ("x_c" if self._pos else "vel", "f_ff")
        self._two = self.p.order == 2
        self._kd = [0.0] * self.n

    def bind(self, law) -> None:
        super().bind(law)
        self._kd = [k * s for k, s in zip(self.p.gain, law.s)]

    def reset(self, c) -> None:
        x0 = list(c.x_c) if self._pos else [0.0] * self.n
        self._lp1 = list(x0)
        self._lp2 = [0.0] * self.n

    def task_force(self, c) -> None:
        a, kd, ff = self._a, self._kd, c.f_ff
        sig = c.x_c if self._pos else c.vel
        lp1, lp2 = self._lp1, self._lp2
        if self.n == 2:     # the loop below, written out
            (x0, x1), (l0, l1) = sig, lp1
            lp1[0] = l0 = l0 + a * (x0 - l0)
            lp1[1] = l1 = l1 + a * (x1 - l1)
            h0, h1 = x0 - l0, x1 - l1
            if self._two:
                m0, m1 = lp2
                lp2[0] = m0 = m0 + a * (h0 - m0)
                lp2[1] = m1 = m1 + a * (h1 - m1)
                h0, h1 = h0 - m0, h1 - m1
            (k0, k1), (ff0, ff1) = kd, ff
            c.f_ff = [ff0 - k0 * h0, ff1 - k1 * h1]
            return
        hp = [0.0] * self.n
        for j in range(self.n):
            lp1[j] += a * (sig[j] - lp1[j])
            h = sig[j] - lp1[j]
            if self._two:
                lp2[j] += a * (h - lp2[j])
                h -= lp2[j]
            hp[j] = h
        c.f_ff = [ff[j] - kd[j] * hp[j] for j in range(self.n)]


# ------------------------------------------------------------------------------ inertia_ff

@dataclass(frozen=True)
class InertiaParams(StageParams):
    scale: float = 1.0
    """Fraction of the rig model's joint inertia fed forward."""
    centripetal: bool = True
    """Also the velocity-product terms of the polar arm (eq 5: I1(q2) = the model's I1_coeffs)."""

    def __post_init__(self) -> None:
        super().__post_init__()
        check_pos(self, "scale", zero_ok=True)

    def check(self, n: int, model) -> None:
        _len("model.joint_inertia", model.joint_inertia, n)


class InertiaFF(Stage):
    """The joint accelerations the position trajectory asks for, fed forward: tau_p += M qdd_d.

    qdot_d = J_C^-1 (I - S) Xdot_d each cycle, qdd_d its backward difference over the servo
    period (which carries the J-dot term of a curved path); M the rig model's diagonal joint
    inertia (joint 1 from I1(q2) when the model gives I1_coeffs and N = 2).  With
    ``centripetal`` (the 2-DOF polar arm of eq 5): + I1'(q2) q1dot q2dot on joint 1 and
    - I1'(q2) q1dot^2 / 2 on joint 2, on the asked joint rates."""

    Params = InertiaParams
    reads = ("xd_d", "jinv", "q", "tau_p")

    def __init__(self, *a) -> None:
        super().__init__(*a)
        self._m = [self.p.scale * x for x in self.model.joint_inertia]
        self._i1 = self.model.I1_coeffs if self.n == 2 else ()
        self._qdp = None
        self._inv_dt = 1.0 / self.dt
        self._scale = self.p.scale
        self._cent = bool(self._i1) and self.p.centripetal
        self._ns = None

    def bind(self, law) -> None:
        super().bind(law)
        self._ns = law.ns

    def reset(self, c) -> None:
        self._qdp = None

    def joint_torque(self, c) -> None:
        n = self.n
        if n == 2:      # as below, written out
            (n0, n1), (xd0, xd1) = self._ns, c.xd_d
            (i00, i01), (i10, i11) = c.jinv
            a0, a1 = n0 * xd0, n1 * xd1
            w1, w2 = i00 * a0 + i01 * a1, i10 * a0 + i11 * a1
            prev = self._qdp
            self._qdp = (w1, w2)
            if prev is None:
                return
            m0, m1 = self._m
            k = self._scale
            i1 = self._i1
            if i1:
                c0, c1, c2 = i1
                q2 = c.q[1]
                m0 = k * (c0 + q2 * (c1 + c2 * q2))
            inv = self._inv_dt
            (tp0, tp1), (p1, p2) = c.tau_p, prev
            tau0 = tp0 + m0 * (w1 - p1) * inv
            tau1 = tp1 + m1 * (w2 - p2) * inv
            if self._cent:
                di1 = k * (c1 + 2.0 * c2 * q2)
                tau0 += di1 * w1 * w2
                tau1 -= 0.5 * di1 * w1 * w1
            c.tau_p = [tau0, tau1]
            return
        ns, xd_d = self.law.ns, c.xd_d
        qdd_d = matvec(c.jinv, [ns[j] * xd_d[j] for j in range(n)])
        prev = self._qdp
        self._qdp = qdd_d
        if prev is None:
            return
        m = self._m
        k = self.p.scale
        if self._i1:
            c0, c1, c2 = self._i1
            q2 = c.q[1]
            m = [k * (c0 + q2 * (c1 + c2 * q2)), m[1]]
        inv = self._inv_dt
        tp = c.tau_p
        tau = [tp[i] + m[i] * (qdd_d[i] - prev[i]) * inv for i in range(n)]
        if self._i1 and self.p.centripetal:
            di1 = k * (self._i1[1] + 2.0 * self._i1[2] * c.q[1])
            w1, w2 = qdd_d[0], qdd_d[1]
            tau[0] += di1 * w1 * w2
            tau[1] -= 0.5 * di1 * w1 * w1
        c.tau_p = tau


# ------------------------------------------------------------------------------ prefilter

@dataclass(frozen=True)
class PrefilterParams(StageParams):
    cutoff_hz: float = 8.0
    """2nd-order Butterworth low-pass on ^C F_d (force DOFs), Hz."""

    def __post_init__(self) -> None:
        super().__post_init__()
        check_pos(self, "cutoff_hz")


class Prefilter(Stage):
    """The force reference through a low-pass before the law (a step becomes a smooth rise the
    force loop can follow without overshoot).  The reported f_err stays against the raw F_d."""

    Params = PrefilterParams
    reads = ("f_d",)

    def __init__(self, *a) -> None:
        super().__init__(*a)
        self._flt = lowpasses(self.p.cutoff_hz, self.rate_hz, self.n)
        self._seeded = False

    def reset(self, c) -> None:
        self._seeded = False

    def reference(self, c) -> None:
        if not self._seeded:
            self._flt.seed(c.f_d)
            self._seeded = True
        c.f_d = self._flt.step(c.f_d)
