"""The experiment file: bus, rate, controller preset and gains, S, {C}, trajectories, limits, rig.

One YAML file describes a run.  Its typed defaults are the dataclasses
below and the models' own parameter classes; ``load_experiment`` reads a
shipped name (``hil run --list``) or a path, applies ``--set`` overrides,
validates everything and returns a frozen ``Experiment``.  Errors name the
file and the key path: ``fig9.yaml: sim.plant.Kr: must be finite and >= 0``.
"""
from __future__ import annotations

import dataclasses
import json
import math
import re
from dataclasses import dataclass, field
from importlib import resources
from pathlib import Path
from typing import Annotated, Any, Literal

from hybrid_hil.drivers.cia402 import Cia402Config, max_rate_hz as cia402_max_rate_hz
from hybrid_hil.drivers.contract import load_contract
from hybrid_hil.drivers.config import (NON_NEGATIVE, POSITIVE, ConfigError, Range, apply_override, build,
                                       check_fields, parse_yaml, read_text, to_plain)
from hybrid_hil.hil.controller import ConstraintFrame, ControllerParams, presets
from hybrid_hil.hil.trajectory import TaskTrajectory
from hybrid_hil.sim_node.config import SimConfig

EXPERIMENTS_PACKAGE = "hybrid_hil.hil"
EXPERIMENTS_DIR = "experiments"
DEFAULT_EXPERIMENT = "fig9"
BUS_LOAD_LIMIT = 0.70
MAX_DURATION_S = 1e7
"""s (~116 days): the longest run or settle a file may ask for (cycle counts stay exact integers)."""
SAFE_NAME = re.compile(r"[A-Za-z0-9][A-Za-z0-9._-]{0,99}")
"""An experiment's name is a file stem of the recording: no path separators, no leading dot."""
CONTROLLER_OWN_KEYS = ("selection", "frame", "rate_hz")
"""Set by the experiment's own keys; in ``controller:`` they could not take effect."""


@dataclass(frozen=True)
class BusSection:
    """python-can's arguments; anything left out comes from python-can's config file / environment."""

    interface: str | None = None
    channel: str | None = None
    bitrate: Annotated[int | None, Range(gt=0)] = None
    fd: bool = False
    options: dict[str, Any] = field(default_factory=dict)


@dataclass(frozen=True)
class Limits:
    """The safety monitors' thresholds.  Any one tripping is a safe stop."""

    sensor_timeout_ms: Annotated[float, POSITIVE] = 20.0
    """No complete sensor sample for this long -> safe stop."""
    e2e_errors_max: Annotated[int, NON_NEGATIVE] = 20
    """Rejected sensor frames (corrupt, wrong length, wrong sequence) within e2e_window_s -> safe stop."""
    e2e_window_s: Annotated[float, POSITIVE] = 1.0
    force_max: Annotated[float, POSITIVE] = 60.0
    """N: |^C F| above this -> safe stop."""
    workspace_x: Annotated[tuple[float, float], Range(n=2)] = (0.0, 1.5)
    """m, hand C-X must stay inside."""
    workspace_y: Annotated[tuple[float, float], Range(n=2)] = (-0.2, 0.8)
    joint_q1: Annotated[tuple[float, float], Range(n=2)] = (-2.0, 2.0)
    joint_q2: Annotated[tuple[float, float], Range(n=2)] = (0.25, 1.4)
    frame_wait_fraction: Annotated[float, Range(ge=0.05, le=0.95)] = 0.8
    """Wall clock: wait for this tick's frames until this fraction of the period."""
    status_timeout_ms: Annotated[float, POSITIVE] = 200.0
    """No device heartbeat for this long -> safe stop (the device is gone)."""
    stuck_gauge_ms: Annotated[float, POSITIVE] = 50.0
    """A gauge unchanged this long (and >= 20 samples) while the others move -> sensor fault, safe stop."""
    start_tolerance_m: Annotated[float, POSITIVE] = 0.001
    """m: at the first enabled cycle the hand's measured ^C X along each position-controlled DOF must be
    this close to the trajectory's start, else safe stop before the first torque (a device started
    elsewhere would get the position servo's full torque towards the start; on the embedded rig fig7
    started 2 mm off in C-Y overshoots 99 %, 3 mm off ends in a 106 N safe stop)."""
    plausibility_force_N: Annotated[float, POSITIVE] = 5.0
    """Calibrated planar force vs the wrist design's from the same counts: disagreeing by more than this
    plus half the larger -> sensor fault, safe stop (a calibration that cannot be right)."""

    def __post_init__(self) -> None:
        check_fields(self)
        for name in ("workspace_x", "workspace_y", "joint_q1", "joint_q2"):
            lo, hi = getattr(self, name)
            if not lo < hi:
                raise ValueError(f"{name}: lower bound {lo} is not below upper bound {hi}")


@dataclass(frozen=True)
class Experiment:
    """One run.  Times in `trajectory` and in `sim.surface` are experiment time: 0 at the end of the settle."""

    name: str = "custom"
    description: str = ""
    rate_hz: Annotated[float, Range(ge=10.0, le=5000.0)] = 1000.0
    duration_s: Annotated[float, Range(gt=0.0, le=MAX_DURATION_S)] = 3.0
    """s; at least one control period."""
    settle_s: Annotated[float, Range(ge=0.0, le=MAX_DURATION_S)] = 0.5
    """The t = 0 setpoints are held this long before the trajectories start."""
    clock: Literal["lockstep", "wall"] = "lockstep"
    """The embedded rig's clock (an external device always runs on its own)."""
    preset: Literal["paper", "default"] = "default"
    controller: dict[str, Any] = field(default_factory=dict)
    """Overrides of the preset's ControllerParams (e.g. force: {ki: [200, 200]})."""
    selection: tuple[int, ...] = (1, 0)
    """S (eq 13): 1 = force-controlled task DOF."""
    frame: ConstraintFrame = field(default_factory=ConstraintFrame)
    """{C} relative to the base frame."""
    trajectory: TaskTrajectory = field(default_factory=TaskTrajectory)
    limits: Limits = field(default_factory=Limits)
    bus: BusSection = field(default_factory=BusSection)
    calibration: str = ""
    """Wrist calibration YAML; empty: the wrist's nominal calibration."""
    tare_at_start: bool | None = None
    """Zero the wrist against the unloaded hand (at rest, just touching: no force) before the run.
    None: on the embedded rig yes, on an external device no (``tare_enabled``)."""
    tare_samples: Annotated[int, Range(ge=1)] = 200
    """Gauge samples the tare averages (its noise: ~0.17 N / sqrt(200) = 0.012 N per axis)."""
    sim: SimConfig = field(default_factory=SimConfig)
    device: Literal["hybrid_hil", "cia402"] = "hybrid_hil"
    """The device profile the drivers speak: this project's DBC contract, or standard CANopen
    (CiA 402 drives in cyclic synchronous torque, a CiA 401 wrist node; the ``cia402`` section)."""
    cia402: Cia402Config = field(default_factory=Cia402Config)

    def __post_init__(self) -> None:
        check_fields(self)
        if not SAFE_NAME.fullmatch(self.name) or ".." in self.name:
            raise ValueError(f"name: {self.name[:40]!r} is not a safe file name (letters, digits, '.', '_', '-'; "
                             f"it names the recording under runs/)")
        for key in CONTROLLER_OWN_KEYS:
            if key in self.controller:
                raise ValueError(f"controller.{key}: set by the experiment's top-level {key}; give it there")
        fd = bool(self.bus.fd)
        if fd and self.device == "cia402":     # (its cycle and budget below are classic CAN: FD would be ignored)
            raise ValueError("bus.fd: the CiA 402 profile's cycle is classic CAN PDOs (drivers/cia402.py); "
                             "the CAN FD cycle is the hybrid_hil device's")
        if self.device == "cia402":
            top = cia402_max_rate_hz(self.cia402, 1_000_000, BUS_LOAD_LIMIT)
            framing = "with CiA 402 framing "
        else:
            top = load_contract().max_rate_hz(1_000_000, BUS_LOAD_LIMIT, fd=fd)
            framing = ""
        if self.rate_hz > top:
            raise ValueError(f"rate_hz: {self.rate_hz:g} Hz needs more than {BUS_LOAD_LIMIT:.0%} of a 1 Mbit/s "
                             f"{'CAN FD bus (5 Mbit/s data phase) ' if fd and not framing else 'classic CAN bus '}"
                             f"{framing}(at most {math.floor(top)} Hz)" + ("; on CAN FD (--fd) more" if not fd and not framing else ""))
        if self.device == "cia402" and len(self.cia402.drives) != len(self.selection):
            raise ValueError(f"cia402.drives: one drive per joint ({len(self.selection)}), "
                             f"got {len(self.cia402.drives)}")
        if self.duration_s * self.rate_hz < 1.0:
            raise ValueError(f"duration_s: {self.duration_s:g} s is shorter than one control period "
                             f"(1/{self.rate_hz:g} Hz)")
        if not 1 <= len(self.selection) <= 6 or any(isinstance(s, bool) or s not in (0, 1) for s in self.selection):
            raise ValueError(f"selection: entries must be 0 or 1 (one per task DOF, 1 to 6), got {list(self.selection)}")
        if len(self.trajectory.position) != len(self.selection):
            raise ValueError(f"trajectory: needs {len(self.selection)} position and force trajectories "
                             f"(one per task DOF), got {len(self.trajectory.position)}")
        self._check_start_pose()

    def _check_start_pose(self) -> None:
        """The rig must be able to put the hand where the run starts: refuse it here, not mid-build."""
        from hybrid_hil.sim_node.plant import ArmPlant
        sim = self.sim_config()
        where = f"the hand's start pose (touching the surface at C-Y = {sim.start.c_y:.4g} m in this {{C}})"
        plant = ArmPlant(sim.plant, sim.surface)
        try:
            plant.place_touching(sim.start.c_y, sim.start.frame_origin, sim.start.preload)
        except ValueError as exc:
            raise ValueError(f"frame.origin: {where} is not reachable: {str(exc).splitlines()[0]}") from None
        # the encoders must be able to report it: the joint frame's fields have a range
        state = plant.state
        signals = {s.name: s for s in load_contract()["JointEncoders"].signals}
        for q, sig in ((state.q1, signals["Q1"]), (state.q2, signals["Q2"])):
            if not sig.minimum <= q <= sig.maximum:
                raise ValueError(f"sim.surface.offset: {where} puts joint {sig.name} at {q:.6g} {sig.unit}, outside "
                                 f"the encoder frame's range [{sig.minimum:g}, {sig.maximum:g}] {sig.unit}")

    def controller_params(self) -> ControllerParams:
        """The preset with this experiment's overrides, S and {C}: the controller's whole configuration."""
        base = to_plain(presets()[self.preset])
        merged = _deep_merge(base, self.controller)
        merged["selection"] = list(self.selection)
        merged["frame"] = to_plain(self.frame)
        merged["rate_hz"] = self.rate_hz
        return build(ControllerParams, merged, "controller")

    def tare_enabled(self, external: bool = False) -> bool:
        """Whether the run tares the wrist first: ``tare_at_start``, or by default on the embedded rig."""
        return (not external) if self.tare_at_start is None else bool(self.tare_at_start)

    def plant_time_offset(self, external: bool = False) -> float:
        """Plant time at experiment time 0, s: the tare's ticks (the rig's plant runs through them),
        then the settle.  ``external``: the node is a device of its own (``hil sim``)."""
        tare = self.tare_samples / self.rate_hz if self.tare_enabled(external) else 0.0
        return tare + self.settle_s

    def sim_config(self, external: bool = False) -> SimConfig:
        """The rig's config in plant time (experiment time + tare + settle), started where the run starts.

        ``external``: for a node run as its own device (``hil sim``), where the tare is off by default.
        """
        sim = self.sim
        surface = sim.surface.delayed(self.plant_time_offset(external))
        c_y = sim.start.c_y
        if c_y is None:
            c_y = self.trajectory.position[1].value_at(0.0) if len(self.selection) > 1 else 0.30
        start = dataclasses.replace(sim.start, c_y=c_y, frame_origin=tuple(self.frame.origin[:2]))
        node = dataclasses.replace(sim.node, rate_hz=self.rate_hz, clock=self.clock)
        return dataclasses.replace(sim, surface=surface, start=start, node=node)


def _deep_merge(base: dict, over: dict) -> dict:
    out = dict(base)
    for k, v in over.items():
        out[k] = _deep_merge(out[k], v) if isinstance(v, dict) and isinstance(out.get(k), dict) else v
    return out


def shipped_experiments() -> dict[str, str]:
    """name -> one-line description of every experiment shipped with the package."""
    out = {}
    folder = resources.files(EXPERIMENTS_PACKAGE).joinpath(EXPERIMENTS_DIR)
    for entry in sorted(folder.iterdir(), key=lambda e: e.name):
        if entry.name.endswith(".yaml"):
            data = parse_yaml(entry.read_text(), entry.name)
            out[entry.name[:-5]] = str(data.get("description", "")).strip().splitlines()[0] if data.get("description") else ""
    return out


def experiment_text(name_or_path: str) -> tuple[str, str]:
    """(YAML text, source name) of a shipped experiment or a file."""
    folder = resources.files(EXPERIMENTS_PACKAGE).joinpath(EXPERIMENTS_DIR)
    shipped = folder.joinpath(f"{name_or_path}.yaml")
    if "/" not in name_or_path and not name_or_path.endswith((".yaml", ".yml")) and shipped.is_file():
        return shipped.read_text(), f"{name_or_path}.yaml"
    path = Path(name_or_path)
    if not path.is_file():
        known = ", ".join(shipped_experiments())
        raise ConfigError(f"{name_or_path}: no such experiment file or shipped experiment (shipped: {known})")
    return read_text(path, ConfigError, name_or_path), path.name


def overrides_to_metadata(overrides) -> str:
    """The ``--set`` overrides as a recording's metadata value (str): a JSON list, so values with
    spaces (a YAML list or map) come back whole."""
    return json.dumps([str(o) for o in overrides])


def overrides_from_metadata(text: str) -> list[str]:
    """The overrides recorded by ``overrides_to_metadata`` (older recordings: space-joined)."""
    text = (text or "").strip()
    if text.startswith("["):
        try:
            value = json.loads(text)
        except ValueError:
            raise ConfigError(f"overrides: the recorded list is not valid JSON: {text[:60]!r}") from None
        if not isinstance(value, list) or not all(isinstance(v, str) for v in value):
            raise ConfigError(f"overrides: expected a JSON list of strings, got {text[:60]!r}")
        return value
    return [o for o in text.split(" ") if o]


def load_experiment(name_or_path: str | None = None, overrides: list[str] | tuple[str, ...] = ()) -> Experiment:
    """Load, override and validate an experiment; ConfigError names the file and key path on failure."""
    text, source = experiment_text(name_or_path or DEFAULT_EXPERIMENT)
    return experiment_from_text(text, source, overrides)


def check_torque_range(tau_limit, frame: str = "ActuatorCommand") -> None:
    """The controller's ``tau_limit`` within what the command frame's torque signals carry (the DBC's
    ranges): a clipped torque beyond them could never be sent (the loop would safe-stop on the first)."""
    sigs = [s for s in load_contract()[frame].signals if s.name.startswith("Tau")]
    for i, (lim, sig) in enumerate(zip(tau_limit, sigs)):
        top = min(-sig.minimum, sig.maximum)
        if lim > top:
            raise ConfigError(f"controller.tau_limit[{i}]: {lim:g} {sig.unit} is beyond what {frame}.{sig.name} "
                              f"carries (|{sig.name}| <= {top:g} {sig.unit})")


def experiment_from_text(text: str, source: str = "experiment", overrides=()) -> Experiment:
    data = parse_yaml(text, source)
    for assignment in overrides:
        apply_override(data, assignment)
    # a file's stem names the run unless the file says otherwise (made safe: it names the recording)
    data.setdefault("name", re.sub(r"[^A-Za-z0-9._-]", "_", source.rsplit(".", 1)[0]).lstrip(".") or "custom")
    try:
        exp = build(Experiment, data)
        params = exp.controller_params()   # validate the merged controller config now, not mid-run
        if exp.device != "cia402":       # (a CiA 402 drive's torque units: its own codec refuses in the cycle)
            check_torque_range(params.tau_limit)
    except ConfigError as exc:
        raise ConfigError(f"{source}: {exc}") from None
    return exp
