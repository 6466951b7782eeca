"""The arm's geometry: the one place where its kinematics live.

Both the hybrid controller (hil/controller.py) and the simulated plant
(sim_node/plant.py) use these functions, so a change of geometry cannot make
them disagree.  The controller may be handed a different ``link_offset`` than
the simulator's truth, for model-error studies.

The arm is the 2-DOF layout of Raibert & Craig (1981), Fig 3 and 5: joint 1
revolute (q1, rad), joint 2 prismatic (q2, m), link offset l.  Base frame
{B}: X, Y in the plane of motion.  The hand frame {H} turns with joint 1:
H-x along the prismatic axis (cos q1, sin q1), H-y at +90 deg to it.
"""
from __future__ import annotations

import math
from dataclasses import dataclass
from typing import Annotated

import numpy as np

from hybrid_hil.drivers.config import NON_NEGATIVE, check_fields


@dataclass(frozen=True)
class ArmGeometry:
    """Kinematic parameters of the 2-DOF arm (Appendix A: l = 0.153 m)."""

    link_offset: Annotated[float, NON_NEGATIVE] = 0.153
    """l, the offset of the hand from the prismatic axis, m."""

    def __post_init__(self) -> None:
        check_fields(self)


def hand_position(q1: float, q2: float, link_offset: float) -> tuple[float, float]:
    """Lambda(q), eqs (10) and (12): the wrist point in the base frame, m."""
    c, s = math.cos(q1), math.sin(q1)
    return (q2 * c + link_offset * s, q2 * s - link_offset * c)


def jacobian(q1: float, q2: float, link_offset: float) -> np.ndarray:
    """J(q) = d Lambda / d q, printed with eq (12).

    Rows: base X, Y; columns: q1, q2.
    """
    return np.array(jacobian_rows(q1, q2, link_offset))


def jacobian_rows(q1: float, q2: float, link_offset: float) -> list[list[float]]:
    """``jacobian`` as plain nested lists (the controller's per-cycle path: no numpy temporaries)."""
    c, s = math.cos(q1), math.sin(q1)
    return [[-q2 * s + link_offset * c, c],
            [q2 * c + link_offset * s, s]]


def planar_state(q1: float, q2: float, link_offset: float) -> tuple[float, ...]:
    """Lambda(q), J(q) and ^B_H R from one cos/sin: ``(x, y, J00, J01, J10, J11, cos q1, sin q1)``.

    The same formulas as ``hand_position``, ``jacobian_rows`` and ``hand_rotation_rows`` (the
    same floats), as scalars: the controller's per-cycle path.  ^B_H R = [[c, -s], [s, c]].
    """
    c, s = math.cos(q1), math.sin(q1)
    x = q2 * c + link_offset * s
    return (x, q2 * s - link_offset * c, -q2 * s + link_offset * c, c, x, s, c, s)


def hand_rotation(q1: float) -> np.ndarray:
    """^B_H R, the rotation from {H} to the base frame (eq 12's ^C_H R with {C} = {B})."""
    return np.array(hand_rotation_rows(q1))


def hand_rotation_rows(q1: float) -> list[list[float]]:
    """``hand_rotation`` as plain nested lists."""
    c, s = math.cos(q1), math.sin(q1)
    return [[c, -s], [s, c]]


def inverse_kinematics(x: float, y: float, link_offset: float) -> tuple[float, float]:
    """Omega, eq (1): the joint positions that put the wrist point at (x, y).

    Takes the solution with q2 > 0 (the arm extended towards the point).
    Raises ValueError where the point is closer to the joint-1 axis than l.
    """
    r2 = x * x + y * y
    q2_sq = r2 - link_offset * link_offset
    if q2_sq <= 0.0:
        raise ValueError(f"point ({x:.4g}, {y:.4g}) m is inside the link offset {link_offset} m")
    q2 = math.sqrt(q2_sq)
    # (x, y) = q2 (c, s) + l (s, -c)  =>  angle of (x, y) = q1 - atan2(l, q2)
    q1 = math.atan2(y, x) + math.atan2(link_offset, q2)
    return (q1, q2)
