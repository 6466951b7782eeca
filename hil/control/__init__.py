"""The hybrid controller: the paper's law (law.py, eqs 12-16) plus composable stages (stages.py).

A preset (``preset_files/*.yaml``, shipped as package data) is the law's gains plus an ordered mapping
of stages with their parameters; ``paper`` is the law with no stages.  ``presets()`` loads them,
``make_controller`` builds one.  Design notes and measurements: docs/controller.md.
"""
from __future__ import annotations

from dataclasses import replace
from functools import lru_cache
from importlib import resources

from hybrid_hil.hil.control.law import ControlOutput, Cycle, Fault, HybridController, Kinematics, PlanarArm
from hybrid_hil.hil.control.configuration import ControllerParams, stage_kinds
from hybrid_hil.hil.control.params import ConstraintFrame, ForceGains, PositionGains, RigModel
from hybrid_hil.hil.control.stages import Stage, StageParams

PRESETS_PACKAGE = "hybrid_hil.hil.control.preset_files"


@lru_cache(maxsize=None)
def _load_presets() -> tuple[tuple[str, ControllerParams, str], ...]:
    from hybrid_hil.drivers.config import ConfigError, build, parse_yaml
    out = []
    for entry in sorted(resources.files(PRESETS_PACKAGE).iterdir(), key=lambda e: e.name):
        if not entry.name.endswith(".yaml"):
            continue
        data = parse_yaml(entry.read_text(), entry.name)
        desc = str(data.pop("description", ""))
        try:
            params = build(ControllerParams, data)
        except ConfigError as exc:
            raise ConfigError(f"{entry.name}: {exc}") from None
        out.append((entry.name[:-5], params, desc))
    return tuple(out)


def presets() -> dict[str, ControllerParams]:
    """The shipped controller presets by name (``paper``, ``default``)."""
    return {name: replace(p, stages=dict(p.stages)) for name, p, _ in _load_presets()}


def preset_descriptions() -> dict[str, str]:
    return {name: d for name, _, d in _load_presets()}


def make_controller(preset: str | ControllerParams = "default", rate_hz: float | None = None,
                    kinematics: Kinematics | None = None) -> HybridController:
    """A controller from a preset name (or params), at the preset's rate unless rate_hz is given."""
    if isinstance(preset, str):
        table = presets()
        if preset not in table:
            raise ValueError(f"preset: {preset!r} is not one of {', '.join(map(repr, table))}")
        preset = table[preset]
    return HybridController(preset, rate_hz=rate_hz, kinematics=kinematics)


__all__ = ["Fault", "ConstraintFrame", "PositionGains", "ForceGains", "RigModel", "ControllerParams", "Kinematics",
           "PlanarArm", "ControlOutput", "Cycle", "HybridController", "Stage", "StageParams", "stage_kinds",
           "presets", "preset_descriptions", "make_controller", "replace"]
