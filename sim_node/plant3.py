r"""The simulated 3-joint planar arm, wrist, hand and peg against the holed block (Fig 11): a pure model.

No I/O and no clock: ``Arm3Plant.advance(tau, duration)`` integrates over ``duration``
simulated seconds with the joint forces held (zero-order hold), like sim_node/plant.py,
whose structure it follows (eqs 5-11 of Raibert & Craig 1981, extended by one joint).

Model.  Joints q = (q1 rad, q2 m, q3 rad): the 2-DOF arm of Fig 5 and the wrist
rotation q3 (drivers/arm3.py).  The flange sits at W = Lambda_2(q) (eq 10) with angle
phi = q1 + q3.  The hand (with the peg) is one rigid body: origin p (the sensor hub),
angle psi, mass M3, rotational inertia Ih about p; it is tied to the flange by the
wrist's springs, translational Kw (isotropic, eq 7-8) and torsional K_theta:

    wrist force on the hand    F_w = -Kw (p - W),   M_w = -K_theta (psi - phi)
    joints  (eqs 5-6, + q3)    M_i(q) qdd_i = tau_i + B_i + [J_f^T (-F_w, -M_w)]_i + inertial terms
    hand    (eqs 7-8, + psi)   M3 pdd = F_w + F_c,     Ih psidd = M_w + M_c + (tip - p) x F_c

J_f = d (W, phi) / dq (drivers/arm3.flange_jacobian); (F_c, M_c) the peg's contact
wrench at its tip (sim_node/peg.py), the tip at p + L (cos psi, sin psi).  M_i: I1(q2)
and M2 as in plant.py (the arm without the hand), I3 for the wrist joint; the I1'
Coriolis/centrifugal terms as in plant.py; the wrist joint's inertia is taken as
decoupled from joint 1 (its link is light beside the hand, which is modelled as its own
body; the rotor's reflected inertia, which dominates I3, turns with q3 only).

Sensed wrench (the force the wrist applies to the hand, common.md), in the sensor frame
{H} (angle phi): ^H F = R(phi)^T F_w, ^H Mz = M_w.

Friction, eq (11), per joint with plant.py's stick-slip kernel (``_joint_velocity``: the
stick decision on the net generalized force, the static level while sliding inside the band,
as plant.py's defaults ``stick_force = "net"``, ``band_sliding = "static"``).

Third-joint constants (not in the paper; reasoned, docs/fig11.md):
- I3 = 0.05 kg m^2: the wrist rotor's reflected inertia J_m N^2 (a ~5e-6 kg m^2 motor
  rotor through a ~100:1 gear), the hand's own 1e-3 kg m^2 being in Ih;
- tau_c3 = 0.3 N m, tau_s3 = 0.345 N m: joint 1's 5.0 / 5.75 N m scaled to a wrist drive
  of ~1/16 of its torque (the same static/Coulomb ratio 1.15);
- K_theta = 1.4e3 N m/rad: the Maltese cross's Kw = 8e5 N/m acting at the ~0.03 m web
  radius on the two webs that bend in plane torsion, 2 x Kw r^2 ~ 1.4e3;
- Ih = 1e-3 kg m^2: 0.58 kg at a ~4 cm radius of gyration.

Integration: semi-implicit Euler at ``step_hz`` (200 kHz: the stiff contact, see peg.py).
"""
from __future__ import annotations

import math
from dataclasses import dataclass, field
from typing import NamedTuple

import numpy as np
from numba import njit

from hybrid_hil.drivers.arm3 import Arm3Geometry, flange_pose, inverse_kinematics
from hybrid_hil.sim_node.peg import N_REC, N_SLOTS, PegHoleParams, contact
from hybrid_hil.sim_node.plant import _joint_velocity


@dataclass(frozen=True)
class Arm3Friction:
    """Joint friction of eq (11) for q1 (N m), q2 (N), q3 (N m)."""

    tau_c: tuple[float, ...] = (5.00, 3.5, 0.30)
    tau_s: tuple[float, ...] = (5.75, 4.6, 0.345)
    viscous: tuple[float, ...] = (0.0, 0.0, 0.0)
    stick_band: float = 1e-3
    """Tip speed below which a joint counts as at rest, m/s (rotary joints: over their radius)."""

    def __post_init__(self) -> None:
        for name in ("tau_c", "tau_s", "viscous"):
            v = getattr(self, name)
            if len(v) != 3 or not all(math.isfinite(x) and x >= 0.0 for x in v):
                raise ValueError(f"{name}: needs 3 finite values >= 0 (q1, q2, q3), got {v!r}")
        if any(s < c for s, c in zip(self.tau_s, self.tau_c)):
            raise ValueError(f"tau_s: must be >= tau_c {self.tau_c!r}, got {self.tau_s!r}")
        if not (math.isfinite(self.stick_band) and self.stick_band >= 0.0):
            raise ValueError(f"stick_band: must be finite and >= 0, got {self.stick_band!r}")


@dataclass(frozen=True)
class Arm3PlantParams:
    """Arm, wrist, hand, peg and block (Appendix A where the paper has a number)."""

    geometry: Arm3Geometry = field(default_factory=Arm3Geometry)
    I1_coeffs: tuple[float, ...] = (3.98, -5.25, 6.47)
    M2: float = 6.68
    I3: float = 0.05
    """Wrist joint inertia (rotor reflected), kg m^2."""
    M3: float = 0.58
    """Hand + peg mass, kg."""
    Ih: float = 1e-3
    """Hand + peg rotational inertia about the sensor hub, kg m^2."""
    Kw: float = 8e5
    K_theta: float = 1.4e3
    """Wrist torsional stiffness about the plane's normal, N m/rad."""
    friction: Arm3Friction = field(default_factory=Arm3Friction)
    peg: PegHoleParams = field(default_factory=PegHoleParams)
    step_hz: int = 200000

    def __post_init__(self) -> None:
        for name in ("M2", "I3", "M3", "Ih", "Kw", "K_theta"):
            v = getattr(self, name)
            if not (math.isfinite(v) and v > 0.0):
                raise ValueError(f"{name}: must be finite and > 0, got {v!r}")
        if len(self.I1_coeffs) != 3 or not all(math.isfinite(c) for c in self.I1_coeffs):
            raise ValueError(f"I1_coeffs: needs 3 finite values, got {self.I1_coeffs!r}")
        if isinstance(self.step_hz, bool) or not isinstance(self.step_hz, int) or self.step_hz <= 0:
            raise ValueError(f"step_hz: must be a positive int, got {self.step_hz!r}")


class Arm3Outputs(NamedTuple):
    t: float
    q: tuple[float, float, float]
    wrench_H: tuple[float, float, float]
    """Sensed (Fx, Fy, Mz) in {H}, N and N m."""
    tip: tuple[float, float, float]
    """True peg tip (x, y) in {B} and peg angle psi."""
    contact_wrench: tuple[float, float, float]
    """Contact force on the peg in {B} and its moment about the tip."""
    contacts: int
    max_pen: float
    max_wall_pen: float
    depth: float
    """Tip centre along the hole axis from the mouth, m (> 0: inside)."""
    lateral: float
    """Tip centre across the hole axis, m."""


# state layout
_X_Q1, _X_Q2, _X_Q3, _X_QD1, _X_QD2, _X_QD3, _X_PX, _X_PY, _X_PSI, _X_VX, _X_VY, _X_OM = range(12)
_P_C0, _P_C1, _P_C2, _P_M2, _P_I3, _P_M3, _P_IH, _P_KW, _P_KT, _P_L, _P_LT, \
    _P_TC1, _P_TC2, _P_TC3, _P_TS1, _P_TS2, _P_TS3, _P_B1, _P_B2, _P_B3, _P_BAND = range(21)


@njit(cache=True)
def _integrate3(n, h, x, stuck, tau, p, g, anchor, sfeat, rec, cout, stats):
    """n semi-implicit Euler steps; x (12), stuck (3), friction state in place.

    stats[0]: max wall/side penetration seen, stats[1]: max |net contact force| seen,
    stats[2]: max single-contact normal force seen."""
    q1 = x[0]; q2 = x[1]; q3 = x[2]; qd1 = x[3]; qd2 = x[4]; qd3 = x[5]
    px = x[6]; py = x[7]; psi = x[8]; vx = x[9]; vy = x[10]; om = x[11]
    st1 = stuck[0] != 0
    st2 = stuck[1] != 0
    st3 = stuck[2] != 0
    c0 = p[_P_C0]; c1 = p[_P_C1]; c2 = p[_P_C2]
    m2 = p[_P_M2]; i3 = p[_P_I3]; m3 = p[_P_M3]; ih = p[_P_IH]
    kw = p[_P_KW]; kth = p[_P_KT]; l = p[_P_L]; lt = p[_P_LT]
    band = p[_P_BAND]
    for k in range(n):
        c = math.cos(q1)
        s = math.sin(q1)
        wx = q2 * c + l * s
        wy = q2 * s - l * c
        phi = q1 + q3
        # wrist springs: force/moment the wrist applies to the hand
        fwx = -kw * (px - wx)
        fwy = -kw * (py - wy)
        mw = -kth * (psi - phi)
        # reaction on the flange, through J_f^T (rows W_x, W_y, phi)
        j11 = -q2 * s + l * c
        j21 = q2 * c + l * s
        i1 = c0 + q2 * (c1 + c2 * q2)
        di1 = c1 + 2.0 * c2 * q2
        f1 = tau[0] - (j11 * fwx + j21 * fwy + mw) - di1 * qd1 * qd2
        f2 = tau[1] - (c * fwx + s * fwy) + 0.5 * di1 * qd1 * qd1
        f3 = tau[2] - mw
        # plant.py's kernel: the stick decision reads the net force, static level inside the band
        qd1, st1 = _joint_velocity(qd1, st1, f1, f1, i1, h, p[_P_TC1], p[_P_TS1], p[_P_B1],
                                   band / math.sqrt(q2 * q2 + l * l), False)
        qd2, st2 = _joint_velocity(qd2, st2, f2, f2, m2, h, p[_P_TC2], p[_P_TS2], p[_P_B2], band, False)
        qd3, st3 = _joint_velocity(qd3, st3, f3, f3, i3, h, p[_P_TC3], p[_P_TS3], p[_P_B3], band / lt, False)
        # the peg's tip and its velocity
        cp = math.cos(psi)
        sp = math.sin(psi)
        tx = px + lt * cp
        ty = py + lt * sp
        tvx = vx - om * lt * sp
        tvy = vy + om * lt * cp
        contact(g, tx, ty, psi, tvx, tvy, om, h, anchor, sfeat, rec, cout)
        fcx = cout[0]
        fcy = cout[1]
        mc = cout[2] + (lt * cp) * fcy - (lt * sp) * fcx     # moved to the hub
        if cout[5] > stats[0]:
            stats[0] = cout[5]
        fm = math.sqrt(fcx * fcx + fcy * fcy)
        if fm > stats[1]:
            stats[1] = fm
        for j in range(rec.shape[0]):
            if rec[j, 4] > stats[2]:
                stats[2] = rec[j, 4]
        vx += h * (fwx + fcx) / m3
        vy += h * (fwy + fcy) / m3
        om += h * (mw + mc) / ih
        q1 += h * qd1
        q2 += h * qd2
        q3 += h * qd3
        px += h * vx
        py += h * vy
        psi += h * om
    x[0] = q1; x[1] = q2; x[2] = q3; x[3] = qd1; x[4] = qd2; x[5] = qd3
    x[6] = px; x[7] = py; x[8] = psi; x[9] = vx; x[10] = vy; x[11] = om
    stuck[0] = 1 if st1 else 0
    stuck[1] = 1 if st2 else 0
    stuck[2] = 1 if st3 else 0


class Arm3Plant:
    """The simulated 3-joint arm with the peg (module docstring).  ``reset`` places it."""

    def __init__(self, params: Arm3PlantParams = Arm3PlantParams(), tick_hz: float | None = None) -> None:
        """``tick_hz``: the control rate a node advances it by (``steps_per_tick`` steps a period, as
        ``advance(tau, 1 / tick_hz)`` rounds it); None: 0 (no tick)."""
        if not isinstance(params, Arm3PlantParams):
            raise ValueError(f"params: must be Arm3PlantParams, got {type(params).__name__}")
        self.steps_per_tick = 0 if tick_hz is None else max(1, int(round(params.step_hz / tick_hz)))
        self.params = params
        self._h = 1.0 / params.step_hz
        fr = params.friction
        gm = params.geometry
        self._p = np.array([*params.I1_coeffs, params.M2, params.I3, params.M3, params.Ih, params.Kw,
                            params.K_theta, gm.link_offset, gm.tool_length, *fr.tau_c, *fr.tau_s,
                            *fr.viscous, fr.stick_band], dtype=np.float64)
        self._g = params.peg.vector()
        self._x = np.zeros(12)
        self._stuck = np.zeros(3, dtype=np.int64)
        self._anchor = np.zeros(N_SLOTS)
        self._sfeat = np.zeros(N_SLOTS, dtype=np.int64)
        self._rec = np.zeros((N_SLOTS, N_REC))
        self._cout = np.zeros(8)
        self.stats = np.zeros(3)
        """[max wall/side penetration, max |net contact force|, max single normal force] since the
        last reset of this array (every integration step)."""
        self._k = 0
        self._tau = np.zeros(3)

    @property
    def time(self) -> float:
        return self._k * self._h

    def reset_tip(self, x: float, y: float, theta: float) -> None:
        """At rest with the peg tip at (x, y) in {B} and the peg at angle theta; wrist unloaded; t = 0."""
        q = inverse_kinematics(x, y, theta, self.params.geometry)
        wx, wy, phi = flange_pose(q, self.params.geometry.link_offset)
        self._x[:] = (q[0], q[1], q[2], 0.0, 0.0, 0.0, wx, wy, phi, 0.0, 0.0, 0.0)
        fr = self.params.friction
        self._stuck[:] = [1 if s > 0.0 else 0 for s in fr.tau_s]
        self._anchor[:] = 0.0
        self._sfeat[:] = 0
        self.stats[:] = 0.0
        self._k = 0
        self._update_contact()

    def _update_contact(self) -> None:
        x = self._x
        lt = self.params.geometry.tool_length
        cp, sp = math.cos(x[_X_PSI]), math.sin(x[_X_PSI])
        # evaluate the contact at the present state without advancing the stick springs
        a, f = self._anchor.copy(), self._sfeat.copy()
        contact(self._g, x[_X_PX] + lt * cp, x[_X_PY] + lt * sp, x[_X_PSI], 0.0, 0.0, 0.0, 0.0,
                a, f, self._rec, self._cout)

    @property
    def step_rate(self) -> float:
        """Integration steps per simulated second (the node's wall clock counts in them)."""
        return float(self.params.step_hz)

    @property
    def steps(self) -> int:
        """Integration steps taken since the reset."""
        return self._k

    def advance(self, tau, duration: float) -> None:
        """Integrate ``duration`` s with joint forces ``tau`` held."""
        self.advance_steps(tau, int(round(duration * self.params.step_hz)))

    def advance_steps(self, tau, n: int) -> None:
        """Integrate ``n`` steps of 1 / step_hz with joint forces ``tau`` held."""
        if n <= 0:
            return
        t = self._tau
        t[0], t[1], t[2] = tau
        if not (math.isfinite(t[0]) and math.isfinite(t[1]) and math.isfinite(t[2])):
            raise ValueError(f"tau: must be finite, got {tuple(tau)!r}")
        _integrate3(n, self._h, self._x, self._stuck, t, self._p, self._g, self._anchor, self._sfeat,
                    self._rec, self._cout, self.stats)
        self._k += n

    def outputs(self) -> Arm3Outputs:
        x = self._x
        q = (float(x[0]), float(x[1]), float(x[2]))
        wx, wy, phi = flange_pose(q, self.params.geometry.link_offset)
        fwx = -self.params.Kw * (x[_X_PX] - wx)
        fwy = -self.params.Kw * (x[_X_PY] - wy)
        c, s = math.cos(phi), math.sin(phi)
        mw = -self.params.K_theta * (x[_X_PSI] - phi)
        lt = self.params.geometry.tool_length
        psi = float(x[_X_PSI])
        co = self._cout
        return Arm3Outputs(self.time, q, (c * fwx + s * fwy, -s * fwx + c * fwy, mw),
                           (float(x[_X_PX] + lt * math.cos(psi)), float(x[_X_PY] + lt * math.sin(psi)), psi),
                           (float(co[0]), float(co[1]), float(co[2])), int(co[3]), float(co[4]), float(co[5]),
                           float(co[6]), float(co[7]))
