"""The controller's whole configuration, and the registry that composes stages onto the law.

One frozen tree (``ControllerParams``), built from a preset's YAML (``preset_files/*.yaml``)
merged with an experiment's ``controller:`` overrides.  Each value is validated where it is
defined; the servo rate is the experiment's (``Experiment.controller_params`` fills ``rate_hz``),
the controller's picture of the rig is ``model`` (params.RigModel), and ``stages`` is the ordered
mapping name -> stage parameters that a preset composes on top of the law (``paper``: none).
A new stage kind: its class in stages.py (or a module of its own: stages_adaptive.py) and a line in
``STAGE_KINDS``.
"""
from __future__ import annotations

import math
from dataclasses import dataclass, field
from typing import Any, Mapping

from hybrid_hil.drivers.arm import ArmGeometry
from hybrid_hil.drivers.config import ConfigError, build
from hybrid_hil.hil.control.observer import ContactObserver
from hybrid_hil.hil.control.params import (ConstraintFrame, ForceGains, PositionGains, RigModel, check_pos,
                                           check_vec)
from hybrid_hil.hil.control.stages import (AntiWindup, Damping, ForceFilter, FrictionFF, GainSet, Governor, Hold,
                                           InertiaFF, Prefilter, Stage, StageParams, VelocityFilter, Washout)
from hybrid_hil.hil.control.stages_adaptive import AdaptiveDamping, ContactStiffness
from hybrid_hil.hil.control.stages_motion import MotionGains


@dataclass(frozen=True)
class ControllerParams:
    """Everything the hybrid controller needs; one frozen tree (``presets()`` gives the shipped ones)."""

    rate_hz: float = 60.0
    """The servo rate, Hz: the experiment's (``Experiment.controller_params`` sets it; a preset's
    value is only the rate it was written for, used where no experiment says)."""
    selection: tuple[int, ...] = (1, 0)
    """S of eq (13): 1 = force-controlled task DOF, 0 = position-controlled."""
    frame: ConstraintFrame = field(default_factory=ConstraintFrame)
    geometry: ArmGeometry = field(default_factory=ArmGeometry)
    """The controller's model of the arm's kinematics (may differ from the simulator's truth)."""
    position: PositionGains = field(default_factory=PositionGains)
    force: ForceGains = field(default_factory=ForceGains)
    tau_limit: tuple[float, ...] = (100.0, 200.0)
    """Actuator limits, N*m and N (not in the paper; well inside the bus's +/-524)."""
    cond_max: float = 100.0
    """Largest condition number (Frobenius) of J_C accepted; beyond it: Fault.SINGULAR."""
    model: RigModel = field(default_factory=RigModel)
    """The controller's model of the rig (stages read it; the law does not)."""
    stages: dict[str, Any] = field(default_factory=dict)
    """name -> stage parameters, in order (hil/control/stages.py; ``kind`` defaults to the name).
    Built into each stage's parameter class here; a stage with ``enabled: false`` is kept here
    (its parameters stay visible) but not built; a null entry is dropped."""

    def __post_init__(self) -> None:
        n = len(self.selection)
        if not 1 <= n <= 6:
            raise ValueError(f"selection: needs 1 to 6 task DOFs, got {n}")
        if any(isinstance(s, bool) or s not in (0, 1) for s in self.selection):
            raise ValueError(f"selection: entries must be 0 or 1, got {self.selection!r}")
        check_pos(self, "rate_hz")
        if len(self.frame.origin) != n:
            raise ValueError(f"frame: origin needs {n} values (one per task DOF), got {len(self.frame.origin)}")
        for name, v in (("position.kp", self.position.kp), ("force.kp", self.force.kp),
                        ("tau_limit", self.tau_limit)):
            if len(v) != n:
                raise ValueError(f"{name}: needs {n} values (one per DOF), got {len(v)}")
        check_vec("tau_limit", self.tau_limit, positive=True)
        if not (math.isfinite(self.cond_max) and self.cond_max > 1.0):
            raise ValueError(f"cond_max: must be finite and > 1, got {self.cond_max!r}")
        if not isinstance(self.stages, Mapping):
            raise ValueError(f"stages: expected a mapping name -> stage parameters, got {type(self.stages).__name__}")
        built = {}
        for name, spec in self.stages.items():
            sp = build_stage_params(str(name), spec, n, self.model)
            if sp is not None:
                built[str(name)] = sp
        object.__setattr__(self, "stages", built)

    @property
    def n(self) -> int:
        return len(self.selection)


STAGE_KINDS: dict[str, type[Stage]] = {
    "force_filter": ForceFilter, "velocity_filter": VelocityFilter, "gain_set": GainSet, "governor": Governor,
    "hold": Hold, "damping": Damping, "washout": Washout, "inertia_ff": InertiaFF, "friction_ff": FrictionFF,
    "anti_windup": AntiWindup, "prefilter": Prefilter, "observer": ContactObserver,
    "stiffness": ContactStiffness, "damping_adaptive": AdaptiveDamping, "motion_gains": MotionGains}
"""kind -> stage class: every stage a preset can name."""


def stage_kinds() -> dict[str, type[Stage]]:
    """kind -> stage class."""
    return dict(STAGE_KINDS)


def build_stage_params(name: str, spec: Any, n: int, model) -> StageParams | None:
    """One preset entry (a mapping, or built params) as its stage's parameters; None (YAML null): left out."""
    if spec is None:
        return None
    kinds = STAGE_KINDS
    if isinstance(spec, StageParams):
        sp = spec
    else:
        if not isinstance(spec, Mapping):
            raise ValueError(f"stages.{name}: expected a mapping of stage parameters, got {type(spec).__name__}")
        kind = spec.get("kind", name)
        if kind not in kinds:
            raise ValueError(f"stages.{name}.kind: {kind!r} is not one of {', '.join(map(repr, kinds))}")
        try:
            sp = build(kinds[kind].Params, {**spec, "kind": kind}, f"stages.{name}")
        except ConfigError as exc:
            raise ValueError(str(exc)) from None
    if sp.kind not in kinds or not isinstance(sp, kinds[sp.kind].Params):
        raise ValueError(f"stages.{name}.kind: {sp.kind!r} does not match its parameters")
    try:
        sp.check(n, model)
    except ValueError as exc:
        raise ValueError(f"stages.{name}.{exc}") from None
    return sp


def make_stages(params: ControllerParams, rate_hz: float) -> dict[str, Stage]:
    """The preset's stages that act at this servo rate, in order."""
    kinds = STAGE_KINDS
    out = {}
    for name, sp in params.stages.items():
        cls = kinds[sp.kind]
        if sp.active_at(rate_hz) and cls.acts_at(sp, rate_hz):
            out[name] = cls(name, sp, params, rate_hz)
    return out
