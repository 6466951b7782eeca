"""The 3-joint plant with the peg (sim_node/plant3.py): placement, rest, static balance through J^T."""
import math

import pytest

from hybrid_hil.drivers.arm3 import Arm3Kinematics, jacobian
from hybrid_hil.sim_node.peg import PegHoleParams
from hybrid_hil.sim_node.plant3 import Arm3Friction, Arm3Plant, Arm3PlantParams

# the hole far to the side: the peg's end face lands on the flat face of the block
FACE = PegHoleParams(block_x=0.80, block_y=0.10, damping=600.0)


def test_reset_places_the_tip():
    p = Arm3Plant(Arm3PlantParams(peg=FACE))
    p.reset_tip(0.79, -0.153, 0.01)
    o = p.outputs()
    assert o.tip == pytest.approx((0.79, -0.153, 0.01), abs=1e-12)
    assert o.wrench_H == pytest.approx((0.0, 0.0, 0.0), abs=1e-9)
    assert o.contacts == 0


def test_stays_at_rest_without_torque():
    p = Arm3Plant(Arm3PlantParams(peg=FACE))
    p.reset_tip(0.79, -0.153, 0.0)
    p.advance((0.0, 0.0, 0.0), 0.05)
    o = p.outputs()
    assert o.tip == pytest.approx((0.79, -0.153, 0.0), abs=1e-12)


def test_static_push_on_the_face_balances_through_the_jacobian():
    """Joint forces tau = J^T (F, 0, 0) hold the peg on the face: after settling the sensed
    wrench, moved to the tip by the controller's own transform, is (F, 0, 0), and the face
    pushes back with F (both corners, equal depth k pen = F / 2)."""
    fr = Arm3Friction(tau_c=(0.0, 0.0, 0.0), tau_s=(0.0, 0.0, 0.0), viscous=(300.0, 300.0, 3.0))
    params = Arm3PlantParams(peg=FACE, friction=fr)
    p = Arm3Plant(params)
    p.reset_tip(0.80 - 2e-6, -0.153, 0.0)
    kin = Arm3Kinematics(params.geometry)
    force = 5.0
    for _ in range(400):
        q = p.outputs().q
        j = jacobian(q, params.geometry)
        tau = tuple(j[0][i] * force for i in range(3))
        p.advance(tau, 1e-3)
    o = p.outputs()
    t = kin.force_rotation(o.q)
    w = [sum(t[i][k] * o.wrench_H[k] for k in range(3)) for i in range(3)]
    assert w[0] == pytest.approx(force, abs=0.02)
    assert abs(w[1]) < 0.02 and abs(w[2]) < 2e-3
    assert o.contact_wrench[0] == pytest.approx(-force, abs=0.02)
    assert o.contacts == 2
    # the two corners share F; what moment is left (|M| < 2e-3 N m) splits it by M / r
    r = FACE.radius
    assert force / 2 / FACE.stiffness <= o.max_pen <= (force / 2 + abs(w[2]) / r) / FACE.stiffness * 1.01


def test_bad_params():
    with pytest.raises(ValueError, match="I3"):
        Arm3PlantParams(I3=0.0)
    with pytest.raises(ValueError, match="tau_s"):
        Arm3Friction(tau_c=(1.0, 1.0, 1.0), tau_s=(0.5, 1.0, 1.0))
    with pytest.raises(ValueError, match="tau"):
        p = Arm3Plant()
        p.reset_tip(0.79, -0.153, 0.0)
        p.advance((math.nan, 0.0, 0.0), 1e-3)
