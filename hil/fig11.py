"""Fig 11 offline: the peg-in-hole task with the hybrid controller at N = 3 (plant + controller, no bus).

Raibert & Craig (1981), Fig 11: a peg of 15.9 mm diameter into a hole with 0.025 mm
clearance and no chamfer, planar (X, Y, theta) motion, "using a high-level strategy
first developed by Inoue".  This module is the task file (``PegTask``, YAML in
hil/tasks/fig11.yaml), the harness that runs it (``run_task``) in the offline
harness's lockstep order (hil/offline.py), and the per-run metrics.

Per servo tick k (1 kHz):

    o       = plant.outputs()                               (sim_node/plant3.py, truth at t_k)
    q       = encoder-quantized joints (1e-5 rad, 1e-6 m, 1e-5 rad)
    ^H w    = calibration (wrist.counts(Fx, Fy, 0, 0, 0, Mz))[Fx, Fy, Mz]   (the 6-axis wrist, eq 3b)
    phase, x_d, xdot_d, f_d = strategy.step(t, ^C X, ^C F)   (hil/strategy.py)
    tau     = HybridController(S of the phase).step(q, ^H w, x_d, xdot_d, f_d)   (eqs 12-16, N = 3)
    plant.advance(tau, 1 ms)

The controller is rebuilt (and re-seeded from the measured state, ``reset``) only where S
changes; within one S its integrators carry over.  Safe stops: a phase past its timeout,
|^C F_xy| above ``limits.force_max``, a controller fault; the run then ends with zero
torque and the stop's reason names the phase.

The hole's true pose is the plant's (``sim.peg.block_*``); the controller's {C} is the
nominal hole (``frame.origin``).  The study (bench/fig11_study.py) draws the difference:
a lateral offset and a tilt of the hole against {C}, which is the peg's unknown initial
offset and tilt relative to the hole.
"""
from __future__ import annotations

import dataclasses
import math
from dataclasses import dataclass, field
from importlib import resources
from pathlib import Path
from typing import Annotated, Any

import numpy as np

from hybrid_hil.drivers.arm3 import Arm3Geometry, Arm3Kinematics
from hybrid_hil.drivers.calibration import Calibration
from hybrid_hil.drivers.contract import BusBudgetError, load_contract
from hybrid_hil.drivers.config import (NON_NEGATIVE, POSITIVE, ConfigError, Range, apply_override, build,
                                      check_fields, parse_yaml, short_repr, to_plain)
from hybrid_hil.hil.controller import ConstraintFrame, ControllerParams, HybridController
from hybrid_hil.hil.experiment import check_torque_range
from hybrid_hil.hil.strategy import Strategy, StrategyRunner
from hybrid_hil.hil.tasks import TASKS_PACKAGE, is_task, is_task_file  # noqa: F401 (is_task*: re-exported)
from hybrid_hil.sim_node.plant3 import Arm3Plant, Arm3PlantParams
from hybrid_hil.sim_node.wrist import WristParams, WristSensor


@dataclass(frozen=True)
class TaskLimits:
    force_max: float = 60.0
    """N: |^C F_xy| above this -> safe stop (the 2-DOF experiments' limit)."""
    moment_max: float = 5.0
    """N m: |^C M| above this -> safe stop."""

    def __post_init__(self) -> None:
        if not (self.force_max > 0 and self.moment_max > 0):
            raise ValueError("force_max, moment_max: must be > 0")


@dataclass(frozen=True)
class Start:
    """Where the peg's tip starts, in {C} (the nominal hole frame), at rest."""

    pose: tuple[float, float, float] = (-0.004, 0.0, 0.0)


@dataclass(frozen=True)
class Study:
    """The seeded study of the acceptance (bench/fig11_study.py)."""

    runs: int = 50
    seed: int = 11
    offset_max: float = 0.002
    """Largest lateral offset of the hole from {C}, m (uniform in +-)."""
    tilt_max: float = 0.017453292519943295
    """Largest tilt of the hole's axis from C-X, rad (uniform in +-; 1 deg)."""
    jam_limit_s: float = 1.0
    success_rate: float = 0.95


def _required(name: str, what: str):
    raise ValueError(f"{name}: missing ({what})")


@dataclass(frozen=True)
class PegTask:
    """The Fig 11 task file (hil/tasks/fig11.yaml)."""

    name: str = "fig11"
    description: str = ""
    rate_hz: float = 1000.0
    duration_s: Annotated[float, Range(gt=0, le=1e7)] = 20.0
    """Hard end of a run, s (the phases' timeouts come first)."""
    depth_goal: Annotated[float, POSITIVE] = 0.010
    """Insertion depth that counts as success, m (true tip depth along the hole's axis)."""
    frame: ConstraintFrame = field(default_factory=lambda: ConstraintFrame(origin=(0.80, 0.0, 0.0)))
    model_geometry: Arm3Geometry = field(default_factory=Arm3Geometry)
    """The controller's kinematic model (drivers/arm3.py)."""
    controller: ControllerParams = field(default_factory=lambda: _required("controller", "3-DOF gains"))
    """Everything but S and {C}, which the phases and ``frame`` set (hil/control's ControllerParams:
    gains, rig model, stages); required (no shipped preset has 3 DOFs)."""
    start: Start = field(default_factory=Start)
    strategy: Strategy = field(default_factory=lambda: _required("strategy", "the task's phases"))
    """The phases (hil/strategy.py); required."""
    limits: TaskLimits = field(default_factory=TaskLimits)
    sim: Arm3PlantParams = field(default_factory=Arm3PlantParams)
    wrist: WristParams = field(default_factory=WristParams)
    encoder_resolution: tuple[float, float, float] = (1e-5, 1e-6, 1e-5)
    study: Study = field(default_factory=Study)
    hole_offset: float = 0.0
    """``hil run``: the true hole's lateral offset from {C}, m (the study draws its own)."""
    hole_tilt: float = 0.0
    """``hil run``: the true hole's tilt against C-X, rad."""
    seed: Annotated[int, NON_NEGATIVE] = 0
    """``hil run``: the wrist's seed (its true matrices, bias and noise, as ``sim.wrist.seed`` of an experiment);
    ``wrist.seed`` is refused (this key sets it).  The offline harness (``run_task``) takes its own noise seed."""

    def __post_init__(self) -> None:
        check_fields(self)
        if self.depth_goal >= self.sim.peg.hole_depth:
            raise ValueError(f"depth_goal: {self.depth_goal:g} m is not inside the hole "
                             f"(sim.peg.hole_depth = {self.sim.peg.hole_depth:g} m)")
        if not (10.0 <= self.rate_hz <= 5000.0):
            raise ValueError(f"rate_hz: {self.rate_hz} outside 10..5000 Hz")
        if self.duration_s * self.rate_hz < 1.0:
            raise ValueError(f"duration_s: {self.duration_s:g} s is shorter than one control period "
                             f"(1/{self.rate_hz:g} s)")
        if self.strategy.n != 3:
            raise ValueError(f"strategy: the peg task has 3 task DOFs (X, Y, theta), got {self.strategy.n}")
        if len(self.frame.origin) != 3:
            raise ValueError("frame: origin needs 3 values (X, Y, theta)")
        if any(not (math.isfinite(r) and r > 0.0) for r in self.encoder_resolution):
            raise ValueError(f"encoder_resolution: values must be > 0, got {self.encoder_resolution!r}")
        for name in ("hole_offset", "hole_tilt"):
            if not math.isfinite(getattr(self, name)):
                raise ValueError(f"{name}: must be finite, got {getattr(self, name)!r}")

    def controller_params(self, selection, overrides: dict | None = None) -> ControllerParams:
        """The controller for one phase: the task's parameters, the phase's S and overrides, {C}."""
        base = dataclasses.replace(self.controller, selection=tuple(selection), frame=self.frame,
                                   rate_hz=self.rate_hz)
        if not overrides:
            return base
        merged = _deep_merge(to_plain(base), overrides)
        return build(ControllerParams, merged, "controller")

    def with_hole(self, offset: float, tilt: float) -> "PegTask":
        """The same task with the true hole moved by ``offset`` across and tilted by ``tilt`` in {C}."""
        o = self.frame.origin
        ca, sa = math.cos(self.frame.angle), math.sin(self.frame.angle)
        peg = dataclasses.replace(self.sim.peg, block_x=o[0] - sa * offset, block_y=o[1] + ca * offset,
                                  block_angle=self.frame.angle + o[2] + tilt)
        return dataclasses.replace(self, sim=dataclasses.replace(self.sim, peg=peg))


    @property
    def settle_s(self) -> float:
        """A task has no settle: its strategy starts at the first cycle (what replay asks an experiment)."""
        return 0.0

    def start_tip(self) -> tuple[float, float, float]:
        """The peg's start pose in {B}: ``start.pose`` (in {C}) through {C}'s origin and angle."""
        o = self.frame.origin
        ca, sa = math.cos(self.frame.angle), math.sin(self.frame.angle)
        sx, sy, sth = self.start.pose
        return (o[0] + ca * sx - sa * sy, o[1] + sa * sx + ca * sy, self.frame.angle + o[2] + sth)


def _deep_merge(base: dict, over: dict) -> dict:
    out = dict(base)
    for k, v in over.items():
        out[k] = _deep_merge(out[k], v) if isinstance(v, dict) and isinstance(out.get(k), dict) else v
    return out


def shipped_tasks() -> dict[str, str]:
    """name -> one-line description of every task shipped with the package (hil/tasks)."""
    out = {}
    for entry in sorted(resources.files(TASKS_PACKAGE).iterdir(), key=lambda e: e.name):
        if entry.name.endswith(".yaml"):
            desc = str(parse_yaml(entry.read_text(), entry.name).get("description", "")).strip()
            out[entry.name[:-5]] = (desc.splitlines()[0] if desc else "") + " [task, 3 joints]"
    return out


def load_task(name_or_path: str = "fig11", overrides=()) -> PegTask:
    """A shipped task (hil/tasks/NAME.yaml) or a file; ``overrides``: KEY.PATH=VALUE."""
    shipped = resources.files(TASKS_PACKAGE).joinpath(f"{name_or_path}.yaml")
    if "/" not in name_or_path and not name_or_path.endswith((".yaml", ".yml")) and shipped.is_file():
        text, source = shipped.read_text(), f"{name_or_path}.yaml"
    else:
        path = Path(name_or_path)
        if not path.is_file():
            raise ConfigError(f"{name_or_path}: no such task file or shipped task")
        text, source = path.read_text(), path.name
    return task_from_text(text, source, overrides)


def task_from_text(text: str, source: str = "task.yaml", overrides=()) -> PegTask:
    """``load_task`` of a task file's text (e.g. the config attached to a recording)."""
    data = parse_yaml(text, source)
    phases = _phases_by_name(data)
    ctl0 = data.get("controller")
    file_rate = ctl0.get("rate_hz") if isinstance(ctl0, dict) else None
    for a in overrides:
        apply_override(data, a)
    strat = data.get("strategy")
    if phases is not None and isinstance(strat, dict):     # (an override may have replaced it: build names it)
        strat["phases"] = _phases_as_list(strat, phases, source)
    wrist = data.get("wrist")
    if isinstance(wrist, dict):
        # the node's wrist takes these from the task (hil/taskloop.rig_for): given here they never took effect
        for key, owner in (("seed", "the task's top-level seed (--set seed=N)"), ("hand_mass", "sim.M3 (the hand's mass)")):
            if key in wrist:
                raise ConfigError(f"{source}: wrist.{key}: set by {owner}; give it there")
    ctl = data.get("controller")
    if isinstance(ctl, dict):
        # what the task sets itself (as an experiment refuses them: hil/experiment.py CONTROLLER_OWN_KEYS)
        for key, owner in (("selection", "each phase's selection"), ("frame", "the task's top-level frame")):
            if key in ctl:
                raise ConfigError(f"{source}: controller.{key}: set by {owner}; give it there")
        if ctl.get("rate_hz", file_rate) != file_rate:
            raise ConfigError(f"{source}: controller.rate_hz: set by the task's top-level rate_hz; give it there")
        ctl = dict(ctl)
        ctl.setdefault("selection", [0, 0, 0])
        ctl.setdefault("frame", data.get("frame", {"origin": [0.8, 0.0, 0.0]}))
        data = dict(data, controller=ctl)
    try:
        task = build(PegTask, data)
        for ph in task.strategy.phases:
            own = [k for k in ("selection", "frame", "rate_hz") if k in ph.controller]
            if own:
                raise ConfigError(f"strategy.phases.{ph.name}.controller.{own[0]}: set by the task (the phase's "
                                  f"selection, the top-level frame and rate_hz); give it there")
            try:
                params = task.controller_params(ph.selection, ph.controller)
                HybridController(params, kinematics=Arm3Kinematics(task.model_geometry))
            except ConfigError as exc:
                raise ConfigError(f"strategy.phases.{ph.name}.{exc}") from None
            try:
                check_torque_range(params.tau_limit, "ActuatorCommand3")
            except ConfigError as exc:
                raise ConfigError(f"strategy.phases.{ph.name}.{exc}" if "tau_limit" in ph.controller
                                  else str(exc)) from None
    except ConfigError as exc:
        raise ConfigError(f"{source}: {exc}") from None
    except ValueError as exc:
        raise ConfigError(f"{source}: controller: {str(exc).splitlines()[0]}") from None
    # the bus budget, recomputed from the contract's 3-joint cycle at this rate (CAN FD, 1 / 5 Mbit/s)
    try:
        load_contract().check_budget(task.rate_hz, fd=True, joints=3)
    except BusBudgetError as exc:
        raise ConfigError(f"{source}: rate_hz: {exc}") from None
    _check_start_clear(task, source)
    return task


def _check_start_clear(task: PegTask, source: str) -> None:
    """The peg must start clear of the block: a true hole turned or moved onto the start pose (``--set
    hole_tilt=1.5``) loaded the hand before the tare, which failed with a saturated-gauge message."""
    plant = Arm3Plant(task.with_hole(task.hole_offset, task.hole_tilt).sim)
    plant.reset_tip(*task.start_tip())
    if plant.outputs().contacts:
        raise ConfigError(f"{source}: start.pose: the peg would start in contact with the block (start.pose "
                          f"{list(task.start.pose)} in {{C}}; the true hole at hole_offset {task.hole_offset:g} m, "
                          f"hole_tilt {task.hole_tilt:g} rad)")


def _phases_by_name(data: dict) -> list[str] | None:
    """The strategy's phase list as a mapping by name (in place), so that ``--set`` reaches a phase:
    ``strategy.phases.touch.timeout_s=0.5``; returns the names in order (None: no list to convert)."""
    strat = data.get("strategy")
    phases = strat.get("phases") if isinstance(strat, dict) else None
    if not isinstance(phases, list) or not all(isinstance(p, dict) and isinstance(p.get("name"), str)
                                               for p in phases):
        return None
    names = [p["name"] for p in phases]
    if len(set(names)) != len(names):
        return None            # duplicates: the Strategy's own check names them
    strat["phases"] = {p["name"]: p for p in phases}
    return names


def _phases_as_list(strat: dict, names: list[str], source: str) -> list:
    """The phases back as the list the Strategy reads, after the overrides; an override that named a phase
    the file lacks (``strategy.phases.nosuch.timeout_s``) is a ConfigError."""
    phases = strat.get("phases")
    if not isinstance(phases, dict):
        return phases          # replaced by an override: the Strategy's own type check names it
    unknown = [k for k in phases if k not in names]
    missing = [name for name in names if name not in phases]
    if missing and not unknown:
        # an override replaced the strategy (``strategy=null`` then ``strategy.phases.approach=1``)
        raise ConfigError(f"{source}: strategy.phases.{missing[0]}: missing after the overrides "
                          f"(the task's phases: {', '.join(names)})")
    if unknown:
        key = unknown[0]
        shown = key if isinstance(key, str) and key.isprintable() and 0 < len(key) <= 40 else short_repr(key)
        raise ConfigError(f"{source}: strategy.phases.{shown}: no such phase "
                          f"(the task's phases: {', '.join(names)})")
    return [phases[name] for name in names]


# ------------------------------------------------------------------------------ the run

@dataclass
class PegRun:
    """One run's per-tick arrays (t: task time, s) and outcome."""

    t: np.ndarray
    phase: np.ndarray
    x_C: np.ndarray
    """Measured pose in {C} (from the encoders), m, m, rad."""
    f_C: np.ndarray
    """Sensed wrench in {C} (Fx, Fy N; M about the tip N m)."""
    x_d: np.ndarray
    f_d: np.ndarray
    tau: np.ndarray
    depth: np.ndarray
    """True tip depth along the hole's axis, m."""
    lateral: np.ndarray
    tilt: np.ndarray
    """True peg angle relative to the hole's axis, rad."""
    contacts: np.ndarray
    wall_pen: np.ndarray
    """Largest wall/side penetration within each tick (every integration step), m."""
    contact_force: np.ndarray
    """Largest |net contact force| on the peg within each tick, N."""
    normal_force: np.ndarray
    """Largest single-contact normal force within each tick, N (a wedge's forces cancel in the net)."""
    status: str
    """"done", or "safe_stop: <reason>"."""
    phases: list[tuple[float, str]]
    phase_names: tuple[str, ...]
    hole: tuple[float, float]
    """(offset m, tilt rad) of the true hole against {C}."""

    def metrics(self, depth_goal: float, jam_progress: float = 10e-6) -> dict[str, Any]:
        """Success, times, jam, peaks, penetration (module docstring of bench/fig11_study.py)."""
        done = self.status == "done"
        final_depth = float(self.depth[-1])
        success = done and final_depth >= depth_goal - 1e-4
        names = self.phase_names
        ins = names.index("insert") if "insert" in names else -1
        t_found = next((t for t, n in self.phases if n == "insert"), math.nan)
        t_goal = math.nan
        reach = np.nonzero(self.depth >= depth_goal)[0]
        if reach.size:
            t_goal = float(self.t[reach[0]])
        # jam: in the insert phase, the depth making less than `jam_progress` of progress
        jam = 0.0
        mask = self.phase == ins
        if mask.any():
            idx = np.nonzero(mask)[0]
            best = -math.inf
            since = self.t[idx[0]]
            for i in idx:
                if self.depth[i] > best + jam_progress:
                    best = self.depth[i]
                    since = self.t[i]
                jam = max(jam, float(self.t[i] - since))
        return {
            "success": bool(success), "status": self.status, "final_depth_mm": final_depth * 1e3,
            "time_to_depth_s": t_goal, "time_found_s": float(t_found),
            "insert_time_s": float(t_goal - t_found) if math.isfinite(t_goal) and math.isfinite(t_found) else math.nan,
            "longest_jam_s": jam, "peak_sensed_force_N": float(np.max(np.hypot(self.f_C[:, 0], self.f_C[:, 1]))),
            "peak_sensed_moment_Nm": float(np.max(np.abs(self.f_C[:, 2]))),
            "peak_contact_force_N": float(np.max(self.contact_force)),
            "peak_normal_force_N": float(np.max(self.normal_force)),
            "max_wall_pen_um": float(np.max(self.wall_pen)) * 1e6,
            "hole_offset_mm": self.hole[0] * 1e3, "hole_tilt_deg": math.degrees(self.hole[1]),
        }


def _calibration(sensor: WristSensor) -> Calibration:
    """The wrist's calibration: its true matrix and no-load reading (what a good fit finds)."""
    return Calibration.from_arrays(sensor.true_calibration(), sensor.true_no_load_counts(), sensor_id="fig11")


def run_task(task: PegTask, offset: float = 0.0, tilt: float = 0.0, seed: int = 0,
             calibration: Calibration | None = None, probe=None) -> PegRun:
    """One insertion with the true hole at ``offset`` (m) across and ``tilt`` (rad) from {C}.

    ``probe(t, plant, cmd, control_output)``, when given, is called every tick (diagnostics)."""
    task_h = task.with_hole(offset, tilt)
    kin = Arm3Kinematics(task.model_geometry)
    rate = task.rate_hz
    dt = 1.0 / rate
    plant = Arm3Plant(task_h.sim)
    o = task.frame.origin
    ca, sa = math.cos(task.frame.angle), math.sin(task.frame.angle)
    sx, sy, sth = task.start.pose
    plant.reset_tip(o[0] + ca * sx - sa * sy, o[1] + sa * sx + ca * sy, task.frame.angle + o[2] + sth)
    wrist = WristSensor(dataclasses.replace(task.wrist, seed=task.wrist.seed))
    wrist.reseed(seed)
    cal = calibration or _calibration(wrist)
    res = task.encoder_resolution
    runner = StrategyRunner(task.strategy, dt)
    n_max = int(round(task.duration_s * rate)) + 1
    cols = {k: np.zeros((n_max, 3)) for k in ("x_C", "f_C", "x_d", "f_d", "tau")}
    scal = {k: np.zeros(n_max) for k in ("t", "depth", "lateral", "tilt", "wall_pen", "contact_force", "normal_force")}
    phase = np.zeros(n_max, dtype=np.int64)
    contacts = np.zeros(n_max, dtype=np.int64)
    blk = task_h.sim.peg.block_angle
    ctl = None
    sel = None
    status = "safe_stop: duration_s reached before the task ended"
    k = 0
    for k in range(n_max):
        t = k * dt
        out = plant.outputs()
        q = tuple(round(v / r) * r for v, r in zip(out.q, res))
        g = wrist.counts((out.wrench_H[0], out.wrench_H[1], 0.0, 0.0, 0.0, out.wrench_H[2]))
        w6 = cal.apply(g)
        wh = (float(w6[0]), float(w6[1]), float(w6[5]))
        if ctl is None:
            p0 = task.strategy.phases[0]
            ctl = HybridController(task.controller_params(p0.selection, p0.controller), kinematics=kin)
            sel = (p0.selection, p0.controller)
            ctl.reset(q, wh)
        # the measured pose and wrench in {C}, for the strategy (the controller computes the same)
        x_c = _pose_c(kin, q, task.frame)
        f_c = _wrench_c(kin, q, wh, task.frame)
        cmd = runner.step(t, x_c, f_c)
        p = task.strategy.phases[cmd.phase]
        if cmd.changed and (p.selection, p.controller) != sel:
            ctl = HybridController(task.controller_params(p.selection, p.controller), kinematics=kin)
            ctl.reset(q, wh)
            sel = (p.selection, p.controller)
        reason = ""
        if cmd.timed_out:
            reason = f"phase {p.name} timed out after {p.timeout_s:g} s"
        elif cmd.done:
            status = "done"
        co = ctl.step(q, wh, cmd.x_d, cmd.xd_d, cmd.f_d)
        if not reason and not cmd.done:
            if co.fault:
                reason = f"controller fault {co.fault} in phase {p.name}"
            elif math.hypot(co.f_C[0], co.f_C[1]) > task.limits.force_max:
                reason = (f"contact force {math.hypot(co.f_C[0], co.f_C[1]):.1f} N above the limit "
                          f"{task.limits.force_max:g} N in phase {p.name}")
            elif abs(co.f_C[2]) > task.limits.moment_max:
                reason = f"moment {co.f_C[2]:.2f} N m above the limit {task.limits.moment_max:g} N m in phase {p.name}"
        if probe is not None:
            probe(t, plant, cmd, co)
        scal["t"][k] = t
        scal["depth"][k] = out.depth
        scal["lateral"][k] = out.lateral
        scal["tilt"][k] = out.tip[2] - blk
        phase[k] = cmd.phase
        contacts[k] = out.contacts
        cols["x_C"][k] = x_c
        cols["f_C"][k] = co.f_C
        cols["x_d"][k] = cmd.x_d
        cols["f_d"][k] = cmd.f_d
        if reason:
            status = f"safe_stop: {reason}"
        if reason or cmd.done:
            cols["tau"][k] = 0.0
            scal["wall_pen"][k] = plant.stats[0]
            scal["contact_force"][k] = plant.stats[1]
            scal["normal_force"][k] = plant.stats[2]
            break
        cols["tau"][k] = co.tau
        plant.stats[:] = 0.0
        plant.advance(co.tau, dt)
        scal["wall_pen"][k] = plant.stats[0]
        scal["contact_force"][k] = plant.stats[1]
        scal["normal_force"][k] = plant.stats[2]
    n = k + 1
    return PegRun(phase=phase[:n], contacts=contacts[:n], status=status, phases=list(runner.transitions),
                  phase_names=tuple(p.name for p in task.strategy.phases), hole=(offset, tilt),
                  **{kk: v[:n] for kk, v in cols.items()}, **{kk: v[:n] for kk, v in scal.items()})


def _pose_c(kin, q, frame: ConstraintFrame):
    lam = kin.forward(q)
    r = frame.r_cb()
    d = [lam[i] - frame.origin[i] for i in range(3)]
    return tuple(sum(r[i][j] * d[j] for j in range(3)) for i in range(3))


def _wrench_c(kin, q, wh, frame: ConstraintFrame):
    t = kin.force_rotation(q)
    fb = [sum(t[i][j] * wh[j] for j in range(3)) for i in range(3)]
    r = frame.r_cb()
    return tuple(sum(r[i][j] * fb[j] for j in range(3)) for i in range(3))


def draw_holes(study: Study, runs: int | None = None, seed: int | None = None) -> list[tuple[float, float, int]]:
    """The study's seeded (offset m, tilt rad, noise seed) per run, uniform in the study's box."""
    n = study.runs if runs is None else runs
    rng = np.random.default_rng(study.seed if seed is None else seed)
    off = rng.uniform(-study.offset_max, study.offset_max, n)
    tilt = rng.uniform(-study.tilt_max, study.tilt_max, n)
    seeds = rng.integers(0, 2**31 - 1, n)
    return [(float(a), float(b), int(c)) for a, b, c in zip(off, tilt, seeds)]
