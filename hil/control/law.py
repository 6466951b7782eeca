"""The hybrid position/force control law of Raibert & Craig (1981), eqs (12)-(16): a pure model.

No I/O, no clock: ``HybridController.step`` takes the measured joint positions, the sensed
force in {H} and the artificial constraints of this cycle and returns the actuator forces.
The servo period is the experiment's (``params.rate_hz``), fixed at construction; the joint
velocity is the finite difference of consecutive position samples (the device sends only
positions).

Frames and signs.  {B} the base, {H} the hand (turns with joint 1), {C} the constraint frame:
origin o and rotation R_BC (columns: the C axes in {B}), R_CB = R_BC^T.  The sensed force ^H F
is the force the wrist applies to the hand; statically tau = J^T ^B F produces sensed force ^B F.

One servo cycle, as ``step`` computes it:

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

The feed-forward of (15b) is J^T ^C F_d; S F_d keeps it to the force-controlled DOFs.  The
integral of (15b) is kept as its torque, Kfi int tau'_e dt, so a gain change does not bump it.

Stages (hil/control/stages.py) hook into named points of this cycle and read or change the
``Cycle`` record (fields below); with no stages (the ``paper`` preset) ``step`` is the equations
above exactly.  The hook points, in order:

    reference    first: may replace ``x_d``, ``xd_d``, ``f_d`` (a reference prefilter)
    measure      after (12c): may replace ``f``, the force 15b acts on (a filter, an observer),
                 and ``vel``, the task velocity (12b) acts on (a velocity filter)
    schedule     before (13c): may set ``f_pi``, ``kfp``, ``kfi`` (a gain schedule)
    task_force   before 15b's J_C^T: may add to ``f_ff`` (task space), set ``v_s``
    integrals    after both integrals are stepped: may bound ``ip_new``, ``if_new``
    joint_torque after (15a): may add to ``tau_p`` or ``tau_ff`` (joint space)
    after        after (16): sees the final ``tau`` (an observer's input)

Written for N task DOFs (N = number of joints <= 6) against a small kinematics protocol
(``Kinematics``); ``PlanarArm`` is the paper's 2-DOF arm.  The per-cycle path is plain floats in
lists (no numpy temporaries).  For N = 2 the same arithmetic, in the same order, runs as
straight-line scalar code (``_step2``: bit-identical to the general ``_step_n``, which N = 3
(Fig 11) uses; tests/hil/test_controller_equivalence.py runs both side by side); the ``Cycle``
record is filled only when the preset has stages (nothing else reads it).

Guards.  A non-finite value in any input, a non-finite internal state, or a Jacobian whose
condition number exceeds ``cond_max`` gives a fault code and zero torque; the fault LATCHES until
``reset(q, wrench_H)`` (the runtime's re-enable after a safe stop).  A torque beyond
``tau_limit`` is clipped and flagged (``saturated``), not a fault.  The output is never NaN.
"""
from __future__ import annotations

import math
from enum import IntEnum
from typing import NamedTuple, Protocol, Sequence

from hybrid_hil.drivers.arm import ArmGeometry, hand_position, hand_rotation_rows, jacobian_rows, planar_state
from hybrid_hil.hil.control.configuration import ControllerParams, make_stages
from hybrid_hil.hil.control.linalg import clip, frobenius2, invert, matvec, tmatvec


class Fault(IntEnum):
    """Why the controller output zero torque (0: it did not)."""

    OK = 0
    NONFINITE_INPUT = 1
    """NaN or inf in q, wrench, or a setpoint."""
    SINGULAR = 2
    """J_C's condition number beyond cond_max (14a cannot be inverted reliably)."""
    NONFINITE_STATE = 3
    """An integrator, filter, stage or the kinematics produced NaN/inf."""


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
        return jacobian_rows(q[0], q[1], self._l)

    def force_rotation(self, q: Sequence[float]) -> list[list[float]]:
        return hand_rotation_rows(q[0])


class ControlOutput(NamedTuple):
    """One servo cycle's result (vectors as tuples: joint space for tau*, {C} for the rest)."""

    tau: tuple[float, ...]
    """Actuator forces to send, eq (16), after the tau_limit clip (N*m, N)."""
    tau_p: tuple[float, ...]
    """Position subsystem's contribution, eq (15a) (+ the joint-torque stages' terms)."""
    tau_f: tuple[float, ...]
    """Force subsystem's contribution, eq (15b) (+ the task-force stages' terms)."""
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


class Cycle:
    """What one servo cycle has computed so far: the record the stages read and change.

    Task-space vectors are in {C} (one entry per task DOF), joint-space ones per joint.  The
    law writes every field each cycle before the first hook that could read it, a new list each
    time (a stage may keep one as its state); ``v_s`` is the one field a stage keeps across cycles
    (None while no stage estimates it).  Where every stage names the fields it reads
    (``Stage.reads``), the 2-DOF law leaves the optional fields none of them names None.
    """

    __slots__ = ("q", "x_c", "jc", "jinv", "f_c", "qd", "vel", "x_d", "xd_d", "f_d", "x_err", "f_err",
                 "f", "f_pi", "kfp", "kfi", "f_ff", "v_s", "qe", "qde", "tau_e", "ip_new", "if_new",
                 "tau_p", "tau_ff", "tau")

    def __init__(self) -> None:
        for name in self.__slots__:
            setattr(self, name, None)


_tuple_new = tuple.__new__
"""``_tuple_new(ControlOutput, fields)`` is ``ControlOutput(*fields)`` without the generated __new__'s frame."""

_OPTIONAL = ("x_c", "jc", "x_err", "f_err", "qe", "qde", "tau_e")
"""Cycle fields only stages read: skipped by _step2 where every stage names what it reads and none names them."""

_HOOKS = ("reference", "measure", "schedule", "task_force", "integrals", "joint_torque", "after")


class HybridController:
    """Eqs (12)-(16) plus the preset's stages.  Pure: step() only computes."""

    def __init__(self, params: ControllerParams, rate_hz: float | None = None,
                 kinematics: Kinematics | None = None) -> None:
        if not isinstance(params, ControllerParams):
            raise ValueError(f"params: must be ControllerParams, got {type(params).__name__}")
        if rate_hz is not None:
            # the caller passes the servo rate in; validated where the field is defined
            from dataclasses import replace
            params = replace(params, rate_hz=rate_hz)
        kin = PlanarArm(params.geometry) if kinematics is None else kinematics
        n = params.n
        if getattr(kin, "n", None) != n:
            raise ValueError(f"kinematics: has {getattr(kin, 'n', None)} DOFs, the selection has {n}")
        self.params = params
        self.rate_hz = float(params.rate_hz)
        self.dt = 1.0 / self.rate_hz
        self.kin = kin
        self.n = n
        p = params
        self.s = [float(s) for s in p.selection]
        self.ns = [1.0 - s for s in self.s]
        self._o = [float(x) for x in p.frame.origin]
        self._rcb = p.frame.r_cb()
        self._rot_identity = all(self._rcb[i][j] == (1.0 if i == j else 0.0) for i in range(n) for j in range(n))
        # the law's gains (a stage's bind() may replace them: a gain set for another rate, a design)
        self.kpp, self.kpi, self.kpd = list(p.position.kp), list(p.position.ki), list(p.position.kd)
        self.kfp, self.kfi, self.tau_max = list(p.force.kp), list(p.force.ki), list(p.force.tau_max)
        self.tau_limit = list(p.tau_limit)
        self.conditional_integration = False
        """Hold both integrators on a cycle whose output is clipped at tau_limit (an anti-windup stage sets it)."""
        self._cond2 = p.cond_max * p.cond_max
        self.stages = make_stages(p, self.rate_hz)
        """The stages active at this rate, in preset order (name -> stage)."""
        for st in self.stages.values():
            st.bind(self)
        self._hooks = {h: tuple(getattr(st, h) for st in self.stages.values() if st.implements(h)) for h in _HOOKS}
        self._h_ref, self._h_measure, self._h_schedule, self._h_task, self._h_int, self._h_joint, self._h_after = \
            (self._hooks[h] for h in _HOOKS)
        self.cycle = Cycle()
        self._record = bool(self.stages)
        """Fill the Cycle record (only a stage reads it)."""
        reads = [getattr(st, "reads", None) for st in self.stages.values()]
        named = set().union(*(r for r in reads if r is not None))
        self._skip = () if None in reads else tuple(f for f in _OPTIONAL if f not in named)
        """The optional fields no stage reads (every stage names what it reads): _step2 leaves them None."""
        self._fill_xc, self._fill_jc, self._fill_err, self._fill_qe, self._fill_qde, self._fill_te = (
            "x_c" not in self._skip, "jc" not in self._skip, not {"x_err", "f_err"} <= set(self._skip),
            "qe" not in self._skip, "qde" not in self._skip, "tau_e" not in self._skip)
        """Per optional field: whether _step2 fills it (x_err and f_err go together)."""
        self._l = kin.geometry.link_offset if type(kin) is PlanarArm else None
        """The PlanarArm's link offset (its kinematics as scalars, drivers/arm.planar_state), else None."""
        self._step = self._step2 if n == 2 else self._step_n
        self._zero = tuple(0.0 for _ in range(n))
        self._fault = Fault.OK
        self.reset([0.0] * n, [0.0] * n)

    # -- state ------------------------------------------------------------------------------
    @property
    def fault(self) -> Fault:
        """The latched fault (OK until a guard trips; cleared by reset)."""
        return self._fault

    def reset(self, q: Sequence[float], wrench_H: Sequence[float]) -> None:
        """Re-seed the state from the measured state (re-enable after a safe stop).

        Integrators to zero, velocity estimate to zero with q as the previous sample, every
        stage re-seeded from the measured q, ^C X and ^C F (no start-up transient), fault cleared.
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
        c = self.cycle
        c.q = self._qprev
        c.f_c = c.f = f_c if f_c is not None else [0.0] * n
        try:
            c.x_c = self._x_c(self.kin.forward(self._qprev))
        except (ValueError, ArithmeticError):
            c.x_c = [0.0] * n
        c.v_s = None
        for st in self.stages.values():
            st.reset(c)
        for name in self._skip:
            setattr(c, name, None)
        self._fault = Fault.OK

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

    def _faulted(self, code: Fault, x_c=None, f_c=None) -> ControlOutput:
        self._fault = code
        z = self._zero
        return ControlOutput(z, z, z, tuple(x_c) if x_c else z, tuple(f_c) if f_c else z, z, z, int(code), False)

    # -- one servo cycle -------------------------------------------------------------------------
    def step(self, q: Sequence[float], wrench_H: Sequence[float], x_d: Sequence[float],
             xd_d: Sequence[float], f_d: Sequence[float]) -> ControlOutput:
        """One cycle of eqs (12)-(16) (module docstring).

        q: joint positions (rad, m); wrench_H: the sensed force ^H F (N);
        x_d, xd_d: ^C X_d and ^C Xdot_d (position DOFs); f_d: ^C F_d (force DOFs).
        """
        return self._step(q, wrench_H, x_d, xd_d, f_d)

    def _step_n(self, q, wrench_H, x_d, xd_d, f_d) -> ControlOutput:
        """``step`` for any N (lists and loops)."""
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
        if f_c is None or not all(map(isf, x_c)) or not all(map(isf, f_c)):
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
        c.if_new = [self._if[i] + kfi[i] * clip(tau_e[i], tmax[i]) * dt for i in rn]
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
        if not (all(map(isf, tau)) and all(map(isf, tau_p)) and all(map(isf, tau_f))):
            return self._faulted(Fault.NONFINITE_STATE, x_c, f_c)
        if self._h_after:
            c.tau = tau
            for h in self._h_after:
                h(c)
        return ControlOutput(tuple(tau), tuple(tau_p), tuple(tau_f), tuple(x_c), tuple(f_c),
                             tuple(x_err), tuple(f_err), 0, saturated)

    def _step2(self, q, wrench_H, x_d, xd_d, f_d) -> ControlOutput:
        """``step`` for N = 2: ``_step_n``'s arithmetic in the same order, written out as scalars.

        Suffixes 0, 1: the task DOF (or joint).  xr, vr, fr: ^C X_d, ^C Xdot_d, ^C F_d.  Where the
        preset has stages, each field of the Cycle record is filled (a fresh list, as in
        ``_step_n``) before the hooks that may read it, and what a hook may change is read back.
        """
        if self._fault:
            return self._faulted(self._fault)
        try:
            q0, q1 = q
            w0, w1 = wrench_H
            xr0, xr1 = x_d
            vr0, vr1 = xd_d
            fr0, fr1 = f_d
        except ValueError:
            raise ValueError("step: every input needs 2 values") from None
        isf = math.isfinite
        if not (isf(q0) and isf(q1) and isf(w0) and isf(w1) and isf(xr0) and isf(xr1) and isf(vr0) and isf(vr1)
                and isf(fr0) and isf(fr1)):
            return self._faulted(Fault.NONFINITE_INPUT)
        dt = self.dt
        q0, q1 = float(q0), float(q1)
        qn = [q0, q1]

        # (3a) ^C X, J_C = R_CB J; (3b) ^C F with ^B_H R = [[r00, r01], [r10, r11]]
        if self._l is not None:
            lam0, lam1, j00, j01, j10, j11, r00, r10 = planar_state(q0, q1, self._l)
            r01, r11 = -r10, r00
        else:
            kin = self.kin
            try:
                lam0, lam1 = kin.forward(qn)
                (j00, j01), (j10, j11) = kin.jacobian(qn)
            except (ValueError, ArithmeticError):
                return self._faulted(Fault.NONFINITE_STATE)
            try:
                (r00, r01), (r10, r11) = kin.force_rotation(qn)
            except (ValueError, ArithmeticError):
                return self._faulted(Fault.NONFINITE_STATE)
        fb0 = r00 * w0 + r01 * w1
        fb1 = r10 * w0 + r11 * w1
        d0 = lam0 - self._o[0]
        d1 = lam1 - self._o[1]
        if self._rot_identity:
            x0, x1, fc0, fc1 = d0, d1, fb0, fb1
        else:
            # J_C = R_CB J written out: _step_n's sum() starts from +0.0, which differs from this
            # only in the sign of a zero where both products are zero, i.e. a zero column of J
            # (singular: the guard below faults, no output depends on it)
            (c00, c01), (c10, c11) = self._rcb
            x0, x1 = c00 * d0 + c01 * d1, c10 * d0 + c11 * d1
            fc0, fc1 = c00 * fb0 + c01 * fb1, c10 * fb0 + c11 * fb1
            j00, j01, j10, j11 = (c00 * j00 + c01 * j10, c00 * j01 + c01 * j11,
                                  c10 * j00 + c11 * j10, c10 * j01 + c11 * j11)
        if not (isf(x0) and isf(x1) and isf(fc0) and isf(fc1)):
            return self._faulted(Fault.NONFINITE_STATE)

        # singularity guard: Frobenius condition number of J_C
        det = j00 * j11 - j01 * j10
        if det == 0.0:
            return self._faulted(Fault.SINGULAR, (x0, x1), (fc0, fc1))
        inv = 1.0 / det
        i00, i01, i10, i11 = j11 * inv, -j01 * inv, -j10 * inv, j00 * inv
        if not ((j00 * j00 + j01 * j01 + j10 * j10 + j11 * j11) * (i00 * i00 + i01 * i01 + i10 * i10 + i11 * i11)
                <= self._cond2):
            return self._faulted(Fault.SINGULAR, (x0, x1), (fc0, fc1))

        # qdot: finite difference over the servo period
        qp0, qp1 = self._qprev
        qd0 = (q0 - qp0) / dt
        qd1 = (q1 - qp1) / dt
        self._qprev = qn

        # (12a-c); x_err, f_err are reported against the caller's references
        e0, e1 = xr0 - x0, xr1 - x1
        vel0, vel1 = j00 * qd0 + j01 * qd1, j10 * qd0 + j11 * qd1
        g0, g1 = fr0 - fc0, fr1 - fc1
        rec = self._record
        if rec:
            c = self.cycle
            c.q, c.jinv, c.f_c, c.qd, c.vel = qn, [[i00, i01], [i10, i11]], [fc0, fc1], [qd0, qd1], [vel0, vel1]
            c.x_d, c.xd_d, c.f_d = x_d, xd_d, f_d
            if self._fill_xc:
                c.x_c = [x0, x1]
            if self._fill_jc:
                c.jc = [[j00, j01], [j10, j11]]
            if self._fill_err:
                c.x_err, c.f_err = [e0, e1], [g0, g1]
            if self._h_ref:
                for h in self._h_ref:
                    h(c)
                (xr0, xr1), (vr0, vr1), (fr0, fr1) = c.x_d, c.xd_d, c.f_d
                el0, el1 = xr0 - x0, xr1 - x1
            else:
                el0, el1 = e0, e1
            c.f = c.f_c
            for h in self._h_measure:
                h(c)
            vel0, vel1 = c.vel
            c.f_pi, c.kfp, c.kfi = c.f, self.kfp, self.kfi
            for h in self._h_schedule:
                h(c)
            fp0, fp1 = c.f_pi
        else:
            el0, el1 = e0, e1
            fp0, fp1 = fc0, fc1

        # (13a-c) selection; (14a, 14b)
        s0, s1 = self.s
        n0, n1 = self.ns
        xe0, xe1 = n0 * el0, n1 * el1
        xde0, xde1 = n0 * (vr0 - vel0), n1 * (vr1 - vel1)
        fe0, fe1 = s0 * (fr0 - fp0), s1 * (fr1 - fp1)
        qe0, qe1 = i00 * xe0 + i01 * xe1, i10 * xe0 + i11 * xe1
        qde0, qde1 = i00 * xde0 + i01 * xde1, i10 * xde0 + i11 * xde1
        te0, te1 = j00 * fe0 + j10 * fe1, j01 * fe0 + j11 * fe1

        # 15b's feed-forward J_C^T S F_d (+ the task-force stages)
        ff0, ff1 = s0 * fr0, s1 * fr1
        if rec:
            if self._fill_qe:
                c.qe = [qe0, qe1]
            if self._fill_qde:
                c.qde = [qde0, qde1]
            if self._fill_te:
                c.tau_e = [te0, te1]
            c.f_ff = [ff0, ff1]
            for h in self._h_task:
                h(c)
            ff0, ff1 = c.f_ff
            (kfp0, kfp1), (kfi0, kfi1) = c.kfp, c.kfi
        else:
            (kfp0, kfp1), (kfi0, kfi1) = self.kfp, self.kfi
        tff0, tff1 = j00 * ff0 + j10 * ff1, j01 * ff0 + j11 * ff1

        # the integrals of (15a) and (15b), stepped (committed below); tau'_e = clip(tau_e) as
        # max(-tmax, min(tmax, tau_e)) does it
        tm0, tm1 = self.tau_max
        ip, if_ = self._ip, self._if
        ipn0, ipn1 = ip[0] + qe0 * dt, ip[1] + qe1 * dt
        u0 = te0 if te0 < tm0 else tm0
        u1 = te1 if te1 < tm1 else tm1
        ifn0 = if_[0] + kfi0 * (u0 if u0 > -tm0 else -tm0) * dt
        ifn1 = if_[1] + kfi1 * (u1 if u1 > -tm1 else -tm1) * dt
        if rec:
            c.tau_ff = [tff0, tff1]
            c.ip_new, c.if_new = [ipn0, ipn1], [ifn0, ifn1]
            for h in self._h_int:
                h(c)
            (ipn0, ipn1), (ifn0, ifn1) = c.ip_new, c.if_new

        # (15a) (+ the joint-torque stages)
        (kpp0, kpp1), (kpi0, kpi1), (kpd0, kpd1) = self.kpp, self.kpi, self.kpd
        tp0 = kpp0 * qe0 + kpi0 * ipn0 + kpd0 * qde0
        tp1 = kpp1 * qe1 + kpi1 * ipn1 + kpd1 * qde1
        if rec:
            c.tau_p = [tp0, tp1]
            for h in self._h_joint:
                h(c)
            (tp0, tp1), (tff0, tff1) = c.tau_p, c.tau_ff

        # (15b), (16), the actuator limit (a clipped joint commits its integrals only without
        # conditional integration)
        lim0, lim1 = self.tau_limit
        tf0 = tff0 + kfp0 * te0 + ifn0
        tf1 = tff1 + kfp1 * te1 + ifn1
        t0, t1 = tp0 + tf0, tp1 + tf1
        sat0 = t0 > lim0 or t0 < -lim0
        sat1 = t1 > lim1 or t1 < -lim1
        hold = self.conditional_integration
        if sat0:
            t0 = lim0 if t0 > 0.0 else -lim0
        if not (sat0 and hold):
            ip[0], if_[0] = ipn0, ifn0
        if sat1:
            t1 = lim1 if t1 > 0.0 else -lim1
        if not (sat1 and hold):
            ip[1], if_[1] = ipn1, ifn1
        if not (isf(t0) and isf(t1) and isf(tp0) and isf(tp1) and isf(tf0) and isf(tf1)):
            return self._faulted(Fault.NONFINITE_STATE, (x0, x1), (fc0, fc1))
        if rec and self._h_after:
            c.tau = [t0, t1]
            for h in self._h_after:
                h(c)
        return _tuple_new(ControlOutput, ((t0, t1), (tp0, tp1), (tf0, tf1), (x0, x1), (fc0, fc1), (e0, e1), (g0, g1),
                                          0, sat0 or sat1))
