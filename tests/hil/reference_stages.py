"""Verbatim copies of the adaptive and motion stages as they were before the step-cost work
(session 4, main debd5cf: hil/control/stages_adaptive.py ContactStiffness, AdaptiveDamping;
hil/control/stages_motion.py MotionGains), the reference tests/hil/test_controller_equivalence.py
runs the live stages against, bit for bit.  Each subclasses the live class (so the configuration
and ``isinstance`` links between stages hold) and overrides every method with the old code
(``Stage``'s own __init__ and bind called directly, the reference Biquad of reference_controller.py).
"""
from __future__ import annotations

import math

from hybrid_hil.hil.control import stages_adaptive, stages_motion
from hybrid_hil.hil.control.stages import Stage
from tests.hil.reference_controller import lowpass



class ContactStiffness(stages_adaptive.ContactStiffness):
    """Online estimate of the contact stiffness along each force DOF, and 15b's Kfp scheduled on it.

    ``k`` (per task DOF; the prior along position DOFs) and ``scale`` (the last Kfp scale) are
    what it publishes; ``excited`` says per DOF whether the estimate has left the prior.
    """

    reads = ("f_c", "x_c", "v_s", "kfp")

    def __init__(self, *a) -> None:
        Stage.__init__(self, *a)
        p, dt, n = self.p, self.dt, self.n
        self.k0 = float(self.model.contact_stiffness)
        self._kmin = p.min_ratio * self.k0
        self._kmax = min(p.max_ratio * self.k0, float(self.model.wrist_stiffness))
        self._r2 = p.min_correlation * p.min_correlation
        self._kref = (1.0 + p.deadband) * self.k0
        self._ah = 1.0 - math.exp(-2.0 * math.pi * p.highpass_hz * dt)
        self._al = 1.0 - math.exp(-2.0 * math.pi * p.lowpass_hz * dt)
        self._lam = math.exp(-dt / p.memory_s)
        # mean square over the memory: S_xx (1 - lam); the excitation threshold on S_xx itself
        self._sxx_min = p.min_motion * p.min_motion / (1.0 - self._lam)
        self._idx = ()
        self._one = None
        self._st = [0.0] * 9 + [0]
        self._k_last = -1.0
        self._s_last = 1.0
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
        self._vgate, self._fmin = p.speed_gate, p.min_force
        self._exp, self._smin = p.exponent, p.min_scale
        self._gate = [0] * n

    def bind(self, law) -> None:
        Stage.bind(self, law)
        self._idx = tuple(j for j in range(self.n) if law.s[j])
        self._one = self._idx[0] if len(self._idx) == 1 and self.n == 2 else None
        if self._one is not None:
            self.schedule = self._schedule1     # the hook the law collects (after bind)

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
        if self._one is not None:
            j = self._one
            self._st[:] = [float(c.f_c[j]), float(c.x_c[j]), 0.0, 0.0, 0.0, 0.0, 0.0, 0.0, 0.0, 0]
        self._k_last = -1.0
        self._s_last = 1.0
        self.scale = 1.0

    def schedule(self, c) -> None:
        f_c, x_c, vs = c.f_c, c.x_c, c.v_s
        ah, al, lam, gate_v, fmin = self._ah, self._al, self._lam, self._vgate, self._fmin
        hf, hx, f1, f2, x1, x2 = self._hf, self._hx, self._f1, self._f2, self._x1, self._x2
        sff, sxx, sfx, k, gate = self._sff, self._sxx, self._sfx, self.k, self._gate
        kmax = self.k0
        for j in self._idx:
            f = f_c[j]
            x = x_c[j]
            v = vs[j] if vs is not None else 0.0
            if v >= gate_v or v <= -gate_v or -fmin < f < fmin:
                # the surface moves (or no contact): restart the band-pass from here, hold the sums
                if v >= gate_v or v <= -gate_v:
                    gate[j] = self._hold_n
                hf[j] = f
                hx[j] = x
                f1[j] = f2[j] = x1[j] = x2[j] = 0.0
            elif gate[j]:
                gate[j] -= 1
                hf[j] = f
                hx[j] = x
            else:
                a = hf[j]
                a += ah * (f - a)
                hf[j] = a
                b = hx[j]
                b += ah * (x - b)
                hx[j] = b
                u = f1[j]
                u += al * (f - a - u)
                f1[j] = u
                w = x1[j]
                w += al * (x - b - w)
                x1[j] = w
                fb = f2[j]
                fb += al * (u - fb)
                f2[j] = fb
                xb = x2[j]
                xb += al * (w - xb)
                x2[j] = xb
                s_ff = lam * sff[j] + fb * fb
                s_xx = lam * sxx[j] + xb * xb
                s_fx = lam * sfx[j] + fb * xb
                sff[j] = s_ff
                sxx[j] = s_xx
                sfx[j] = s_fx
                if s_xx > self._sxx_min and s_fx > 0.0 and s_fx * s_fx >= self._r2 * s_ff * s_xx:
                    est = math.sqrt(s_ff / s_xx)
                    k[j] = self._kmin if est < self._kmin else (self._kmax if est > self._kmax else est)
                    self.excited[j] = True
            if k[j] > kmax:
                kmax = k[j]
        if kmax > self._kref and self._exp > 0.0:
            s = (self._kref / kmax) ** self._exp
            s = self._smin if s < self._smin else s
            self.scale = s
            out, kfp = self._kfp, c.kfp
            for i in range(self.n):
                out[i] = kfp[i] * s
            c.kfp = out
        else:
            self.scale = 1.0


    def _schedule1(self, c) -> None:
        """``schedule`` for the common case of one force DOF (the same arithmetic on scalars)."""
        j = self._one
        f = c.f_c[j]
        x = c.x_c[j]
        vs = c.v_s
        v = vs[j] if vs is not None else 0.0
        st = self._st          # [hf, hx, f1, x1, f2, x2, sff, sxx, sfx, gate]
        gate_v = self._vgate
        if v >= gate_v or v <= -gate_v or -self._fmin < f < self._fmin:
            if v >= gate_v or v <= -gate_v:
                st[9] = self._hold_n
            st[0] = f
            st[1] = x
            st[2] = st[3] = st[4] = st[5] = 0.0
        elif st[9]:
            st[9] -= 1
            st[0] = f
            st[1] = x
        else:
            ah = self._ah
            al = self._al
            lam = self._lam
            a = st[0]
            a += ah * (f - a)
            b = st[1]
            b += ah * (x - b)
            u = st[2]
            u += al * (f - a - u)
            w = st[3]
            w += al * (x - b - w)
            fb = st[4]
            fb += al * (u - fb)
            xb = st[5]
            xb += al * (w - xb)
            s_ff = lam * st[6] + fb * fb
            s_xx = lam * st[7] + xb * xb
            s_fx = lam * st[8] + fb * xb
            st[0] = a
            st[1] = b
            st[2] = u
            st[3] = w
            st[4] = fb
            st[5] = xb
            st[6] = s_ff
            st[7] = s_xx
            st[8] = s_fx
            if s_xx > self._sxx_min and s_fx > 0.0 and s_fx * s_fx >= self._r2 * s_ff * s_xx:
                est = math.sqrt(s_ff / s_xx)
                self.k[j] = self._kmin if est < self._kmin else (self._kmax if est > self._kmax else est)
                self.excited[j] = True
        kmax = self.k[j]
        if kmax > self._kref and self._exp > 0.0:
            if kmax != self._k_last:
                sc = (self._kref / kmax) ** self._exp
                self._s_last = self._smin if sc < self._smin else sc
                self._k_last = kmax
            sc = self._s_last
            self.scale = sc
            out, kfp = self._kfp, c.kfp
            out[0] = kfp[0] * sc
            out[1] = kfp[1] * sc
            c.kfp = out
        else:
            self.scale = 1.0


class AdaptiveDamping(stages_adaptive.AdaptiveDamping):
    """The damping stage's law, f_ff -= S D (v_avg - LPF(v_s)), v_s = v - (dF/dt) / K, with K the
    stiffness stage's online estimate (the model's where there is none), and v_avg the mean of
    the last ``velocity_average`` finite-difference velocities: the encoder's 1 um quantum makes
    the raw velocity chatter at up to the Nyquist rate (+/- 1 mm/s at 1 kHz, +/- 3 N through
    D = 3000 N s/m), right where a stiff surface puts the undamped hand mode (~400 Hz at Kr 3e6).
    Sets ``c.v_s`` (along the force DOFs; 0 along the position DOFs, where no stage reads it).
    With ``motion_stage`` (a motion_gains stage) the gain is scheduled on the surface's motion:
    x (1 + w (s - 1)), s = motion_gain_scale (K / K0)^motion_stiffness_exponent on a surface
    found stiffer than the model (docs/controller.md, "Fig 8 at constant surface speed")."""

    reads = ("vel", "f", "f_ff")

    def __init__(self, *a) -> None:
        Stage.__init__(self, *a)
        n = self.n
        self._kfd = [0.0] * n
        self._flt = [lowpass(self.p.crossover_hz, self.rate_hz) for _ in range(n)]
        self._k_model = float(self.model.contact_stiffness)
        self._est = None
        self._m = self.p.velocity_average
        self._hist = [[0.0] * n for _ in range(self._m)]
        self._pos = 0
        self._fp = [0.0] * n
        self._vs = [0.0] * n
        self._ff = [0.0] * n
        self._inv_dt = 1.0 / self.dt
        p = self.p
        # the mean of one sample is the raw velocity: nothing to blend or schedule
        self._scheduled = p.average_from_scale > 0.0 and p.velocity_average > 1
        self._a_fixed = 1.0 if p.velocity_average > 1 else 0.0
        self._a_gain = 1.0 / (1.0 - p.average_from_scale)
        self._a_min = p.average_min
        self._idx = ()
        self._one = None
        self._flt1 = None
        self._kfdj = 0.0
        self._fpj = 0.0
        self._vpj = 0.0
        self._motion = None
        self._motion_k = -1.0       # the estimate the cached motion scale was computed for
        self._motion_dk = 0.0

    def bind(self, law) -> None:
        Stage.bind(self, law)
        self._kfd = [k * s for k, s in zip(self.p.gain, law.s)]
        self._idx = tuple(j for j in range(self.n) if law.s[j])
        self._one = self._idx[0] if len(self._idx) == 1 and self._m <= 2 and self.n == 2 else None
        if self._one is not None:
            self._flt1 = self._flt[self._one]
            self._kfdj = self._kfd[self._one]
            self.task_force = self._task_force1     # the hook the law collects (after bind)
        est = law.stages.get(self.p.stiffness_stage) if self.p.stiffness_stage else None
        self._est = est if isinstance(est, ContactStiffness) else None
        if self.p.motion_stage:
            from hybrid_hil.hil.control.stages_motion import MotionGains
            mo = law.stages.get(self.p.motion_stage)
            self._motion = mo if isinstance(mo, MotionGains) else None

    def _motion_scale(self, kc: float) -> float:
        """The damping's scale while the surface moves, less 1, for the stiffness estimate kc."""
        if kc != self._motion_k:
            self._motion_k = kc
            p = self.p
            r = kc / self._k_model
            e = p.motion_stiffness_exponent
            self._motion_dk = p.motion_gain_scale * (r ** e if r > 1.0 and e > 0.0 else 1.0) - 1.0
        return self._motion_dk

    def _weight(self) -> float:
        """a: how much of the averaged velocity the damping uses this cycle."""
        if self._scheduled:
            est = self._est
            a = (1.0 - est.scale) * self._a_gain if est is not None else 0.0
            am = self._a_min
            return am if a < am else (1.0 if a > 1.0 else a)
        return self._a_fixed

    def reset(self, c) -> None:
        if self._one is not None:
            self._fpj = float(c.f_c[self._one])
            self._vpj = 0.0
        for j in range(self.n):
            self._fp[j] = float(c.f_c[j])
            self._vs[j] = 0.0
            for h in self._hist:
                h[j] = 0.0
        for flt in self._flt:
            flt.seed(0.0)

    def _task_force1(self, c) -> None:
        """``task_force`` for one force DOF of two, the mean of at most two (the same arithmetic)."""
        j = self._one
        v = c.vel[j]
        fj = c.f[j]
        est = self._est
        kc = est.k[j] if est is not None else self._k_model
        vsj = self._flt1(v - (fj - self._fpj) * self._inv_dt / kc)
        self._fpj = fj
        if self._scheduled:
            a = (1.0 - est.scale) * self._a_gain if est is not None else 0.0
            am = self._a_min
            a = am if a < am else (1.0 if a > 1.0 else a)
        else:
            a = self._a_fixed
        vp = self._vpj
        self._vpj = v
        if a > 0.0:
            v += a * (0.5 * (v + vp) - v)
        vs, ff, ff_in = self._vs, self._ff, c.f_ff
        vs[j] = vsj
        ff[0] = ff_in[0]
        ff[1] = ff_in[1]
        d = self._kfdj
        mo = self._motion
        if mo is not None and mo.weight > 0.0:
            d *= 1.0 + mo.weight * self._motion_scale(kc)
        ff[j] -= d * (v - vsj)
        c.f_ff = ff
        c.v_s = vs

    def task_force(self, c) -> None:
        vel, f, fp, kfd, flt = c.vel, c.f, self._fp, self._kfd, self._flt
        est = self._est
        k = est.k if est is not None else None
        inv_dt = self._inv_dt
        hist = self._hist
        h = hist[self._pos]
        self._pos = self._pos + 1 if self._pos + 1 < self._m else 0
        vs, ff = self._vs, self._ff
        ff_in = c.f_ff
        a = self._weight()          # scheduled: no estimate is the model's stiffness (scale 1)
        m = self._m
        for j in range(self.n):
            ff[j] = ff_in[j]
        for j in self._idx:
            v = vel[j]
            h[j] = v
            kc = k[j] if k is not None else self._k_model
            vsj = flt[j](v - (f[j] - fp[j]) * inv_dt / kc)
            vs[j] = vsj
            if a > 0.0:
                if m == 2:
                    va = 0.5 * (hist[0][j] + hist[1][j])
                else:
                    va = 0.0
                    for hh in hist:
                        va += hh[j]
                    va /= m
                v += a * (va - v)
            d = kfd[j]
            mo = self._motion
            if mo is not None and mo.weight > 0.0:
                d *= 1.0 + mo.weight * self._motion_scale(kc)
            ff[j] -= d * (v - vsj)
            fp[j] = f[j]
        c.f_ff = ff
        c.v_s = vs


class MotionGains(stages_motion.MotionGains):
    """15b's Kfp / Kfi and 15a's D term scaled down while the surface moves along a force DOF.

    ``weight`` (0: still, 1: moving, the blend of the last cycle) is what it publishes."""

    reads = ("v_s", "kfp", "kfi", "qde", "tau_p")

    def __init__(self, *a) -> None:
        Stage.__init__(self, *a)
        p = self.p
        self._lo = p.speed_low
        self._inv = 1.0 / (p.speed_high - p.speed_low)
        self._rel = self.dt / p.release_s
        self._dp = 1.0 - p.kp_scale
        self._di = 1.0 - p.ki_scale
        self._dd = 1.0 - p.kd_scale
        self._tp = [0.0] * self.n
        self._idx = ()
        self._kfp = [0.0] * self.n
        self._kfi = [0.0] * self.n
        self.weight = 0.0
        """Last cycle's blend (0: the gains as given, 1: fully scaled)."""

    def bind(self, law) -> None:
        Stage.bind(self, law)
        self._idx = tuple(j for j in range(self.n) if law.s[j])
        self._cap = [self.p.kp_scale * k for k in law.kfp]

    def reset(self, c) -> None:
        self.weight = 0.0

    def schedule(self, c) -> None:
        vs = c.v_s
        w = 0.0
        if vs is not None:
            for j in self._idx:
                v = vs[j]
                x = ((v if v >= 0.0 else -v) - self._lo) * self._inv
                w = x if x > w else w
            w = w if w < 1.0 else 1.0
        x = self.weight - self._rel
        w = x if x > w else w
        self.weight = w
        if w <= 0.0:
            self.weight = 0.0
            return
        n = self.n
        kfp, out, cap = c.kfp, self._kfp, self._cap
        for i in range(n):
            k = kfp[i]
            t = cap[i] if cap[i] < k else k        # min(the gain as given, kp_scale x the law's)
            out[i] = k + w * (t - k)
        c.kfp = out
        if self._di:
            si = 1.0 - w * self._di
            kfi, outi = c.kfi, self._kfi
            for i in range(n):
                outi[i] = kfi[i] * si
            c.kfi = outi

    def joint_torque(self, c) -> None:
        w = self.weight
        if w <= 0.0 or not self._dd:
            return
        # tau_p (15a) less w (1 - kd_scale) Kpd qdot_e: the D term scaled
        kpd, qde, tp, out = self.law.kpd, c.qde, c.tau_p, self._tp
        d = w * self._dd
        for i in range(self.n):
            out[i] = tp[i] - d * kpd[i] * qde[i]
        c.tau_p = out


def reference_stage_kinds() -> dict[str, type]:
    """kind -> reference class, for every registered kind whose class has a copy here."""
    from hybrid_hil.hil.control.configuration import STAGE_KINDS
    here = {"ContactStiffness": ContactStiffness, "AdaptiveDamping": AdaptiveDamping, "MotionGains": MotionGains}
    return {kind: here[cls.__name__] for kind, cls in STAGE_KINDS.items()
            if cls.__name__ in here and issubclass(here[cls.__name__], cls)}
