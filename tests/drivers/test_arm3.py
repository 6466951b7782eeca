"""The 3-joint arm's kinematics (drivers/arm3.py) against finite differences and virtual work."""
import math

import numpy as np
import pytest

from hybrid_hil.drivers.arm import hand_position
from hybrid_hil.drivers.arm3 import (Arm3Geometry, Arm3Kinematics, flange_jacobian, flange_pose, forward,
                                     inverse_kinematics, jacobian, wrench_transform)

G = Arm3Geometry()
POSES = [(0.2, 0.7, -0.2), (0.0, 0.5, 0.0), (-0.6, 1.1, 0.9), (1.2, 0.3, -2.0)]


@pytest.mark.parametrize("q", POSES)
def test_jacobian_matches_finite_differences(q):
    j = np.array(jacobian(q, G))
    h = 1e-7
    fd = np.zeros((3, 3))
    for k in range(3):
        qp = list(q); qm = list(q)
        qp[k] += h; qm[k] -= h
        fd[:, k] = (np.array(forward(qp, G)) - np.array(forward(qm, G))) / (2 * h)
    assert np.allclose(j, fd, atol=1e-7)
    jf = np.array(flange_jacobian(q, G.link_offset))
    fdf = np.zeros((3, 3))
    for k in range(3):
        qp = list(q); qm = list(q)
        qp[k] += h; qm[k] -= h
        fdf[:, k] = (np.array(flange_pose(qp, G.link_offset)) - np.array(flange_pose(qm, G.link_offset))) / (2 * h)
    assert np.allclose(jf, fdf, atol=1e-7)


@pytest.mark.parametrize("q", POSES)
def test_forward_is_the_2dof_wrist_plus_the_tool(q):
    x, y, th = forward(q, G)
    wx, wy = hand_position(q[0], q[1], G.link_offset)
    assert th == pytest.approx(q[0] + q[2])
    assert math.hypot(x - wx, y - wy) == pytest.approx(G.tool_length)
    assert math.atan2(y - wy, x - wx) == pytest.approx(math.atan2(math.sin(th), math.cos(th)))


@pytest.mark.parametrize("q", POSES[:3])
def test_inverse_kinematics_round_trip(q):
    x = forward(q, G)
    q2 = inverse_kinematics(*x, G)
    assert np.allclose(forward(q2, G), x, atol=1e-12)


@pytest.mark.parametrize("q", POSES)
def test_wrench_transform_is_virtual_work(q):
    """tau = J^T (T ^H w) equals the joint torques of a force applied at the tip, computed
    from the flange: a sensed force F at the hub with moment Mz about it is the same load as
    (F, Mz - L F_y^H) at the tip; the flange's joint torques are J_f^T (^B F, Mz)."""
    rng = np.random.default_rng(1)
    for _ in range(5):
        wh = rng.normal(size=3)
        t = np.array(wrench_transform(q, G))
        tau_tip = np.array(jacobian(q, G)).T @ (t @ wh)
        phi = q[0] + q[2]
        rot = np.array([[math.cos(phi), -math.sin(phi)], [math.sin(phi), math.cos(phi)]])
        fb = rot @ wh[:2]
        tau_flange = np.array(flange_jacobian(q, G.link_offset)).T @ np.array([fb[0], fb[1], wh[2]])
        assert np.allclose(tau_tip, tau_flange, atol=1e-12)


def test_protocol_object():
    k = Arm3Kinematics(G)
    assert k.n == 3
    q = POSES[0]
    assert k.forward(q) == forward(q, G)
    assert k.jacobian(q) == jacobian(q, G)
    assert k.force_rotation(q) == wrench_transform(q, G)


def test_bad_geometry():
    with pytest.raises(ValueError, match="tool_length"):
        Arm3Geometry(tool_length=-1.0)
    with pytest.raises(ValueError):
        inverse_kinematics(0.05, 0.0, 0.0, Arm3Geometry(tool_length=0.0))
