"""The controller as first written (before the cost work): the slow reference that
tests/hil/test_controller_equivalence.py runs side by side with today's.

``ReferenceController``: the law's general step, ``_x_c`` and ``_force_c`` and the linear algebra
they call, verbatim from ec224a8:hil/control/law.py and linalg.py.  The stage classes: each
subclasses today's (its Params) and replaces its state and hooks with the original ones
(ec224a8:hil/control/stages.py).  Not imported by the package.
"""
import math

from hybrid_hil.hil.control import stages
from hybrid_hil.hil.control.law import ControlOutput, Fault, HybridController


# -- ec224a8:hil/control/linalg.py ------------------------------------------------------------------

def matvec(a: list[list[float]], x: list[float]) -> list[float]:
    """A x (plain lists; the 2-DOF case written out: the per-cycle path)."""
    if len(x) == 2:
        r0, r1 = a
        return [r0[0] * x[0] + r0[1] * x[1], r1[0] * x[0] + r1[1] * x[1]]
    rn = range(len(x))
    return [sum(row[j] * x[j] for j in rn) for row in a]


def tmatvec(a: list[list[float]], x: list[float]) -> list[float]:
    """A^T x (plain lists)."""
    if len(x) == 2:
        r0, r1 = a
        return [r0[0] * x[0] + r1[0] * x[1], r0[1] * x[0] + r1[1] * x[1]]
    rn = range(len(x))
    return [sum(a[j][i] * x[j] for j in rn) for i in rn]


def frobenius2(a: list[list[float]]) -> float:
    """Sum of the squared entries."""
    return sum(v * v for row in a for v in row)


def invert(a: list[list[float]]) -> list[list[float]] | None:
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


# -- ec224a8:hil/control/law.py: the general step ------------------------------------------------

class ReferenceController(HybridController):
    """Today's construction and reset, the original per-cycle code."""

    def _x_c(self, lam) -> list[float]:
        """^C X = R_CB (Lambda - o) (3a)."""
        n = self.n
        d = [lam[i] - self._o[i] for i in range(n)]
        return d if self._rot_identity else matvec(self._rcb, d)

    def _force_c(self, q: list[float], f_h: list[float]) -> list[float] | None:
        """^C F = R_CB R(q1) ^H F (3b)."""
        try:
            rbh = self.kin.force_rotation(q)
        except (ValueError, ArithmeticError):
            return None
        fb = matvec(rbh, f_h)
        return fb if self._rot_identity else matvec(self._rcb, fb)

    def _step_n(self, q, wrench_H, x_d, xd_d, f_d) -> ControlOutput:
        """One cycle of eqs (12)-(16) (module docstring).

        q: joint positions (rad, m); wrench_H: the sensed force ^H F (N);
        x_d, xd_d: ^C X_d and ^C Xdot_d (position DOFs); f_d: ^C F_d (force DOFs).
        """
        n = self.n
        if self._fault:
            return self._faulted(self._fault)
        if not (len(q) == len(wrench_H) == len(x_d) == len(xd_d) == len(f_d) == n):
            raise ValueError(f"step: every input needs {n} values")
        isf = math.isfinite
        if not (all(map(isf, q)) and all(map(isf, wrench_H)) and all(map(isf, x_d)) and all(map(isf, xd_d))
                and all(map(isf, f_d))):
            return self._faulted(Fault.NONFINITE_INPUT)
        dt = self.dt
        s, ns = self.s, self.ns
        c = self.cycle
        q = [float(x) for x in q]
        rn = range(n)

        # (3a) ^C X, J_C = R_CB J; (3b) ^C F
        try:
            lam = self.kin.forward(q)
            jb = self.kin.jacobian(q)
        except (ValueError, ArithmeticError):
            return self._faulted(Fault.NONFINITE_STATE)
        x_c = self._x_c(lam)
        if self._rot_identity:
            jc = [list(row) for row in jb]
        else:
            r = self._rcb
            jc = [[sum(r[i][k] * jb[k][j] for k in rn) for j in rn] for i in rn]
        f_c = self._force_c(q, list(wrench_H))
        if f_c is None or not all(isf(x) for x in x_c) or not all(isf(x) for x in f_c):
            return self._faulted(Fault.NONFINITE_STATE)

        # singularity guard: Frobenius condition number of J_C
        jinv = invert(jc)
        if jinv is None:
            return self._faulted(Fault.SINGULAR, x_c, f_c)
        if not frobenius2(jc) * frobenius2(jinv) <= self._cond2:
            return self._faulted(Fault.SINGULAR, x_c, f_c)

        # qdot: finite difference over the servo period
        qp = self._qprev
        qd = [(q[i] - qp[i]) / dt for i in rn]
        self._qprev = q

        # (12a-c); x_err, f_err are reported against the caller's references
        x_err = [x_d[i] - x_c[i] for i in rn]
        vel = matvec(jc, qd)
        f_err = [f_d[i] - f_c[i] for i in rn]
        c.q, c.x_c, c.jc, c.jinv, c.f_c, c.qd, c.vel = q, x_c, jc, jinv, f_c, qd, vel
        c.x_d, c.xd_d, c.f_d, c.x_err, c.f_err = x_d, xd_d, f_d, x_err, f_err
        if self._h_ref:
            for h in self._h_ref:
                h(c)
            x_d, xd_d, f_d = c.x_d, c.xd_d, c.f_d
            x_err_law = [x_d[i] - x_c[i] for i in rn]
        else:
            x_err_law = x_err
        c.f = f_c
        if self._h_measure:
            for h in self._h_measure:
                h(c)
            vel = c.vel
        c.f_pi, c.kfp, c.kfi = c.f, self.kfp, self.kfi
        for h in self._h_schedule:
            h(c)

        # (13a-c) selection; (14a, 14b)
        f_pi = c.f_pi
        xe = [ns[i] * x_err_law[i] for i in rn]
        xde = [ns[i] * (xd_d[i] - vel[i]) for i in rn]
        fe = [s[i] * (f_d[i] - f_pi[i]) for i in rn]
        c.qe = qe = matvec(jinv, xe)
        c.qde = qde = matvec(jinv, xde)
        c.tau_e = tau_e = tmatvec(jc, fe)

        # 15b's feed-forward J_C^T S F_d (+ the task-force stages)
        c.f_ff = [s[j] * f_d[j] for j in rn]
        for h in self._h_task:
            h(c)
        fff = c.f_ff
        c.tau_ff = tmatvec(jc, fff)

        # the integrals of (15a) and (15b), stepped (committed below)
        kfi, kfp, tmax = c.kfi, c.kfp, self.tau_max
        c.ip_new = [self._ip[i] + qe[i] * dt for i in rn]
        c.if_new = [self._if[i] + kfi[i] * max(-tmax[i], min(tmax[i], tau_e[i])) * dt for i in rn]
        for h in self._h_int:
            h(c)
        ipn, ifn = c.ip_new, c.if_new

        # (15a) (+ the joint-torque stages)
        kpp, kpi, kpd = self.kpp, self.kpi, self.kpd
        c.tau_p = [kpp[i] * qe[i] + kpi[i] * ipn[i] + kpd[i] * qde[i] for i in rn]
        for h in self._h_joint:
            h(c)
        tau_p, tau_ff = c.tau_p, c.tau_ff

        # (15b), (16), the actuator limit
        lim = self.tau_limit
        tau_f = [tau_ff[i] + kfp[i] * tau_e[i] + ifn[i] for i in rn]
        tau = [0.0] * n
        saturated = False
        ip, if_ = self._ip, self._if
        for i in rn:
            t = tau_p[i] + tau_f[i]
            if t > lim[i] or t < -lim[i]:
                saturated = True
                t = lim[i] if t > 0.0 else -lim[i]
                if not self.conditional_integration:
                    ip[i], if_[i] = ipn[i], ifn[i]
            else:
                ip[i], if_[i] = ipn[i], ifn[i]
            tau[i] = t
        if not all(isf(x) for x in tau) or not all(isf(x) for x in tau_p) or not all(isf(x) for x in tau_f):
            return self._faulted(Fault.NONFINITE_STATE, x_c, f_c)
        if self._h_after:
            c.tau = tau
            for h in self._h_after:
                h(c)
        return ControlOutput(tuple(tau), tuple(tau_p), tuple(tau_f), tuple(x_c), tuple(f_c),
                             tuple(x_err), tuple(f_err), 0, saturated)


# -- ec224a8:hil/control/stages.py ------------------------------------------------------------------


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


class ForceFilter(stages.ForceFilter):
    """^C F through a 2nd-order Butterworth low-pass for 15b (and the stages after it)."""

    @classmethod
    def acts_at(cls, p, rate_hz):
        return can_filter(p.cutoff_hz, rate_hz)

    def __init__(self, *a) -> None:
        super().__init__(*a)
        self._flt = [Biquad(self.rate_hz, self.p.cutoff_hz) for _ in range(self.n)]

    def reset(self, c) -> None:
        for flt, x in zip(self._flt, c.f_c):
            flt.seed(x)

    def measure(self, c) -> None:
        c.f = [flt(x) for flt, x in zip(self._flt, c.f)]


class VelocityFilter(stages.VelocityFilter):
    """The finite-difference task velocity through a low-pass before (12b): keeps the position
    loop's D term from pumping the wrist-hand mode across the position DOFs (~210-270 Hz, eq 18
    without the surface), which a 250-600 Hz servo samples ~150 deg late."""

    @classmethod
    def acts_at(cls, p, rate_hz):
        return can_filter(p.cutoff_hz, rate_hz)

    def __init__(self, *a) -> None:
        super().__init__(*a)
        self._flt = [Biquad(self.rate_hz, self.p.cutoff_hz) for _ in range(self.n)]

    def reset(self, c) -> None:
        for flt in self._flt:
            flt.seed(0.0)

    def measure(self, c) -> None:
        c.vel = [flt(v) for flt, v in zip(self._flt, c.vel)]


class Governor(stages.Governor):
    """Detunes 15b's proportional gain when the sensed force rings above ``band_hz``.

    On a surface stiffer than the model (Kr 3e6 instead of 9e5) the wrist-hand mode of eq (18)
    moves up (~400 Hz) and the force loop's P term, with the force filter's lag, drives a limit
    cycle there (aliased ~310 Hz at 1 kHz) that bounces the hand off; with Kfp x 0.33 it is stable.
    The governor measures that band and scales Kfp by level / RMS (at once), climbing back over
    ``recover_s`` once it is quiet: gain scheduling on what the controller can see, not on a
    stiffness it cannot know."""

    @classmethod
    def acts_at(cls, p, rate_hz):
        return can_filter(p.band_hz, rate_hz)

    def __init__(self, *a) -> None:
        super().__init__(*a)
        self._lp = [Biquad(self.rate_hz, self.p.band_hz) for _ in range(self.n)]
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
        for flt, x in zip(self._lp, c.f_c):
            flt.seed(x)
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
        worst = 0.0
        gated = False
        for i in range(self.n):
            h = f_c[i] - self._lp[i](f_c[i])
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


class GainSet(stages.GainSet):
    """Replaces the law's 15a / 15b gains (in its rate range): loop gains a 1 kHz servo supports
    make a 120 Hz servo unstable."""

    def bind(self, law) -> None:
        super().bind(law)
        g, f = self.p.position, self.p.force
        law.kpp, law.kpi, law.kpd = list(g.kp), list(g.ki), list(g.kd)
        law.kfp, law.kfi, law.tau_max = list(f.kp), list(f.ki), list(f.tau_max)


class Hold(stages.Hold):
    """Quiet force hold: near the setpoint with nothing moving, 15b's P and I act on a more
    heavily filtered force with the hold gains; a force error, a surface-velocity estimate or a
    trajectory speed brings the main gains back at once (blend w: 1 main, 0 hold; the largest
    over the DOFs), and they go back over ``release_s``.  The integral is kept as its torque, so
    the gain change does not bump it."""

    def __init__(self, *a) -> None:
        super().__init__(*a)
        p = self.p
        self._kp, self._ki = list(p.kp), list(p.ki)
        self._flt = [lowpass(p.cutoff_hz, self.rate_hz) for _ in range(self.n)]
        self._eb, self._vb = 1.0 / p.error_band, 1.0 / p.velocity_band
        self._rel = self.dt / p.release_s
        self.weight = 1.0
        """Last cycle's blend of the main gains (1) and the hold gains (0)."""

    def reset(self, c) -> None:
        for flt, x in zip(self._flt, c.f_c):
            flt.seed(x)
        self.weight = 1.0

    def schedule(self, c) -> None:
        n = self.n
        s = self.law.s
        f_d, xd_d, f_main = c.f_d, c.xd_d, c.f
        fh = [flt(x) for flt, x in zip(self._flt, c.f_c)]
        vs = c.v_s      # the surface-velocity estimate: last cycle's (None: no stage estimates it)
        eb, vb = self._eb, self._vb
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


class Damping(stages.Damping):
    """Active damping in the force subspace: f_ff -= S D v_rel (so tau_f gains -J_C^T S D v_rel).

    v_rel is the hand velocity RELATIVE to the surface, so the damping does not resist following
    a moving surface: v_rel = v - LPF(v_s), v = J_C qdot, v_s = v - (d/dt F) / K_contact an
    estimate of the surface velocity (K_contact from the rig model: the wrist and surface springs
    in series), low-passed at ``crossover_hz``.  Sets ``c.v_s``."""

    def __init__(self, *a) -> None:
        super().__init__(*a)
        self._kfd = [0.0] * self.n
        self._flt = [lowpass(self.p.crossover_hz, self.rate_hz) for _ in range(self.n)]
        self._kci = (1.0 / self.model.contact_stiffness) / self.dt
        self._fp = [0.0] * self.n

    def bind(self, law) -> None:
        super().bind(law)
        self._kfd = [k * s for k, s in zip(self.p.gain, law.s)]

    def reset(self, c) -> None:
        self._fp = list(c.f_c)
        for flt in self._flt:
            flt.seed(0.0)

    def task_force(self, c) -> None:
        n = self.n
        vel, f, fp, kci, kfd = c.vel, c.f, self._fp, self._kci, self._kfd
        vs = [flt(vel[j] - (f[j] - fp[j]) * kci) for j, flt in zip(range(n), self._flt)]
        ff = c.f_ff
        c.f_ff = [ff[j] - kfd[j] * (vel[j] - vs[j]) for j in range(n)]
        c.v_s = vs
        self._fp = f


class FrictionFF(stages.FrictionFF):
    """Coulomb friction (the rig model's) fed forward in the direction of the joint velocity the
    constraints ask for, J_C^-1 ((I - S) Xdot_d + S v_s) (eq 14a applied to the rate; v_s the
    surface-velocity estimate where a stage gives one), ramped in over ``band``; added to tau_p.
    Without it the position servo lags by tau_c / Kpp whenever the trajectory moves a joint."""

    def __init__(self, *a) -> None:
        super().__init__(*a)
        self._fc = [self.p.scale * x for x in self.model.friction] if self.p.scale != 1.0 else list(self.model.friction)
        self._band = list(self.p.band)
        b = self.p.breakaway
        self._fs = [self.p.scale * (c + b * (s - c)) for c, s in zip(self.model.friction, self.model.static_friction)] \
            if b > 0.0 else None

    def joint_torque(self, c) -> None:
        n = self.n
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
        c.tau_p = [tp[i] + fc[i] * max(-1.0, min(1.0, qdd[i] / band[i])) for i in rn]


class AntiWindup(stages.AntiWindup):
    """Conditional integration (neither integral moves on a cycle whose output is clipped at
    tau_limit) and bounded integral terms."""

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
        for i in range(self.n):
            pl = self._pl[i]
            if kpi[i] > 0.0 and pl < math.inf:
                b = pl / kpi[i]
                ip[i] = max(-b, min(b, ip[i]))
            fl = self._fl[i]
            if fl < math.inf:
                if_[i] = max(-fl, min(fl, if_[i]))


class Washout(stages.Washout):
    """Feedback along S of the hand's velocity (or position) through a washout:
    f_ff -= S D HPF(J_C qdot)  (or S K HPF(^C X)).

    Needs no force rate (which the wrist mode aliases into at slow servos) and no contact
    stiffness; the washout lets the hand follow a surface moving at a steady speed.  At slow
    servos the ~1-sample lag of the sampled loop shifts the contact mode's phase by 80-150 deg,
    where velocity feedback no longer damps it; the position through a washout, with a negative
    gain (positive feedback), is then in damping phase over the whole 25-50 Hz band."""

    def __init__(self, *a) -> None:
        super().__init__(*a)
        self._a = 1.0 - math.exp(-2.0 * math.pi * self.p.washout_hz * self.dt)
        self._pos = self.p.signal == "position"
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
        hp = [0.0] * self.n
        for j in range(self.n):
            lp1[j] += a * (sig[j] - lp1[j])
            h = sig[j] - lp1[j]
            if self._two:
                lp2[j] += a * (h - lp2[j])
                h -= lp2[j]
            hp[j] = h
        c.f_ff = [ff[j] - kd[j] * hp[j] for j in range(self.n)]


class InertiaFF(stages.InertiaFF):
    """The joint accelerations the position trajectory asks for, fed forward: tau_p += M qdd_d.

    qdot_d = J_C^-1 (I - S) Xdot_d each cycle, qdd_d its backward difference over the servo
    period (which carries the J-dot term of a curved path); M the rig model's diagonal joint
    inertia (joint 1 from I1(q2) when the model gives I1_coeffs and N = 2).  With
    ``centripetal`` (the 2-DOF polar arm of eq 5): + I1'(q2) q1dot q2dot on joint 1 and
    - I1'(q2) q1dot^2 / 2 on joint 2, on the asked joint rates."""

    def __init__(self, *a) -> None:
        super().__init__(*a)
        self._m = [self.p.scale * x for x in self.model.joint_inertia]
        self._i1 = self.model.I1_coeffs if self.n == 2 else ()
        self._qdp = None

    def reset(self, c) -> None:
        self._qdp = None

    def joint_torque(self, c) -> None:
        n = self.n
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
        inv = 1.0 / self.dt
        tp = c.tau_p
        tau = [tp[i] + m[i] * (qdd_d[i] - prev[i]) * inv for i in range(n)]
        if self._i1 and self.p.centripetal:
            di1 = k * (self._i1[1] + 2.0 * self._i1[2] * c.q[1])
            w1, w2 = qdd_d[0], qdd_d[1]
            tau[0] += di1 * w1 * w2
            tau[1] -= 0.5 * di1 * w1 * w1
        c.tau_p = tau


class Prefilter(stages.Prefilter):
    """The force reference through a low-pass before the law (a step becomes a smooth rise the
    force loop can follow without overshoot).  The reported f_err stays against the raw F_d."""

    def __init__(self, *a) -> None:
        super().__init__(*a)
        self._flt = [lowpass(self.p.cutoff_hz, self.rate_hz) for _ in range(self.n)]
        self._seeded = False

    def reset(self, c) -> None:
        self._seeded = False

    def reference(self, c) -> None:
        if not self._seeded:
            for flt, x in zip(self._flt, c.f_d):
                flt.seed(x)
            self._seeded = True
        c.f_d = [flt(x) for flt, x in zip(self._flt, c.f_d)]


def reference_kinds() -> dict[str, type]:
    """kind -> reference class, for every registered kind whose class has one here."""
    from hybrid_hil.hil.control.configuration import STAGE_KINDS
    here = {name: obj for name, obj in globals().items() if isinstance(obj, type) and issubclass(obj, stages.Stage)}
    return {kind: here[cls.__name__] for kind, cls in STAGE_KINDS.items()
            if cls.__name__ in here and issubclass(here[cls.__name__], cls)}
