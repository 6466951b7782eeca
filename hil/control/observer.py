"""The ``observer`` stage: a model-based contact observer and a force loop designed on the sampled model.

Built for slow servos; OFF in the shipped presets (docs/controller.md: on the stack it did not
keep contact at 120 Hz).  Per force DOF of {C} a 5-state model: the arm (``model.arm_mass``, its
inertia along the DOF) on the wrist spring, the hand (``model.hand_mass``) between the wrist and
the surface spring, eqs (5)-(9) linearized in contact, friction and every other unmodelled force
on the arm as a random-walk disturbance d.  States [F, w1, Fc, w2, d]: sensed force Kw (e1 - e2),
arm velocity relative to the surface, contact force Kr e2, hand velocity relative to the surface,
d.  At construction the model is discretized at the servo period (zero-order hold, so the 272 Hz
wrist mode of eq (18) is modelled where it aliases), a steady-state Kalman gain is solved for the
noise model and an LQR gain on [F, w1, Fc, w2, int (F_d - F) dt] for the weights; the LQR's gains
on F and on the integral become 15b's Kfp and Kfi (same on every joint, so J^-T Kf J^T = Kf), the
estimated force replaces the sensed one in 15b, the gains on the estimated relative velocities and
contact force are a damping term, and the surface-velocity estimate is the secant task velocity
less the estimated relative one.  With ``decouple``: the position loop's torques accelerate the
hand along the force DOFs too (J M^-1 tau_p, M the model's diagonal joint inertia); a force along
them cancels that, and the observer's input is the hand acceleration of the whole tau over the
DOF's mobility.  Numpy at construction only; the cycle is plain floats.
"""
from __future__ import annotations

import math
from dataclasses import dataclass
from typing import NamedTuple

from hybrid_hil.hil.control.params import RigModel, check_pos
from hybrid_hil.hil.control.stages import Stage, StageParams, lowpass


@dataclass(frozen=True)
class ObserverParams(StageParams):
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
    crossover_hz: float = 10.0
    """Low-pass of the surface-velocity estimate, Hz."""
    decouple: bool = True
    """Cancel the position loop's acceleration along the force DOFs (model.joint_inertia)."""

    def check(self, n: int, model) -> None:
        if self.decouple and len(model.joint_inertia) != n:
            raise ValueError(f"model.joint_inertia: needs {n} values (one per joint), got {len(model.joint_inertia)}")

    def __post_init__(self) -> None:
        super().__post_init__()
        check_pos(self, "force_noise", "disturbance_walk", "hand_walk", "weight_input")
        check_pos(self, "weight_force", "weight_contact", "weight_velocity", "weight_integral", "crossover_hz",
                  zero_ok=True)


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
    """The sampled contact model and its gains; plain lists, states [F, w1, Fc, w2, d]."""

    ad: list[list[float]]
    bd: list[float]
    gain: list[float]
    """Kalman filter gain L (measurement update x += L (F_meas - F_pred))."""
    feedback: list[float]
    """LQR gain K on [F, w1, Fc, w2, int(F_d - F) dt]: u = -K (x - x*)."""


def design_contact_observer(obs: ObserverParams, model: RigModel, dt: float) -> ObserverDesign:
    """Discretize the arm-wrist-hand-surface model at dt (ZOH) and solve the Kalman and LQR gains."""
    import numpy as np
    m, mh, kw, kr = model.arm_mass, model.hand_mass, model.wrist_stiffness, model.surface_stiffness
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


class ContactObserver(Stage):
    """Hooks: measure (estimate), task_force (state feedback, v_s), joint_torque (decoupling), after (input)."""

    Params = ObserverParams

    def __init__(self, *a) -> None:
        super().__init__(*a)
        self.design = design_contact_observer(self.p, self.model, self.dt)
        ji = self.model.joint_inertia
        self._minv = [1.0 / x for x in ji] if self.p.decouple else None
        self._vsflt = [lowpass(self.p.crossover_hz, self.rate_hz) for _ in range(self.n)]
        k = self.design.feedback
        self._k = (k[1], k[2], k[3])

    def bind(self, law) -> None:
        super().bind(law)
        k = self.design.feedback
        law.kfp = [-k[0] for _ in range(self.n)]
        law.kfi = [-k[4] for _ in range(self.n)]

    def reset(self, c) -> None:
        # at rest in equilibrium with the measured force: F = Fc, no motion, d = F (u = 0)
        self.x = [[f, 0.0, f, 0.0, f] for f in c.f_c]
        self._xprev = list(c.x_c)
        self._u = [0.0] * self.n
        for flt in self._vsflt:
            flt.seed(0.0)

    def measure(self, c) -> None:
        # predict with last cycle's task force, correct with this sample's force
        s = self.law.s
        f_c = c.f_c
        f = list(c.f)
        ad, bd, lg = self.design.ad, self.design.bd, self.design.gain
        for i in range(self.n):
            if s[i]:
                x = self.x[i]
                u = self._u[i]
                xp = [ad[r][0] * x[0] + ad[r][1] * x[1] + ad[r][2] * x[2] + ad[r][3] * x[3]
                      + ad[r][4] * x[4] + bd[r] * u for r in range(5)]
                inn = f_c[i] - xp[0]
                self.x[i] = x = [xp[r] + lg[r] * inn for r in range(5)]
                f[i] = x[0]
        c.f = f

    def task_force(self, c) -> None:
        # state feedback on the estimated relative velocities and contact force; the surface
        # velocity is the secant task velocity (not J qdot: off by ~dt/2 x the centripetal
        # acceleration on a curved path at 120 Hz) less the estimated relative one
        s = self.law.s
        kw1, kfc, kw2 = self._k
        ff = list(c.f_ff)
        vs = list(c.vel)
        x_c, f_d, dt = c.x_c, c.f_d, self.dt
        for j in range(self.n):
            if s[j]:
                x = self.x[j]
                ff[j] -= kw1 * x[1] + kw2 * x[3] + kfc * (x[2] - f_d[j])
                vs[j] = (x_c[j] - self._xprev[j]) / dt - x[1]
        c.f_ff = ff
        c.v_s = [flt(v) for flt, v in zip(self._vsflt, vs)]
        self._xprev = x_c

    def _mobility(self, jc, tau):
        """diag(J_C M^-1 J_C^T) and J_C M^-1 tau."""
        n = self.n
        mi = self._minv
        mob = [sum(jc[i][k] * jc[i][k] * mi[k] for k in range(n)) for i in range(n)]
        acc = [sum(jc[i][k] * mi[k] * tau[k] for k in range(n)) for i in range(n)]
        return mob, acc

    def joint_torque(self, c) -> None:
        if self._minv is None:
            return
        n, s, jc = self.n, self.law.s, c.jc
        mob, a_p = self._mobility(jc, c.tau_p)
        dec = [(-a_p[j] / mob[j]) if s[j] else 0.0 for j in range(n)]
        tff = c.tau_ff
        c.tau_ff = [tff[i] + sum(jc[j][i] * dec[j] for j in range(n)) for i in range(n)]

    def after(self, c) -> None:
        # the task force the actuators apply until the next sample (the observer's input)
        n = self.n
        if self._minv is not None:
            mob, a = self._mobility(c.jc, c.tau)
            self._u = [a[i] / mob[i] for i in range(n)]
        else:
            self._u = [sum(c.jinv[j][i] * c.tau[j] for j in range(n)) for i in range(n)]
