"""The study file of ``hil sweep``: an experiment, fixed overrides, and axes that expand into points.

A study is a YAML mapping::

    description: "..."
    experiment: fig9            # a shipped experiment name, or a file (relative to the study)
    preset: default             # optional: the controller preset of every point
    set: [duration_s=2.0]       # optional: --set overrides of every point (list or mapping)
    record: failures            # none (default) | failures | all
    bounds: {pos_rms_m: 3.0e-4, contact_lost_s: {max: 0.0}}   # optional: a point beyond one "missed a bound"
    combine: product            # product (default) or zip of the axes
    axes:
      - {key: rate_hz, values: [120, 250, 500, 1000]}
      - {key: sim.plant.Kr, range: {start: 3.0e5, stop: 3.0e6, num: 3, spacing: log}}
      - {name: friction, scale: [0.7, 1.0, 1.3], keys: [sim.plant.friction.tau_c, sim.plant.friction.tau_s]}
      - {key: sim.wrist.seed, random: {low: 0, high: 1000, n: 6, seed: 1, integer: true}}
    # or, instead of axes, a list of points:  points: [{rate_hz: 120, sim.plant.Kr: 3.0e5}, ...]

Axis kinds: ``values`` (explicit), ``range`` (start, stop, and num or step; endpoints included;
``spacing: log`` for a geometric series), ``random`` (n samples uniform in [low, high], or
log-uniform with ``spacing: log``, from ``seed``; ``integer: true`` rounds), and ``scale``
(factors that multiply the experiment's own value of every key in ``keys``: numbers or
lists of numbers, read from the loaded experiment, so "friction x0.7" needs no absolute
values).  ``key`` may be ``keys`` (one value written to several keys); ``name`` names the
column (default: the key).

``load_study`` expands the points and validates every one by loading the experiment with
its overrides (``load_experiment``, a few ms per point) before anything runs: an unknown key,
an empty axis or an impossible value is one ``StudyError`` line naming the study, the axis or
point, and the experiment's own message.  Every point must be a lockstep run on the embedded
rig: points share the cores, and only lockstep results do not depend on that.
"""
from __future__ import annotations

import hashlib
import itertools
import json
import math
import shlex
from dataclasses import dataclass, field
from importlib import resources
from pathlib import Path
from typing import Any

import numpy as np

from hybrid_hil.drivers.config import ConfigError, key_path, parse_yaml, to_plain
from hybrid_hil.drivers.errors import HilError
from hybrid_hil.hil.experiment import experiment_from_text, experiment_text

STUDIES_PACKAGE = "hybrid_hil.hil"
STUDIES_DIR = "studies"
RECORD_MODES = ("none", "failures", "all")
MAX_POINTS = 100_000
"""The most points a study may have (and values an axis may have): each is a run; more is a mistake
(``num: 100000000`` hung ``--dry-run`` for ever, its memory growing)."""
TOO_MANY = f"more than the {MAX_POINTS} points a study may have (split it)"


def _check_count(n: int, what: str) -> None:
    if n > MAX_POINTS:
        raise StudyError(f"{what}: {TOO_MANY}")


RESERVED = ("point", "status", "reason", "within_bounds", "violations", "wall_s", "cycles", "speed_x_realtime",
            "metric_error", "recording", "overrides", "worker_lost")
_STUDY_KEYS = ("description", "experiment", "preset", "set", "record", "bounds", "combine", "axes", "points")


class StudyError(ConfigError, HilError):
    """A study that cannot run: names the study file and what is wrong, before any point runs."""


@dataclass(frozen=True)
class Axis:
    name: str
    keys: tuple[str, ...]
    values: tuple[Any, ...]
    kind: str = "values"        # values | range | random | scale
    log: bool = False           # spaced geometrically (for plots)


@dataclass(frozen=True)
class Point:
    index: int
    values: dict[str, Any]      # column name -> value (a scale axis: the factor)
    overrides: tuple[str, ...]  # the whole --set list of this point (fixed ones first)

    @property
    def key(self) -> str:
        """The point's identity in the results (for --resume): its whole override list, shell-quoted."""
        return shlex.join(self.overrides)


@dataclass(frozen=True)
class Study:
    name: str
    source: str
    experiment: str             # shipped name or absolute path, as `hil run` takes it
    fixed: tuple[str, ...]
    axes: tuple[Axis, ...]
    points: tuple[Point, ...]
    record: str = "none"
    bounds: dict[str, tuple[float, float]] = field(default_factory=dict)
    description: str = ""
    fingerprint: str = ""

    @property
    def columns(self) -> list[str]:
        """The axis columns, in order."""
        out: list[str] = []
        for p in self.points:
            for k in p.values:
                if k not in out:
                    out.append(k)
        return out


# ------------------------------------------------------------------------------------- values
def yaml_scalar(value: Any) -> str:
    """A value as --set text that YAML reads back as exactly this value (floats keep every bit)."""
    if isinstance(value, bool):
        return "true" if value else "false"
    if isinstance(value, float):
        text = repr(value)
        if not math.isfinite(value):
            raise StudyError(f"{value!r} is not a finite number")
        if "e" in text and "." not in text.split("e")[0]:
            mant, exp = text.split("e")
            text = f"{mant}.0e{exp}"   # YAML 1.1 floats need a dot and a signed exponent
        return text
    if isinstance(value, int):
        return str(value)
    if isinstance(value, (list, tuple)):
        return "[" + ",".join(yaml_scalar(v) for v in value) + "]"
    if isinstance(value, dict):
        return "{" + ", ".join(f"{k}: {yaml_scalar(v)}" for k, v in value.items()) + "}"
    if value is None:
        return "null"
    return json.dumps(str(value))


def _number(v: Any, where: str) -> float:
    if isinstance(v, str):
        try:
            v = float(v)   # YAML 1.1 reads 3e5 as a string
        except ValueError:
            raise StudyError(f"{where}: expected a number, got {v!r}") from None
    if isinstance(v, bool) or not isinstance(v, (int, float)) or not math.isfinite(v):
        raise StudyError(f"{where}: expected a finite number, got {v!r}")
    return v


def _plain_value(v: Any, where: str) -> Any:
    """Numbers given as YAML 1.1 strings ('3e5') become floats; everything else as it is."""
    if isinstance(v, str):
        try:
            f = float(v)
        except ValueError:
            return v
        return f if math.isfinite(f) else v
    if isinstance(v, float) and not math.isfinite(v):
        raise StudyError(f"{where}: {v} is not a finite number")
    return v


def _integral(values: list[float]) -> list[Any]:
    return [int(v) if float(v).is_integer() else v for v in values] if all(
        float(v).is_integer() for v in values) else values


def _range_values(spec: Any, where: str) -> tuple[list[Any], bool]:
    if not isinstance(spec, dict):
        raise StudyError(f"{where}.range: expected a mapping (start, stop, num or step, spacing)")
    unknown = set(spec) - {"start", "stop", "num", "step", "spacing"}
    if unknown:
        raise StudyError(f"{where}.range: unknown key {sorted(unknown)[0]} (known: start, stop, num, step, spacing)")
    if "start" not in spec or "stop" not in spec:
        raise StudyError(f"{where}.range: needs start and stop")
    start, stop = _number(spec["start"], f"{where}.range.start"), _number(spec["stop"], f"{where}.range.stop")
    spacing = spec.get("spacing", "linear")
    if spacing not in ("linear", "log"):
        raise StudyError(f"{where}.range.spacing: {spacing!r} is not 'linear' or 'log'")
    if ("num" in spec) == ("step" in spec):
        raise StudyError(f"{where}.range: give exactly one of num and step")
    if "num" in spec:
        num = spec["num"]
        if isinstance(num, bool) or not isinstance(num, int) or num < 1:
            raise StudyError(f"{where}.range.num: expected an integer >= 1, got {num!r}")
        _check_count(num, f"{where}.range.num: {num} values")
        if spacing == "log":
            if start <= 0 or stop <= 0:
                raise StudyError(f"{where}.range: a log range needs start and stop > 0, got {start:g}, {stop:g}")
            # 12 significant digits: 2.0, not 1.9999999999999998 (the table's value is the one that ran)
            vals = [float(f"{v:.12g}") for v in np.geomspace(start, stop, num)]
            vals[0], vals[-1] = float(start), float(stop)
            return vals, True
        vals = [float(f"{v:.12g}") for v in np.linspace(start, stop, num)]
        ints = all(isinstance(x, int) and not isinstance(x, bool) for x in (spec["start"], spec["stop"]))
        return (_integral(vals) if ints else vals), False
    step = _number(spec["step"], f"{where}.range.step")
    if spacing == "log":
        raise StudyError(f"{where}.range: step is for linear ranges (use num with spacing: log)")
    if step == 0 or (stop - start) / step < 0:
        raise StudyError(f"{where}.range.step: {step:g} does not lead from {start:g} to {stop:g}")
    n = int(math.floor((stop - start) / step + 1e-9)) + 1
    _check_count(n, f"{where}.range.step: {step:g} from {start:g} to {stop:g} gives {n} values")
    vals = [start + i * step for i in range(n)]
    ints = all(isinstance(x, int) and not isinstance(x, bool) for x in (spec["start"], spec["stop"], spec["step"]))
    return ([int(round(v)) for v in vals] if ints else [float(v) for v in vals]), False


def _random_values(spec: Any, where: str) -> tuple[list[Any], bool]:
    if not isinstance(spec, dict):
        raise StudyError(f"{where}.random: expected a mapping (low, high, n, seed, spacing, integer)")
    unknown = set(spec) - {"low", "high", "n", "seed", "spacing", "integer"}
    if unknown:
        raise StudyError(f"{where}.random: unknown key {sorted(unknown)[0]} (known: low, high, n, seed, spacing, integer)")
    for k in ("low", "high", "n", "seed"):
        if k not in spec:
            raise StudyError(f"{where}.random: needs {k} (samples are reproducible only with a seed)")
    low, high = _number(spec["low"], f"{where}.random.low"), _number(spec["high"], f"{where}.random.high")
    n, seed = spec["n"], spec["seed"]
    if isinstance(n, bool) or not isinstance(n, int) or n < 1:
        raise StudyError(f"{where}.random.n: expected an integer >= 1, got {n!r}")
    _check_count(n, f"{where}.random.n: {n} values")
    if isinstance(seed, bool) or not isinstance(seed, int) or seed < 0:
        raise StudyError(f"{where}.random.seed: expected an integer >= 0, got {seed!r}")
    if not low <= high:
        raise StudyError(f"{where}.random: low {low:g} is above high {high:g}")
    spacing = spec.get("spacing", "linear")
    if spacing not in ("linear", "log"):
        raise StudyError(f"{where}.random.spacing: {spacing!r} is not 'linear' or 'log'")
    rng = np.random.default_rng(seed)
    if spacing == "log":
        if low <= 0:
            raise StudyError(f"{where}.random: log sampling needs low > 0, got {low:g}")
        vals = [float(v) for v in np.exp(rng.uniform(math.log(low), math.log(high), n))]
    else:
        vals = [float(v) for v in rng.uniform(low, high, n)]
    integer = spec.get("integer", False)
    if not isinstance(integer, bool):
        raise StudyError(f"{where}.random.integer: expected true or false, got {integer!r}")
    if integer:
        vals = [int(round(v)) for v in vals]
    return vals, spacing == "log"


def _key_list(spec: dict, where: str) -> tuple[str, ...]:
    if ("key" in spec) == ("keys" in spec):
        raise StudyError(f"{where}: give exactly one of key and keys")
    keys = [spec["key"]] if "key" in spec else spec["keys"]
    if not isinstance(keys, list) or not keys or not all(isinstance(k, str) and k.strip() for k in keys):
        raise StudyError(f"{where}: key/keys must name --set keys (e.g. sim.plant.Kr)")
    for k in keys:
        if "=" in k or not all(k.split(".")):
            raise StudyError(f"{where}: {k!r} is not a key path (like sim.plant.Kr)")
    return tuple(k.strip() for k in keys)


def _axis(spec: Any, where: str) -> Axis:
    if isinstance(spec, list):           # mapping shorthand:  axes: {rate_hz: [120, 250]}
        spec = {"values": spec}
    if not isinstance(spec, dict):
        raise StudyError(f"{where}: expected a mapping with key and values/range/random/scale")
    unknown = set(spec) - {"key", "keys", "name", "values", "range", "random", "scale"}
    if unknown:
        raise StudyError(f"{where}: unknown key {sorted(unknown)[0]} (known: key, keys, name, values, range, random, scale)")
    keys = _key_list(spec, where)
    name = spec.get("name", keys[0])
    if not isinstance(name, str) or not name:
        raise StudyError(f"{where}.name: expected a string")
    kinds = [k for k in ("values", "range", "random", "scale") if k in spec]
    if len(kinds) != 1:
        raise StudyError(f"{where}: give exactly one of values, range, random, scale")
    kind = kinds[0]
    log = False
    if kind == "scale" and isinstance(spec["scale"], dict):   # factors from a range or random samples
        sub = spec["scale"]
        if set(sub) not in ({"range"}, {"random"}):
            raise StudyError(f"{where}.scale: expected a list of factors, or {{range: ...}} / {{random: ...}}")
        values, log = (_range_values(sub["range"], f"{where}.scale") if "range" in sub
                       else _random_values(sub["random"], f"{where}.scale"))
    elif kind == "values" or kind == "scale":
        raw = spec[kind]
        if not isinstance(raw, list):
            raise StudyError(f"{where}.{kind}: expected a list")
        values = [_plain_value(v, f"{where}.{kind}[{i}]") for i, v in enumerate(raw)]
        if kind == "scale":
            values = [_number(v, f"{where}.scale[{i}]") for i, v in enumerate(values)]
        pos = [v for v in values if isinstance(v, (int, float)) and not isinstance(v, bool)]
        log = len(pos) == len(values) and len(pos) > 2 and min(pos) > 0 and max(pos) / min(pos) >= 30
    elif kind == "range":
        values, log = _range_values(spec["range"], where)
    else:
        values, log = _random_values(spec["random"], where)
    if not values:
        raise StudyError(f"{where} ({name}): empty axis: no values")
    if len({yaml_scalar(v) for v in values}) != len(values):
        raise StudyError(f"{where} ({name}): repeated values {values!r}")
    return Axis(name=name, keys=keys, values=tuple(values), kind=kind, log=log)


def _lookup(tree: dict, key: str) -> Any:
    node: Any = tree
    for part in key_path(key):     # as --set reads it: a list's entry by its index (force.0.after)
        if isinstance(node, (list, tuple)) and part.isdigit() and part.isascii() and int(part) < len(node):
            node = node[int(part)]
        elif isinstance(node, dict) and part in node:
            node = node[part]
        else:
            raise KeyError(key)
    return node


def _scaled(base: Any, factor: float, where: str) -> Any:
    if isinstance(base, bool) or base is None or isinstance(base, str):
        raise StudyError(f"{where}: cannot scale {base!r} (a scale axis needs numbers or lists of numbers)")
    if isinstance(base, (int, float)):
        return float(base) * factor
    if isinstance(base, list):
        return [_scaled(b, factor, where) for b in base]
    raise StudyError(f"{where}: cannot scale {base!r}")


def _fixed_overrides(raw: Any, where: str) -> list[str]:
    if raw is None:
        return []
    if isinstance(raw, dict):
        return [f"{k}={yaml_scalar(_plain_value(v, f'{where}.{k}'))}" for k, v in raw.items()]
    if isinstance(raw, list) and all(isinstance(s, str) and "=" in s for s in raw):
        return list(raw)
    raise StudyError(f"{where}: expected a list of KEY.PATH=VALUE strings or a mapping")


def _bounds(raw: Any, where: str) -> dict[str, tuple[float, float]]:
    if raw is None:
        return {}
    if not isinstance(raw, dict):
        raise StudyError(f"{where}: expected a mapping metric -> max, or metric -> {{min, max}}")
    out = {}
    for metric, b in raw.items():
        if isinstance(b, dict):
            unknown = set(b) - {"min", "max"}
            if unknown or not b:
                raise StudyError(f"{where}.{metric}: expected min and/or max")
            lo = _number(b["min"], f"{where}.{metric}.min") if "min" in b else -math.inf
            hi = _number(b["max"], f"{where}.{metric}.max") if "max" in b else math.inf
        else:
            lo, hi = -math.inf, _number(b, f"{where}.{metric}")
        if lo > hi:
            raise StudyError(f"{where}.{metric}: min {lo:g} is above max {hi:g}")
        out[str(metric)] = (float(lo), float(hi))
    return out


# ------------------------------------------------------------------------------------- loading
def shipped_studies() -> dict[str, str]:
    """name -> one-line description of every study shipped with the package."""
    out = {}
    folder = resources.files(STUDIES_PACKAGE).joinpath(STUDIES_DIR)
    for entry in sorted(folder.iterdir(), key=lambda e: e.name):
        if entry.name.endswith(".yaml"):
            data = parse_yaml(entry.read_text(), entry.name)
            desc = str(data.get("description") or "").strip()
            out[entry.name[:-5]] = desc.splitlines()[0] if desc else ""
    return out


def study_text(name_or_path: str) -> tuple[str, str, Path | None]:
    """(YAML text, source name, folder of the file or None for a shipped study)."""
    folder = resources.files(STUDIES_PACKAGE).joinpath(STUDIES_DIR)
    shipped = folder.joinpath(f"{name_or_path}.yaml")
    if "/" not in name_or_path and not name_or_path.endswith((".yaml", ".yml")) and shipped.is_file():
        return shipped.read_text(), f"{name_or_path}.yaml", None
    path = Path(name_or_path)
    if not path.is_file():
        raise StudyError(f"{name_or_path}: no such study file or shipped study (shipped: {', '.join(shipped_studies())})")
    try:
        return path.read_text(), path.name, path.resolve().parent
    except (OSError, UnicodeDecodeError) as exc:
        raise StudyError(f"{name_or_path}: cannot read: {exc}") from None


def load_study(name_or_path: str, extra_sets: list[str] | tuple[str, ...] = (), experiment: str | None = None,
               validate: bool = True) -> Study:
    """Read, expand and validate a study; StudyError (one line) on anything that would fail later."""
    text, source, folder = study_text(name_or_path)
    try:
        return _build_study(text, source, folder, list(extra_sets), experiment, validate)
    except StudyError:
        raise
    except ConfigError as exc:
        line = str(exc).splitlines()[0]
        raise StudyError(line if line.startswith(f"{source}: ") else f"{source}: {line}") from None   # (named once)


def _build_study(text: str, source: str, folder: Path | None, extra_sets: list[str], experiment: str | None,
                 validate: bool) -> Study:
    data = parse_yaml(text, source)
    unknown = set(data) - set(_STUDY_KEYS)
    if unknown:
        raise StudyError(f"{source}: {sorted(unknown)[0]}: unknown key (known: {', '.join(_STUDY_KEYS)})")
    exp_name = experiment or data.get("experiment")
    if not isinstance(exp_name, str) or not exp_name:
        raise StudyError(f"{source}: experiment: missing (a shipped experiment name or a YAML file)")
    if folder is not None and not experiment and ("/" in exp_name or exp_name.endswith((".yaml", ".yml"))):
        candidate = (folder / exp_name)
        if candidate.is_file():
            exp_name = str(candidate.resolve())
    from hybrid_hil.hil.fig11 import TASKS_PACKAGE, is_task, task_from_text
    task = is_task(exp_name)     # a shipped task (hil/tasks: the 3-joint rig's strategy) rather than an experiment
    try:
        if task and ("/" in exp_name or exp_name.endswith((".yaml", ".yml"))):
            exp_text, exp_source = Path(exp_name).read_text(encoding="utf-8"), Path(exp_name).name   # a task file
        elif task:
            from importlib import resources
            exp_text, exp_source = resources.files(TASKS_PACKAGE).joinpath(f"{exp_name}.yaml").read_text(), \
                f"{exp_name}.yaml"
        else:
            exp_text, exp_source = experiment_text(exp_name)
    except ConfigError as exc:
        raise StudyError(f"{source}: experiment: {str(exc).splitlines()[0]}") from None
    if ("/" in exp_name or exp_name.endswith((".yaml", ".yml"))) and Path(exp_name).is_file():
        exp_name = str(Path(exp_name).resolve())   # a worker (a Ray task) may run in another folder
    fixed = _fixed_overrides(data.get("set"), f"{source}: set")
    if data.get("preset") is not None:
        fixed.insert(0, f"preset={yaml_scalar(data['preset'])}")
    fixed += list(extra_sets)
    record = data.get("record", "none")
    if record is False or record is None:
        record = "none"
    if record not in RECORD_MODES:
        raise StudyError(f"{source}: record: {record!r} is not one of {', '.join(RECORD_MODES)}")
    bounds = _bounds(data.get("bounds"), f"{source}: bounds")
    combine = data.get("combine", "product")
    if combine not in ("product", "zip"):
        raise StudyError(f"{source}: combine: {combine!r} is not 'product' or 'zip'")

    def load(overrides: list[str], where: str):
        try:
            if task:
                return task_from_text(exp_text, exp_source, overrides)
            return experiment_from_text(exp_text, exp_source, overrides)
        except ConfigError as exc:
            raise StudyError(f"{source}: {where}: {str(exc).splitlines()[0]}") from None

    base = load(fixed, "set")
    base_tree = to_plain(base)
    if not task:
        base_tree["controller"] = to_plain(base.controller_params())   # scale a gain by the preset's value

    axes_raw, points_raw = data.get("axes"), data.get("points")
    if (axes_raw is None) == (points_raw is None):
        raise StudyError(f"{source}: give axes or points (one of them)")
    axes: list[Axis] = []
    point_values: list[dict[str, Any]] = []
    point_sets: list[list[str]] = []
    if axes_raw is not None:
        if isinstance(axes_raw, dict):
            axes_raw = [dict(spec, key=k) if isinstance(spec, dict) else {"key": k, "values": spec}
                        for k, spec in axes_raw.items()]
        if not isinstance(axes_raw, list) or not axes_raw:
            raise StudyError(f"{source}: axes: expected a non-empty list of axes")
        for i, spec in enumerate(axes_raw):
            where = f"{source}: axes[{i}]"
            axes.append(_axis(spec, where))
        names = [a.name for a in axes]
        for a in axes:
            if names.count(a.name) > 1:
                raise StudyError(f"{source}: axes: two axes are named {a.name!r} (give one a name:)")
            if a.name in RESERVED:
                raise StudyError(f"{source}: axes: {a.name!r} is a column of the results table (give the axis a name:)")
        # per axis and value, its --set assignments
        assignments: list[list[list[str]]] = []
        for i, a in enumerate(axes):
            per_value = []
            for v in a.values:
                sets = []
                for k in a.keys:
                    if a.kind == "scale":
                        try:
                            b = _lookup(base_tree, k)
                        except KeyError:
                            raise StudyError(f"{source}: axes[{i}] ({a.name}): {k}: unknown key of the experiment "
                                             f"{exp_source} (a scale axis multiplies the experiment's own value)") from None
                        sets.append(f"{k}={yaml_scalar(_scaled(b, float(v), f'{source}: axes[{i}] ({a.name}): {k}'))}")
                    else:
                        sets.append(f"{k}={yaml_scalar(v)}")
                per_value.append(sets)
            assignments.append(per_value)
        if combine == "zip":
            n = {len(a.values) for a in axes}
            if len(n) != 1:
                raise StudyError(f"{source}: combine: zip needs axes of one length, got "
                                 f"{', '.join(f'{a.name}: {len(a.values)}' for a in axes)}")
            combos = [tuple([j] * len(axes)) for j in range(n.pop())]
        else:
            sizes = [len(a.values) for a in axes]
            _check_count(math.prod(sizes), f"{source}: axes: {math.prod(sizes)} points ({' x '.join(map(str, sizes))})")
            combos = list(itertools.product(*[range(n) for n in sizes]))
        for combo in combos:
            point_values.append({a.name: a.values[j] for a, j in zip(axes, combo)})
            point_sets.append([s for a_i, j in enumerate(combo) for s in assignments[a_i][j]])
    else:
        if not isinstance(points_raw, list) or not points_raw:
            raise StudyError(f"{source}: points: expected a non-empty list of mappings key -> value")
        for i, p in enumerate(points_raw):
            if not isinstance(p, dict) or not p:
                raise StudyError(f"{source}: points[{i}]: expected a mapping key -> value")
            vals = {}
            for k, v in p.items():
                if not isinstance(k, str) or not all(k.split(".")) or k in RESERVED:
                    raise StudyError(f"{source}: points[{i}]: {k!r} is not a --set key path")
                vals[k] = _plain_value(v, f"{source}: points[{i}].{k}")
            point_values.append(vals)
            point_sets.append([f"{k}={yaml_scalar(v)}" for k, v in vals.items()])
    points = []
    seen: dict[str, int] = {}
    for i, (vals, sets) in enumerate(zip(point_values, point_sets)):
        p = Point(index=i, values=vals, overrides=tuple(fixed + sets))
        if p.key in seen:
            raise StudyError(f"{source}: point {i} repeats point {seen[p.key]} ({_describe(vals)})")
        seen[p.key] = i
        points.append(p)
    def lockstep(exp, where: str) -> None:
        # points run side by side on shared cores: only the lockstep rig's results do not depend on that
        if task:
            return         # a task runs on the embedded rig in lockstep only (hil/taskloop.py)
        if exp.clock != "lockstep":
            raise StudyError(f"{source}: {where}: clock: {exp.clock!r}: a sweep runs lockstep points on the embedded "
                             f"rig (set clock=lockstep)")
        if exp.bus.interface:
            raise StudyError(f"{source}: {where}: bus.interface: {exp.bus.interface!r}: a sweep runs on the embedded "
                             f"rig, not on a bus")
    lockstep(base, "set")
    if validate:
        for p in points:
            where = f"point {p.index} ({_describe(p.values)})"
            lockstep(load(list(p.overrides), where), where)
    fp = hashlib.sha256(json.dumps({"experiment": exp_text, "fixed": fixed, "record": record},
                                   sort_keys=True).encode()).hexdigest()[:16]
    desc = str(data.get("description") or "").strip()
    return Study(name=source.rsplit(".", 1)[0], source=source, experiment=exp_name, fixed=tuple(fixed),
                 axes=tuple(axes), points=tuple(points), record=record, bounds=bounds, description=desc,
                 fingerprint=fp)


def _describe(values: dict[str, Any]) -> str:
    return ", ".join(f"{k}={v}" for k, v in values.items())
