"""The parts of the controller's configuration that the law and the stages share: {C}, the gains
of eqs (15a, 15b), the controller's model of the rig (``RigModel``: one named place, no stage
carries a rig constant of its own), and the checks.  The whole tree: configuration.py.
"""
from __future__ import annotations

import math
from dataclasses import dataclass

def check_vec(name: str, v: tuple, n: int | None = None, nonneg: bool = False, positive: bool = False) -> None:
    """A tuple of finite numbers (of length n, >= 0, > 0 when asked); ValueError naming ``name``."""
    if not isinstance(v, tuple):
        raise ValueError(f"{name}: must be a tuple of numbers, got {type(v).__name__}")
    if n is not None and len(v) != n:
        raise ValueError(f"{name}: needs {n} values, got {len(v)}")
    for x in v:
        if isinstance(x, bool) or not isinstance(x, (int, float)) or not math.isfinite(x):
            raise ValueError(f"{name}: values must be finite numbers, got {v!r}")
        if nonneg and x < 0.0:
            raise ValueError(f"{name}: values must be >= 0, got {v!r}")
        if positive and x <= 0.0:
            raise ValueError(f"{name}: values must be > 0, got {v!r}")


def check_pos(obj: Any, *names: str, zero_ok: bool = False) -> None:
    """Each named float field finite and > 0 (>= 0 with zero_ok)."""
    for name in names:
        v = getattr(obj, name)
        if isinstance(v, bool) or not isinstance(v, (int, float)) or not math.isfinite(v) \
                or v < 0.0 or (v == 0.0 and not zero_ok):
            raise ValueError(f"{name}: must be finite and {'>=' if zero_ok else '>'} 0, got {v!r}")


@dataclass(frozen=True)
class ConstraintFrame:
    """{C} relative to {B}: origin (in {B}) and angle of the C-X axis from B-X (planar)."""

    origin: tuple[float, ...] = (0.0, -0.30)
    """m, in {B} (the experiments: (0, -0.30))."""
    angle: float = 0.0
    """rad; rotates the first two task axes (the plane); further DOFs keep {B}'s axes."""

    def __post_init__(self) -> None:
        check_vec("origin", self.origin)
        if not self.origin:
            raise ValueError("origin: needs at least one value")
        if not math.isfinite(self.angle):
            raise ValueError(f"angle: must be finite, got {self.angle!r}")

    def r_cb(self) -> list[list[float]]:
        """R_CB: rotates a {B} vector into {C} (N x N, plain lists)."""
        n = len(self.origin)
        r = [[1.0 if i == j else 0.0 for j in range(n)] for i in range(n)]
        if n >= 2:
            c, s = math.cos(self.angle), math.sin(self.angle)
            r[0][0], r[0][1], r[1][0], r[1][1] = c, s, -s, c
        return r


@dataclass(frozen=True)
class PositionGains:
    """Eq (15a), joint space, one value per joint (Appendix A units: N*m/rad, N/m ...)."""

    kp: tuple[float, ...] = (460.0, 1650.0)
    ki: tuple[float, ...] = (1.3, 1200.0)
    kd: tuple[float, ...] = (30.0, 250.0)

    def __post_init__(self) -> None:
        for name in ("kp", "ki", "kd"):
            check_vec(name, getattr(self, name), nonneg=True)
        if not (len(self.kp) == len(self.ki) == len(self.kd)):
            raise ValueError(f"ki: kp, ki, kd need the same length, got {len(self.kp)}, {len(self.ki)}, {len(self.kd)}")


@dataclass(frozen=True)
class ForceGains:
    """Eq (15b), joint space, one value per joint."""

    kp: tuple[float, ...] = (0.4, 0.3)
    ki: tuple[float, ...] = (240.0, 220.0)
    """1/s."""
    tau_max: tuple[float, ...] = (0.004, 0.1)
    """The limiter of tau'_e (15b), N*m and N."""

    def __post_init__(self) -> None:
        for name in ("kp", "ki", "tau_max"):
            check_vec(name, getattr(self, name), nonneg=True)
        if not (len(self.kp) == len(self.ki) == len(self.tau_max)):
            raise ValueError(f"tau_max: kp, ki, tau_max need the same length, got "
                             f"{len(self.kp)}, {len(self.ki)}, {len(self.tau_max)}")


@dataclass(frozen=True)
class RigModel:
    """The controller's model of the rig: the ONE place a stage takes a rig constant from.

    Defaults: Appendix A (the printed rig; tests/hil/test_control_params.py checks them against
    the simulator's PlantParams defaults).  The controller cannot know the truth of a given run
    (``--set sim.plant.Kr=3e6`` changes the rig, not this model); a stage that needs the real
    value estimates it (the ``stiffness`` stage: the contact stiffness along S, online).
    """

    wrist_stiffness: float = 8e5
    """Kw, N/m."""
    surface_stiffness: float = 9e5
    """Kr, N/m (the printed surface)."""
    hand_mass: float = 0.58
    """M3, kg."""
    arm_mass: float = 6.5
    """The arm's inertia along a force DOF of {C}, kg (the 2-DOF arm in the experiments' workspace: 6 to 7 kg)."""
    joint_inertia: tuple[float, ...] = (3.5, 7.26)
    """Diagonal joint-inertia model, N*m*s^2/rad and kg (joint 2: M2 + M3, the hand rides along)."""
    I1_coeffs: tuple[float, ...] = (3.98, -5.25, 6.47)
    """Eq (5): I1(q2) = c0 + c1 q2 + c2 q2^2, the whole joint-1 inertia (hand included), kg*m^2
    (2-DOF arm only; () for other arms)."""
    friction: tuple[float, ...] = (5.0, 3.5)
    """Coulomb friction per joint, N*m and N (eq 11's tau_c)."""
    static_friction: tuple[float, ...] = (5.75, 4.6)
    """Breakaway friction per joint, N*m and N (eq 11's tau_s)."""

    def __post_init__(self) -> None:
        check_pos(self, "wrist_stiffness", "surface_stiffness", "hand_mass", "arm_mass")
        check_vec("joint_inertia", self.joint_inertia, positive=True)
        check_vec("friction", self.friction, nonneg=True)
        check_vec("I1_coeffs", self.I1_coeffs)
        if self.I1_coeffs and len(self.I1_coeffs) != 3:
            raise ValueError(f"I1_coeffs: needs 3 values (c0, c1, c2) or none, got {len(self.I1_coeffs)}")
        check_vec("static_friction", self.static_friction, nonneg=True)

    @property
    def contact_stiffness(self) -> float:
        """The wrist and surface springs in series, Kw Kr / (Kw + Kr), N/m."""
        kw, kr = self.wrist_stiffness, self.surface_stiffness
        return kw * kr / (kw + kr)
