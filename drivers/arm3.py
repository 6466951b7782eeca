"""The 3-joint planar arm of the peg-in-hole task (Fig 11): the one place its kinematics live.

Raibert & Craig (1981), Fig 11: "joint[s] of the manipulator [were] controlled to give
3 degree-of-freedom planar motion (X, Y, theta)".  The chain is the 2-DOF arm of
drivers/arm.py (joint 1 revolute q1, joint 2 prismatic q2, link offset l: the wrist
point W = Lambda_2(q), eq 10) with a third revolute joint q3, the Scheinman arm's wrist
rotation about the plane's normal, carrying the force-sensing wrist and the hand.

Frames.  {B} the base.  The flange (the sensor's inner ring) has its origin at W and
angle phi = q1 + q3 from B-X: at q3 = 0 the hand points along the prismatic axis.  The
sensor frame {H} is the flange frame (the sensor turns with joint 3).  The peg is held
along H-x with its tip at ``tool_length`` (L) from W: the TASK POINT is the tip,

    Lambda(q) = [ W_x + L cos phi,  W_y + L sin phi,  phi ]                     (eq 3a)

J = d Lambda / d q (3 x 3, rows X, Y, theta; columns q1, q2, q3):

    J = [ dW_x/dq1 - L sin phi,   cos q1,   -L sin phi ]
        [ dW_y/dq1 + L cos phi,   sin q1,    L cos phi ]
        [ 1,                      0,         1         ]

The wrench transform ^B_H T of eq (3b) (the paper's [R 0; V x R  R] reduced to the
plane): the sensor measures the force the wrist applies to the hand, (Fx, Fy) in {H},
and the moment Mz about W.  Referred to the task point (the tip, V = W - tip = -L u,
u = (cos phi, sin phi)):

    ^B F = R(phi) ^H F,    M_tip = Mz + (-L u) x ^B F = Mz - L ^H F_y

so T = [[c, -s, 0], [s, c, 0], [0, -L, 1]] (c, s of phi).  With that pairing
tau = J^T (^B F, M_tip) is the joint torque that produces the wrench statically
(virtual work), which is what eq (14b) needs.
"""
from __future__ import annotations

import math
from dataclasses import dataclass

from hybrid_hil.drivers.arm import hand_position


@dataclass(frozen=True)
class Arm3Geometry:
    """Kinematic parameters of the 3-joint planar arm."""

    link_offset: float = 0.153
    """l, Appendix A, m."""
    tool_length: float = 0.10
    """L, wrist point W to the peg's tip along H-x, m (sensor hub to fingertips ~0.06 m plus
    the peg's 0.04 m stick-out; a choice of this rig, not in the paper)."""

    def __post_init__(self) -> None:
        for name in ("link_offset", "tool_length"):
            v = getattr(self, name)
            if isinstance(v, bool) or not isinstance(v, (int, float)) or not (math.isfinite(v) and v >= 0.0):
                raise ValueError(f"{name}: must be a finite number >= 0, got {v!r}")


def flange_pose(q, link_offset: float) -> tuple[float, float, float]:
    """(W_x, W_y, phi): the wrist point (eq 10) and the flange angle phi = q1 + q3."""
    wx, wy = hand_position(q[0], q[1], link_offset)
    return (wx, wy, q[0] + q[2])


def flange_jacobian(q, link_offset: float) -> list[list[float]]:
    """d (W_x, W_y, phi) / d q: eq (12)'s J bordered by the wrist joint (plain lists)."""
    c, s = math.cos(q[0]), math.sin(q[0])
    l, q2 = link_offset, q[1]
    return [[-q2 * s + l * c, c, 0.0],
            [q2 * c + l * s, s, 0.0],
            [1.0, 0.0, 1.0]]


def forward(q, geometry: Arm3Geometry) -> tuple[float, float, float]:
    """Lambda(q): (tip X, tip Y, theta) in {B} (module docstring)."""
    wx, wy, phi = flange_pose(q, geometry.link_offset)
    lt = geometry.tool_length
    return (wx + lt * math.cos(phi), wy + lt * math.sin(phi), phi)


def jacobian(q, geometry: Arm3Geometry) -> list[list[float]]:
    """J(q) = d Lambda / d q, 3 x 3 plain lists (rows X, Y, theta)."""
    jf = flange_jacobian(q, geometry.link_offset)
    phi = q[0] + q[2]
    lt = geometry.tool_length
    ls, lc = lt * math.sin(phi), lt * math.cos(phi)
    return [[jf[0][0] - ls, jf[0][1], -ls],
            [jf[1][0] + lc, jf[1][1], lc],
            [1.0, 0.0, 1.0]]


def wrench_transform(q, geometry: Arm3Geometry) -> list[list[float]]:
    """^B_H T: the sensed (Fx, Fy, Mz about W) in {H} -> (Fx, Fy in {B}, M about the tip)."""
    phi = q[0] + q[2]
    c, s = math.cos(phi), math.sin(phi)
    return [[c, -s, 0.0], [s, c, 0.0], [0.0, -geometry.tool_length, 1.0]]


def inverse_kinematics(x: float, y: float, theta: float, geometry: Arm3Geometry) -> tuple[float, float, float]:
    """Omega, eq (1): joints that put the tip at (x, y) with the peg at angle theta.

    The wrist point is W = tip - L u(theta); q1, q2 from drivers/arm.py's solution
    (q2 > 0), q3 = theta - q1.  ValueError where W is closer to the joint-1 axis than l.
    """
    from hybrid_hil.drivers.arm import inverse_kinematics as ik2
    lt = geometry.tool_length
    q1, q2 = ik2(x - lt * math.cos(theta), y - lt * math.sin(theta), geometry.link_offset)
    return (q1, q2, theta - q1)


class Arm3Kinematics:
    """The controller's kinematics protocol (hil/controller.py ``Kinematics``) for this arm, N = 3."""

    n = 3

    def __init__(self, geometry: Arm3Geometry = Arm3Geometry()) -> None:
        self.geometry = geometry

    def forward(self, q):
        return forward(q, self.geometry)

    def jacobian(self, q):
        return jacobian(q, self.geometry)

    def force_rotation(self, q):
        """Eq (3b)'s ^C_H T with {C} = {B}: includes the V x term (the moment moves to the tip)."""
        return wrench_transform(q, self.geometry)
