"""The peg-and-hole contact model (sim_node/peg.py) against hand-computed forces."""
import math

import numpy as np
import pytest

from hybrid_hil.sim_node.peg import PegContact, PegHoleParams

P = PegHoleParams(block_x=0.0, block_y=0.0, block_angle=0.0, damping=0.0, friction=0.2)
R, RH, K, MU = P.radius, P.hole_radius, P.stiffness, P.friction


def test_no_contact_in_free_space_and_centred_in_the_hole():
    c = PegContact(P)
    assert c.wrench(-1e-3, 0.0, 0.0)[3] == 0
    w = c.wrench(5e-3, 0.0, 0.0)      # centred, aligned, 5 mm in: 12.5 um gap each side
    assert w[3] == 0 and w[0] == w[1] == w[2] == 0.0


def test_one_point_contact_corner_on_face():
    """Tilted peg, only the leading corner c- on the face: N = k pen at the corner, moment
    (c - t) x f about the tip, friction mu N against the slip once it slides."""
    a, pen, ty = 0.01, 1e-6, -3e-3
    tx = pen - R * math.sin(a)
    c = PegContact(P)
    w = c.wrench(tx, ty, a)
    cs = c.contacts()
    assert [x["feature"] for x in cs] == ["face"] and cs[0]["slot"] == 1
    n = K * pen
    assert w[0] == pytest.approx(-n, rel=1e-9)
    assert w[1] == pytest.approx(0.0, abs=1e-9)
    # moment of (-N, 0) at (r sin a, -r cos a) from the tip
    assert w[2] == pytest.approx(-R * math.cos(a) * n, rel=1e-9)
    # sliding in +y: friction on the peg -mu N in y (the stick spring saturates at once)
    c.reset()
    w = c.wrench(tx, ty, a, vy=0.1, h=5e-6)    # k_t v h = 50 N > mu N
    assert w[1] == pytest.approx(-MU * n, rel=1e-9)
    # a tiny slip stays stuck: the stick spring k_t v h (below mu N)
    c.reset()
    w = c.wrench(tx, ty, a, vy=1e-6, h=5e-6)
    assert w[1] == pytest.approx(-P.tangential_stiffness * 1e-6 * 5e-6, rel=1e-9)


def test_flat_end_face_on_the_edge_is_two_supports():
    """Aligned peg straddling the hole's +y edge: the corner c+ on the face and the edge on the
    tip face, each k pen."""
    pen, ty = 2e-6, 3e-3
    c = PegContact(P)
    w = c.wrench(pen, ty, 0.0)
    feats = sorted(x["feature"] for x in c.contacts())
    assert feats == ["face", "tip_face"]
    assert w[0] == pytest.approx(-2 * K * pen)
    # moments about the tip: corner at +r, edge at RH - ty, both pushing -x
    assert w[2] == pytest.approx(K * pen * R + K * pen * (RH - ty))


def two_point_pose(depth=5e-3, a=0.006, pen_a=1e-6):
    """Tip corner c+ on the +y wall, the -y edge on the peg's -n side (Whitney's two-point contact)."""
    ty = RH + pen_a - R * math.cos(a)
    tx = depth + R * math.sin(a)     # the corner at `depth`
    b = tx * math.sin(a) - (RH + ty) * math.cos(a)
    pen_b = R + b
    return tx, ty, a, pen_b


def test_two_point_contact_forces():
    tx, ty, a, pen_b = two_point_pose()
    assert pen_b > 0
    c = PegContact(P)
    w = c.wrench(tx, ty, a)
    cs = {x["feature"]: x for x in c.contacts()}
    assert set(cs) == {"wall", "side"}
    assert cs["wall"]["N"] == pytest.approx(K * 1e-6, rel=1e-6)
    assert cs["side"]["N"] == pytest.approx(K * pen_b, rel=1e-6)
    n_a, n_b = K * 1e-6, K * pen_b
    # the wall pushes -y at the corner; the edge pushes +n at (0, -RH)
    nb = np.array([-math.sin(a), math.cos(a)])
    f = np.array([0.0, -n_a]) + n_b * nb
    assert w[:2] == pytest.approx(f, rel=1e-6)
    corner = np.array([tx - R * math.sin(a), ty + R * math.cos(a)]) - (tx, ty)
    edge = np.array([0.0, -RH]) - (tx, ty)
    m = corner[0] * (-n_a) - corner[1] * 0.0 + edge[0] * n_b * nb[1] - edge[1] * n_b * nb[0]
    assert w[2] == pytest.approx(m, rel=1e-6)


def _push(c, pose, fx, m, t_end=0.03, h=5e-6, mass=0.1, inertia=1e-4):
    """A free peg (reference at its tip) under an applied axial force and moment, from rest."""
    x, y, a = pose
    v = np.zeros(3)
    n = int(t_end / h)
    for k in range(n):
        if k == n // 2:
            _push.x_mid = x
        w = c.wrench(x, y, a, v[0], v[1], v[2], h)
        v[0] += h * (fx + w[0]) / mass
        v[1] += h * w[1] / mass
        v[2] += h * (m + w[2]) / inertia
        x += h * v[0]; y += h * v[1]; a += h * v[2]
    return x, y, a, w


def test_jamming_against_whitney_two_point_balance():
    """Two-point contact at depth l with a moment M at the tip and no lateral force: the walls
    balance it with N_A = N_B = M / l, and friction (mu N each, against insertion) holds an
    axial push up to F* = 2 mu M / l.  Below F* the peg jams; above, it slides in."""
    depth, moment = 5e-3, 0.5
    f_star = 2 * MU * moment / depth          # 40 N
    p = PegHoleParams(block_x=0.0, block_y=0.0, damping=200.0, friction=MU)
    tx, ty, a, _ = two_point_pose(depth, 0.006, 0.0)
    c = PegContact(p)
    x, y, aa, w = _push(c, (tx, ty, a), 0.5 * f_star, moment, t_end=0.04)
    # jammed: after the first settling (the contacts' elastic give, a few um) it does not move
    assert abs(x - tx) < 1e-5
    assert abs(x - _push.x_mid) < 2e-7
    ns = sorted(k["N"] for k in c.contacts())
    assert len(ns) == 2
    # the stuck friction forces are below mu N and need not be equal (the balance is statically
    # indeterminate), so N_A, N_B sit near M / l, not on it
    assert ns[0] == pytest.approx(moment / depth, rel=0.15) and ns[1] == pytest.approx(moment / depth, rel=0.15)
    c.reset()
    x, *_ = _push(c, (tx, ty, a), 1.5 * f_star, moment, t_end=0.01)
    assert x - tx > 1e-4                           # slides in
