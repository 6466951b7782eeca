r"""Planar peg-and-hole contact: a rigid peg held by the hand against a fixed block with a hole (Fig 11).

A pure model (no I/O, no clock).  Raibert & Craig (1981), Fig 11: "peg in hole
insertion ... diameter = 15.9 mm, clearance = 0.025 mm (1 mil), no chamfer", done as
planar (X, Y, theta) motion.  This module is the planar section of that task, the
setting of the classic quasi-static analyses of rigid-peg insertion (Whitney 1982,
"Quasi-static assembly of compliantly supported rigid parts", J. Dyn. Sys. Meas. Control
104; Simunovic 1975): a rectangle of width 2r against a slot of width 2R.

Geometry (block frame {K}: origin at the hole's mouth on its axis, K-x along the axis
INTO the block, K-y lateral).  The block's material is x > 0 outside the slot |y| < R,
and x > depth (the bottom).  The hole's edges are the two points e+- = (0, +-R) (sharp:
no chamfer).  The peg: tip centre t, axis u = (cos a, sin a) (pointing into the hole when
a = 0), n = u rotated +90 deg; tip corners c+- = t +- r n; the body occupies
-length < (p - t).u < 0, |(p - t).n| < r.  R = r + clearance / 2.

Contacts (at most four, each in a fixed slot so that its friction state persists):

- slot 0, 1: the tip corners c+, c- against the block: the face (normal -x) or a wall
  (normal -sgn(y) y) whichever the corner has penetrated less (nearest feature), or
  the bottom (normal -x) inside the slot past ``depth``;
- slot 2, 3: the hole's edges e+, e- against the peg: its side (the force on the peg
  along -sgn(b) n, b = (e - t).n, penetration r - |b|) or its tip face (force -u,
  penetration -(e - t).u), whichever is less.

One-point contact (a corner on the face or a wall; an edge on the peg's side), two-point
contact (a corner on one wall and the opposite edge on the peg's side: Whitney's
two-point contact), and three/four-point states (the end face straddling the edge)
arise from these, so do wedging and jamming: the friction cones of two points that
balance the applied wrench.

Per contact: normal force N = max(0, k pen + c pen_dot) (a penalty spring-damper;
the stiffness k stands for the local contact stiffness of the steel parts and their
mounts), and Coulomb friction with true sticking (an elasto-plastic "bristle", Dahl /
Dupont style): a tangential spring k_t s anchored where the contact started, with
|k_t s| <= mu N; beyond it the anchor slides (the contact slips at mu N).  The force
on the peg is N nrm + T tan at the contact point (nrm the unit normal pointing out of
the block, tan = nrm rotated +90 deg); the wrench is summed about the tip centre.

Stiffness against clearance.  The radial gap is 12.5 um; with k = 1e8 N/m a wall
contact of 50 N penetrates 0.5 um (4 % of the radial gap, 2 % of the clearance).  The
price is the step: the peg and hand seen at a contact point have an effective mass of
~0.085 kg (hand 0.58 kg, 1e-3 kg m^2 at 0.1 m), so omega = sqrt(k / m) ~ 3.4e4 rad/s
(5.5 kHz); semi-implicit Euler is stable for omega h < 2 and keeps the frequency within
(omega h)^2 / 24: h = 5 us (200 kHz, the plant3 default) gives omega h = 0.17.  The
same holds for k_t.  See docs/fig11.md for the limits of the model.
"""
from __future__ import annotations

import math
from dataclasses import dataclass

import numpy as np
from numba import njit

N_SLOTS = 4
# contact features (slot kinds)
FEAT_NONE, FEAT_FACE, FEAT_WALL, FEAT_BOTTOM, FEAT_SIDE, FEAT_TIPFACE = 0, 1, 2, 3, 4, 5
FEATURE_NAMES = ("none", "face", "wall", "bottom", "side", "tip_face")


@dataclass(frozen=True)
class PegHoleParams:
    """The peg, the hole and the contact law (Fig 11's numbers by default)."""

    diameter: float = 0.0159
    """Peg diameter 2r, m (the paper: 15.9 mm)."""
    clearance: float = 0.025e-3
    """Diametral clearance 2(R - r), m (the paper: 0.025 mm, 1 mil)."""
    peg_length: float = 0.04
    """Peg stick-out from the fingers, m (how far its sides reach back from the tip)."""
    hole_depth: float = 0.025
    """Hole depth (the bottom), m."""
    stiffness: float = 1e8
    """Normal contact stiffness k, N/m."""
    damping: float = 600.0
    """Normal contact damping c, N s/m (~0.1 of critical at the 0.085 kg contact mass)."""
    friction: float = 0.2
    """Coulomb coefficient mu (dry steel on steel, lightly oiled: 0.1-0.2; a parameter)."""
    tangential_stiffness: float = 1e8
    """Stick spring k_t, N/m."""
    block_x: float = 0.80
    """The hole's mouth centre in {B}, x, m."""
    block_y: float = 0.0
    """... y, m."""
    block_angle: float = 0.0
    """Angle of the hole's axis (K-x) from B-X, rad."""

    def __post_init__(self) -> None:
        for name in ("diameter", "peg_length", "hole_depth", "stiffness", "tangential_stiffness"):
            v = getattr(self, name)
            if not (math.isfinite(v) and v > 0.0):
                raise ValueError(f"{name}: must be finite and > 0, got {v!r}")
        for name in ("clearance", "damping", "friction"):
            v = getattr(self, name)
            if not (math.isfinite(v) and v >= 0.0):
                raise ValueError(f"{name}: must be finite and >= 0, got {v!r}")
        for name in ("block_x", "block_y", "block_angle"):
            if not math.isfinite(getattr(self, name)):
                raise ValueError(f"{name}: must be finite, got {getattr(self, name)!r}")

    @property
    def radius(self) -> float:
        return 0.5 * self.diameter

    @property
    def hole_radius(self) -> float:
        return 0.5 * (self.diameter + self.clearance)

    def vector(self) -> np.ndarray:
        """The kernel's parameter vector (layout _G_*)."""
        return np.array([self.radius, self.hole_radius, self.peg_length, self.hole_depth, self.stiffness,
                         self.damping, self.friction, self.tangential_stiffness, self.block_x,
                         self.block_y, self.block_angle], dtype=np.float64)


_G_R, _G_RH, _G_LEN, _G_DEPTH, _G_K, _G_C, _G_MU, _G_KT, _G_BX, _G_BY, _G_BA = range(11)
# per-slot output record
_O_PX, _O_PY, _O_NX, _O_NY, _O_N, _O_T, _O_PEN, _O_FEAT = range(8)
N_REC = 8


@njit(cache=True)
def _slot(i, px, py, nx, ny, pen, feat, vx, vy, om, tx, ty, g, h, anchor, sfeat, rec):
    """One contact slot: normal and friction force on the peg at (px, py) ({K}), accumulated into rec[i]."""
    if feat == 0 or pen <= 0.0:
        anchor[i] = 0.0
        sfeat[i] = 0
        for j in range(N_REC):
            rec[i, j] = 0.0
        return
    if sfeat[i] != feat:          # a new contact (or a new feature): friction starts unloaded
        anchor[i] = 0.0
        sfeat[i] = feat
    # velocity of the peg's material point at the contact (rigid body about the tip)
    wx = vx - om * (py - ty)
    wy = vy + om * (px - tx)
    vn = wx * nx + wy * ny
    bx, by = -ny, nx                      # tangent: normal rotated +90 deg
    vt = wx * bx + wy * by
    nf = g[_G_K] * pen - g[_G_C] * vn     # pen grows when the point moves against the normal
    if nf < 0.0:
        nf = 0.0
    # elasto-plastic Coulomb friction: stick spring capped at mu N
    kt = g[_G_KT]
    s = anchor[i] + vt * h
    cap = g[_G_MU] * nf
    if kt * abs(s) > cap:
        s = cap / kt if s > 0.0 else -cap / kt
    anchor[i] = s
    tf = -kt * s
    rec[i, _O_PX] = px
    rec[i, _O_PY] = py
    rec[i, _O_NX] = nx
    rec[i, _O_NY] = ny
    rec[i, _O_N] = nf
    rec[i, _O_T] = tf
    rec[i, _O_PEN] = pen
    rec[i, _O_FEAT] = feat


@njit(cache=True)
def contact(g, tip_x, tip_y, ang, vx, vy, om, h, anchor, sfeat, rec, out):
    """The contact wrench on the peg for its tip pose (tip_x, tip_y, ang) and velocity in {B}.

    g: PegHoleParams.vector(); h: the step, s (the stick springs advance by v h);
    anchor (4 floats), sfeat (4 ints): the slots' friction state, updated in place;
    rec (4 x 8): per-slot record in {K} (point, normal, N, T, penetration, feature);
    out (8): [Fx, Fy (in {B}), M (about the tip), contacts, max penetration,
    max wall/side penetration, tip depth along K-x, tip lateral K-y].
    """
    ca, sa = math.cos(g[_G_BA]), math.sin(g[_G_BA])
    dx, dy = tip_x - g[_G_BX], tip_y - g[_G_BY]
    tx, ty = ca * dx + sa * dy, -sa * dx + ca * dy          # tip in {K}
    a = ang - g[_G_BA]
    kvx, kvy = ca * vx + sa * vy, -sa * vx + ca * vy
    ux, uy = math.cos(a), math.sin(a)
    nxp, nyp = -uy, ux
    r = g[_G_R]
    rh = g[_G_RH]
    depth = g[_G_DEPTH]
    for c in range(2):
        sgn = 1.0 if c == 0 else -1.0
        px = tx + sgn * r * nxp
        py = ty + sgn * r * nyp
        feat = 0
        pen = 0.0
        nx = -1.0
        ny = 0.0
        if px > 0.0:
            if abs(py) < rh:
                if px > depth:
                    feat, pen = FEAT_BOTTOM, px - depth
            else:
                pw = abs(py) - rh
                if px <= pw:
                    feat, pen = FEAT_FACE, px
                else:
                    feat, pen = FEAT_WALL, pw
                    nx, ny = 0.0, (-1.0 if py > 0.0 else 1.0)
        _slot(c, px, py, nx, ny, pen, feat, kvx, kvy, om, tx, ty, g, h, anchor, sfeat, rec)
    for e in range(2):
        ey = rh if e == 0 else -rh
        ex = 0.0
        aa = (ex - tx) * ux + (ey - ty) * uy
        bb = (ex - tx) * nxp + (ey - ty) * nyp
        feat = 0
        pen = 0.0
        nx = 0.0
        ny = 0.0
        if -g[_G_LEN] < aa < 0.0 and abs(bb) < r:
            ps = r - abs(bb)
            pt = -aa
            if ps <= pt:
                feat, pen = FEAT_SIDE, ps
                sb = 1.0 if bb > 0.0 else -1.0
                nx, ny = -sb * nxp, -sb * nyp
            else:
                feat, pen = FEAT_TIPFACE, pt
                nx, ny = -ux, -uy
        _slot(2 + e, ex, ey, nx, ny, pen, feat, kvx, kvy, om, tx, ty, g, h, anchor, sfeat, rec)
    fx = 0.0
    fy = 0.0
    m = 0.0
    ncont = 0
    pmax = 0.0
    pwall = 0.0
    for i in range(N_SLOTS):
        if rec[i, _O_FEAT] == 0:
            continue
        ncont += 1
        nx, ny = rec[i, _O_NX], rec[i, _O_NY]
        nf, tf = rec[i, _O_N], rec[i, _O_T]
        fkx = nf * nx - tf * ny
        fky = nf * ny + tf * nx
        fx += fkx
        fy += fky
        m += (rec[i, _O_PX] - tx) * fky - (rec[i, _O_PY] - ty) * fkx
        p = rec[i, _O_PEN]
        if p > pmax:
            pmax = p
        f = rec[i, _O_FEAT]
        if (f == FEAT_WALL or f == FEAT_SIDE) and p > pwall:
            pwall = p
    out[0] = ca * fx - sa * fy
    out[1] = sa * fx + ca * fy
    out[2] = m
    out[3] = ncont
    out[4] = pmax
    out[5] = pwall
    out[6] = tx
    out[7] = ty


class PegContact:
    """A stateful convenience wrapper (tests, scripts): the kernel with its own friction state."""

    def __init__(self, params: PegHoleParams = PegHoleParams()) -> None:
        self.params = params
        self.g = params.vector()
        self.anchor = np.zeros(N_SLOTS)
        self.sfeat = np.zeros(N_SLOTS, dtype=np.int64)
        self.rec = np.zeros((N_SLOTS, N_REC))
        self.out = np.zeros(8)

    def reset(self) -> None:
        self.anchor[:] = 0.0
        self.sfeat[:] = 0

    def wrench(self, tip_x, tip_y, ang, vx=0.0, vy=0.0, om=0.0, h=5e-6) -> np.ndarray:
        """[Fx, Fy, M about the tip, contacts, max pen, max wall pen, depth, lateral] (see ``contact``)."""
        contact(self.g, tip_x, tip_y, ang, vx, vy, om, h, self.anchor, self.sfeat, self.rec, self.out)
        return self.out.copy()

    def contacts(self) -> list[dict]:
        """The active contacts of the last call: feature, point, normal, N, T, penetration ({K})."""
        out = []
        for i in range(N_SLOTS):
            r = self.rec[i]
            if r[_O_FEAT]:
                out.append({"slot": i, "feature": FEATURE_NAMES[int(r[_O_FEAT])], "point": (r[_O_PX], r[_O_PY]),
                            "normal": (r[_O_NX], r[_O_NY]), "N": r[_O_N], "T": r[_O_T], "pen": r[_O_PEN]})
        return out
