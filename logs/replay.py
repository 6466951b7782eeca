"""``hil replay LOG.mcap``: what a recording says, as text, JSON, CSV, plots, CAN exports or bus traffic.

- ``load(path)`` reads every readable message (logs/reader.py: a cut or
  damaged file gives what it has, and says what it lost) into numpy arrays
  per topic (``Replay``).
- ``summarize(rep)`` -> a JSON-able dict: duration, topics with counts and
  rates, events and faults, E2E statistics (re-classified from the recorded
  raw frames with drivers/e2e.py, and the runtime's own last counters), loop
  timing percentiles, the experiment's acceptance metrics (logs/metrics.py,
  on the 12 Hz zero-phase low-pass of the force), and the file's health.
  ``format_summary`` renders it as text.
- ``write_csv(rep, dir)``: one CSV per topic, time column ``t [s]`` from the
  first message, named columns with units.
- ``write_plots(rep, dir)``: force and position against their setpoints in
  experiment time (the paper's Figs 7-10), and timing histograms.
- ``logs.canio.export_frames`` for .asc/.blf/.log; ``replay_to_bus`` sends
  the frames onto a python-can bus at their recorded timing.

``main(args)`` is the CLI (``hil replay`` or ``python -m hybrid_hil.logs.replay``);
it exits 2 (bad input, as every ``hil`` command) when the file is missing or nothing at all
could be read.

This module knows recordings, not experiments: rebuilding the run's
experiment from the attached config and choosing the paper's metric family
are the application's (hil/replay.py passes them in as ``ReplayHooks``).
Without hooks (``python -m hybrid_hil.logs.replay``) the summary has no
experiment time and generic tracking metrics.
"""
from __future__ import annotations

import argparse
import csv
import json
import math
import os
import sys
import time
from dataclasses import dataclass, field
from collections.abc import Mapping
from typing import Any, Callable, Iterable

import numpy as np

from hybrid_hil.drivers.errors import HilError
from hybrid_hil.logs import metrics, peg_replay, ros2
from hybrid_hil.logs.columns import KeyColumns
from hybrid_hil.logs.reader import LogReader, ReadReport
from hybrid_hil.logs.topics import FIELDS, METADATA_NAME, TOPICS

AXES = ("X", "Y", "Z", "RX", "RY", "RZ")
JOINT_UNITS = {"q1": ("rad", "rad/s", "N*m"), "q2": ("m", "m/s", "N")}
"""The arm of the experiments: q1 revolute, q2 prismatic (drivers/arm.py)."""


class ReplayError(HilError, ValueError):
    """A request replay cannot serve (one line)."""


@dataclass(frozen=True)
class ReplayHooks:
    """What replay needs from the application, passed in from above (logs/ never imports hil).

    ``experiment(config_text, file_name, overrides)`` rebuilds the run's
    experiment (an object with ``name``, ``rate_hz``, ``settle_s``,
    ``duration_s``, ``frame.origin``) or raises; ``metric_family(experiment)``
    returns ``(family, params)`` for ``logs.metrics.summarize``."""

    experiment: Callable[[str, str, list[str]], Any] | None = None
    metric_family: Callable[[Any], tuple[str | None, dict[str, Any]]] | None = None
    overrides: Callable[[str], list[str]] | None = None
    """The recorded ``overrides`` metadata value -> the override list (the application's encoding)."""


def _split_overrides(text: str) -> list[str]:
    """Without the application's decoder: the old space-joined form."""
    return [o for o in text.split(" ") if o]


@dataclass
class Replay:
    """A recording loaded for analysis.  Times: ns as recorded; ``t0_ns`` is the first message."""

    path: str
    report: ReadReport
    metadata: dict[str, dict[str, str]]
    attachments: dict[str, bytes]
    messages: Mapping[str, list[tuple[int, Any]]]
    """key (or foreign topic name) -> [(log_time_ns, payload), ...] in file order (``Messages``: built on
    first use from ``columns``)."""
    types: dict[str, str]
    topics: dict[str, str]
    t0_ns: int = 0
    experiment: Any = None
    """hil.experiment.Experiment rebuilt from the attached config, when that works."""
    experiment_error: str | None = None
    arrays: dict[str, dict[str, np.ndarray]] = field(default_factory=dict)
    hooks: ReplayHooks = field(default_factory=ReplayHooks)
    columns: dict[str, KeyColumns] = field(default_factory=dict)
    """key -> its messages as columns (logs/columns.py); empty when ``messages`` was given as lists."""

    @property
    def run(self) -> dict[str, str]:
        return self.metadata.get(METADATA_NAME, {})

    def t_ns(self, key: str) -> np.ndarray:
        """``key``'s log times, ns (int64)."""
        c = self.columns.get(key)
        if c is not None:
            return c.t.astype(np.int64)
        return np.array([m[0] for m in self.messages.get(key, ())], dtype=np.int64)

    def t(self, key: str) -> np.ndarray:
        """Seconds from the first message of the file, for ``key``'s messages."""
        c = self.columns.get(key)
        if c is not None:
            return (c.t.astype(np.int64) - np.int64(self.t0_ns)) / 1e9
        return np.array([m[0] - self.t0_ns for m in self.messages.get(key, ())], dtype=np.int64) / 1e9


def load(path: str | os.PathLike, topics: Iterable[str] | None = None, hooks: ReplayHooks | None = None) -> Replay:
    r = LogReader(path, topics=topics)
    cols = r.collect_columns()
    types = {k: ty for k, (ty, _) in r.group_types.items()}
    names = {k: topic for k, (_, topic) in r.group_types.items()}
    rep = Replay(os.fspath(path), r.report, r.metadata, r.attachments, Messages(cols), types, names,
                 t0_ns=r.report.first_time or 0, columns=cols)
    rep.hooks = hooks or ReplayHooks()
    rep.experiment, rep.experiment_error = _experiment(rep)
    rep.arrays = _arrays(rep)
    return rep


class Messages(Mapping):
    """``Replay.messages`` over the columns: a key's ``[(log_time_ns, payload), ...]`` is built the first
    time it is asked for (logs/columns.KeyColumns.rows: ``LogReader.collect``'s list), never for the summary."""

    def __init__(self, columns: dict[str, KeyColumns]) -> None:
        self._cols = columns

    def __getitem__(self, key: str) -> list[tuple[int, Any]]:
        return self._cols[key].rows()

    def __contains__(self, key: object) -> bool:
        return key in self._cols

    def __iter__(self):
        return iter(self._cols)

    def __len__(self) -> int:
        return len(self._cols)


def _experiment(rep: Replay) -> tuple[Any, str | None]:
    """Rebuild the Experiment from the attached config and the recorded overrides (None if not possible)."""
    text = rep.attachments.get("config.yaml")
    if text is None:
        return None, "no config.yaml attachment"
    experiment_from_text = rep.hooks.experiment
    if experiment_from_text is None:
        return None, "no experiment loader given (run as `hil replay` to rebuild the experiment)"
    overrides_from_metadata = rep.hooks.overrides or _split_overrides
    run = rep.run
    try:
        overrides = overrides_from_metadata(run.get("overrides", ""))
        return experiment_from_text(text.decode(), f"{run.get('experiment', 'experiment')}.yaml", overrides), None
    except Exception as exc:  # a config this version cannot read: replay without it
        return None, f"attached config does not load: {str(exc).splitlines()[0] if str(exc) else type(exc).__name__}"


def _stack(rows: list, n: int | None = None) -> np.ndarray:
    if not rows:
        return np.zeros((0, n or 0))
    lengths = set(map(len, rows))
    if len(lengths) == 1:     # the usual case: one width, a rectangular array at once
        return np.array(rows, dtype=float).reshape(len(rows), lengths.pop())
    width = max(lengths)
    out = np.full((len(rows), width), np.nan)
    for i, r in enumerate(rows):
        out[i, :len(r)] = r
    return out


_CONTROLLER = ("S", "x_d", "f_d", "x", "f", "x_e", "f_e", "tau_p", "tau_f", "tau")
_TIMING = ("tick", "period_ns", "lateness_ns", "compute_ns", "sync_to_cmd_ns", "missed_frames", "late_frames")


def _arrays(rep: Replay) -> dict[str, dict[str, np.ndarray]]:
    """Per-topic arrays for the summary and plots: from the columns where a key's messages are all of one
    layout (no tuple per message), else from the decoded tuples; the same arrays either way."""
    out: dict[str, dict[str, np.ndarray]] = {}
    slow = set()
    for key in ("controller", "timing", "wrench", "gauges", "joint_states", "joint_commands", "sim_truth"):
        if key not in rep.messages:
            continue
        d = _arrays_of_columns(rep, key)
        if d is None:
            slow.add(key)
        else:
            out[key] = d
    if slow:
        out.update(_arrays_from_rows(rep, slow))
    return {k: out[k] for k in ("controller", "timing", "wrench", "gauges", "joint_states", "joint_commands",
                                "sim_truth") if k in out}


def _mat(c: KeyColumns, j: int | None, width: int | None = None, dtype: Any = float) -> np.ndarray | None:
    """The payload's sequence item ``j`` as ``_stack`` makes it (None: not a sequence of values)."""
    tree = c.shape.tree if j is None else c.shape.tree[j] if type(c.shape.tree) is tuple and j < len(c.shape.tree) \
        else None
    if type(tree) is not tuple and tree != ("c", ()):
        return None
    a = c.element(j, dtype)
    if a is None or a.ndim != 2 or (width is not None and a.shape[1] != width):
        return None
    return a


def _arrays_of_columns(rep: Replay, key: str) -> dict[str, np.ndarray] | None:
    """``_arrays_from_rows`` for one key, straight from its columns; None where they cannot serve."""
    c = rep.columns.get(key)
    if c is None or not c.uniform or c.shape.tree is None:
        return None
    if key == "controller":
        tick = c.element(0, np.int64) if isinstance(c.shape.tree[0], int) else None
        cols = [_mat(c, j) for j in range(1, len(_CONTROLLER) + 1)]
        if tick is None or any(a is None for a in cols) or len(c.shape.tree) != len(_CONTROLLER) + 1:
            return None
        d = {"t": rep.t(key), "tick": tick, **dict(zip(_CONTROLLER, cols))}
        exp = rep.experiment
        if exp is not None:
            settle_ticks = round(exp.settle_s * exp.rate_hz)
            d["t_exp"] = (d["tick"] - settle_ticks) / exp.rate_hz
        return d
    if key == "timing":
        a = _mat(c, None, 7, np.int64)
        return None if a is None else {"t": rep.t(key), **{k: a[:, i] for i, k in enumerate(_TIMING)}}
    if key == "wrench":
        a = _mat(c, None, 6)
        return None if a is None else {"t": rep.t(key), "w": a}
    if key == "gauges":
        a = _mat(c, None)
        return None if a is None else {"t": rep.t(key), "counts": a}
    if key in ("joint_states", "joint_commands"):
        cols = [_mat(c, j) for j in (1, 2, 3)]
        if any(a is None for a in cols) or len(c.shape.tree) != 4:
            return None
        return {"t": rep.t(key), "names": np.array(c.row(-1)[0]), "position": cols[0], "velocity": cols[1],
                "effort": cols[2]}
    if key == "sim_truth":
        tree = c.shape.tree
        cols = [_mat(c, 0, 6), _mat(c, 1), _mat(c, 2), _mat(c, 3)]
        if any(a is None for a in cols) or len(tree) != 6 or not isinstance(tree[4], int) \
                or not isinstance(tree[5], int):
            return None
        return {"t": rep.t(key), "t_ns": rep.t_ns(key), "w": cols[0], "position": cols[1], "velocity": cols[2],
                "effort": cols[3], "surface": c.element(4, float), "contact": c.element(5, bool)}
    return None


def _arrays_from_rows(rep: Replay, keys: set[str]) -> dict[str, dict[str, np.ndarray]]:
    """``_arrays`` from the decoded tuples (keys whose messages are not all of one layout)."""
    out: dict[str, dict[str, np.ndarray]] = {}
    m = {k: rep.messages[k] for k in keys}
    if "controller" in m:
        rows = [p for _, p in m["controller"]]
        d = {"t": rep.t("controller"), "tick": np.array([p[0] for p in rows], dtype=np.int64)}
        for j, name in enumerate(("S", "x_d", "f_d", "x", "f", "x_e", "f_e", "tau_p", "tau_f", "tau"), start=1):
            d[name] = _stack([p[j] for p in rows])
        exp = rep.experiment
        if exp is not None:
            settle_ticks = round(exp.settle_s * exp.rate_hz)
            d["t_exp"] = (d["tick"] - settle_ticks) / exp.rate_hz
        out["controller"] = d
    if "timing" in m:
        a = np.array([p for _, p in m["timing"]], dtype=np.int64).reshape(-1, 7)
        out["timing"] = {"t": rep.t("timing"), "tick": a[:, 0], "period_ns": a[:, 1], "lateness_ns": a[:, 2],
                         "compute_ns": a[:, 3], "sync_to_cmd_ns": a[:, 4], "missed_frames": a[:, 5],
                         "late_frames": a[:, 6]}
    if "wrench" in m:
        out["wrench"] = {"t": rep.t("wrench"), "w": np.array([p for _, p in m["wrench"]], dtype=float).reshape(-1, 6)}
    if "gauges" in m:
        out["gauges"] = {"t": rep.t("gauges"), "counts": _stack([p for _, p in m["gauges"]])}
    for key in ("joint_states", "joint_commands"):
        if key in m:
            rows = [p for _, p in m[key]]
            out[key] = {"t": rep.t(key), "names": np.array(rows[-1][0]), "position": _stack([p[1] for p in rows]),
                        "velocity": _stack([p[2] for p in rows]), "effort": _stack([p[3] for p in rows])}
    if "sim_truth" in m:
        rows = [p for _, p in m["sim_truth"]]
        out["sim_truth"] = {"t": rep.t("sim_truth"), "t_ns": np.array([t for t, _ in m["sim_truth"]], dtype=np.int64),
                            "w": np.array([p[0] for p in rows], dtype=float).reshape(-1, 6),
                            "position": _stack([p[1] for p in rows]), "velocity": _stack([p[2] for p in rows]),
                            "effort": _stack([p[3] for p in rows]),
                            "surface": np.array([p[4] for p in rows], dtype=float),
                            "contact": np.array([bool(p[5]) for p in rows])}
    return out


# -- summary --------------------------------------------------------------------

def _pcts(values: np.ndarray, scale: float = 1.0) -> dict[str, float]:
    if values.size == 0:
        return {}
    v = values.astype(float) * scale
    return {"min": float(v.min()), "p50": float(np.percentile(v, 50)), "p99": float(np.percentile(v, 99)),
            "p99.9": float(np.percentile(v, 99.9)), "max": float(v.max())}


def e2e_from_frames(rep: Replay) -> dict[str, dict[str, dict[str, int]]]:
    """Re-classify every recorded frame of the bus contract with an E2E receiver, per direction.

    Per CAN id at once (``_classify_all``): the CRC over the frames' byte columns and the counter steps;
    a stream that is not simply every frame in sequence goes through ``E2EReceiver.classify`` frame by
    frame.  The same counts as classifying each frame in file order (classic frames, then CAN FD)."""
    try:
        from hybrid_hil.drivers.contract import load_contract
        from hybrid_hil.drivers.e2e import E2EReceiver
    except ImportError:  # pragma: no cover
        return {}
    contract = load_contract()
    out: dict[str, dict[str, dict[str, int]]] = {}
    for direction in ("rx", "tx"):   # classic frames, and CAN FD frames (the contract's FD cycle, --fd)
        streams = [f for f in (_frame_arrays(rep, f"can_{direction}"), _frame_arrays(rep, f"canfd_{direction}"))
                   if f is not None]
        if not streams:
            continue
        width = max(f[4].shape[1] for f in streams)
        ids = np.concatenate([f[0] for f in streams])
        skip = np.concatenate([f[1] | f[2] | f[3] for f in streams])
        data = np.concatenate([np.pad(f[4], ((0, 0), (0, width - f[4].shape[1]))) for f in streams])
        lens = np.concatenate([f[5] for f in streams])
        keep = np.flatnonzero(~skip)
        ids, data, lens = ids[keep], data[keep], lens[keep]
        receivers: dict[int, Any] = {}
        unknown = 0
        for cid in np.unique(ids).tolist():
            sel = np.flatnonzero(ids == cid)
            codec = contract.by_id.get(cid)
            if codec is None:
                unknown += int(sel.size)
                continue
            rx = receivers[cid] = E2EReceiver(codec)
            _classify_all(rx, codec, data[sel], lens[sel])
        if receivers or unknown:
            d = {contract.by_id[cid].name: r.as_dict() for cid, r in sorted(receivers.items())}
            if unknown:
                d["unknown_ids"] = {"frames": unknown}
            out[direction] = d
    return out


def _frame_arrays(rep: Replay, key: str) -> tuple[np.ndarray, ...] | None:
    """(id, is_rtr, is_extended, is_error, data (n, w) uint8, data length) of a frame topic, or None."""
    if key not in rep.messages:
        return None
    c = rep.columns.get(key)
    f = c.frames() if c is not None else None
    if f is not None:
        return f
    rows = rep.messages[key]
    if key.startswith("canfd_"):
        frames = [(cid, False, ext, err, data) for _, (cid, ext, err, _brs, _esi, data) in rows]
    else:
        frames = [(cid, rtr, ext, err, data) for _, (cid, rtr, ext, err, _dlc, data) in rows]
    width = max([2] + [len(x[4]) for x in frames])
    buf = np.zeros((len(frames), width), dtype=np.uint8)
    for i, x in enumerate(frames):
        buf[i, :len(x[4])] = np.frombuffer(x[4], dtype=np.uint8)
    return (np.array([x[0] for x in frames], dtype=np.int64), np.array([bool(x[1]) for x in frames], dtype=bool),
            np.array([bool(x[2]) for x in frames], dtype=bool), np.array([bool(x[3]) for x in frames], dtype=bool),
            buf, np.array([len(x[4]) for x in frames], dtype=np.int64))


def _classify_all(rx: Any, codec: Any, data: np.ndarray, lens: np.ndarray) -> None:
    """``rx.classify`` of every frame (rows of ``data``, ``lens`` bytes each), in order, counted at once when
    the frames that pass the CRC run in sequence (every counter step 1: all OK, none lost), else one by one."""
    from hybrid_hil.drivers.e2e import CRC_TABLE, FrameStatus, crc8_prefix
    n = codec.length
    good = lens == n
    if n >= 2 and good.any():
        sub = data[good]
        reg = np.full(sub.shape[0], crc8_prefix(codec.data_id), dtype=np.uint8)
        table = np.array(CRC_TABLE, dtype=np.uint8)
        for i in range(1, n):
            reg = table[reg ^ sub[:, i]]
        counter = sub[:, 1] & 15
        valid = (counter != 15) & (reg == sub[:, 0])
        steps = np.diff(counter[valid].astype(np.int64)) % 15
        if not steps.size or bool(np.all(steps == 1)):
            rx.counts[FrameStatus.OK] += int(np.count_nonzero(valid))
            rx.counts[FrameStatus.CORRUPT] += int(valid.size - np.count_nonzero(valid))
            rx.counts[FrameStatus.WRONG_LENGTH] += int(lens.size - valid.size)
            return
    elif not good.any():
        rx.counts[FrameStatus.WRONG_LENGTH] += int(lens.size)
        return
    for row, k in zip(data, lens.tolist()):
        rx.classify(row[:k].tobytes())


def _runtime_diagnostics(rep: Replay) -> dict[str, dict[str, str]]:
    """The last /diagnostics message: status name -> {key: value}."""
    diag = rep.messages.get("diagnostics")
    if not diag:
        return {}
    return {st[1]: dict(st[4]) for st in diag[-1][1]}


def _events(rep: Replay) -> list[dict[str, Any]]:
    return [{"t_s": (t - rep.t0_ns) / 1e9, "level": ros2.LEVEL_NAMES.get(p[0], str(p[0])), "name": p[1],
             "msg": p[2]} for t, p in rep.messages.get("events", ())]


def run_metrics(rep: Replay) -> dict[str, Any]:
    """The experiment's acceptance metrics (logs/metrics.py) from the controller state, in experiment time."""
    c = rep.arrays.get("controller")
    if c is None or c["tick"].size < 10 or peg_replay.is_task_run(rep):
        return {}       # (a task run's metrics: peg_replay.summary, the summary's "task")
    exp = rep.experiment
    t = c.get("t_exp")
    if t is None:  # no experiment: time from the first cycle, no settle known
        t = c["t"] - c["t"][0]
    contact = None
    truth = rep.arrays.get("sim_truth")
    if truth is not None and truth["t_ns"].size:
        t_ns = rep.t_ns("controller")
        i = np.clip(np.searchsorted(truth["t_ns"], t_ns, side="right") - 1, 0, truth["t_ns"].size - 1)
        contact = truth["contact"][i]
    f, fd, x, xd = c["f"], c["f_d"], c["x"], c["x_d"]
    if f.shape[1] < 2:
        return {}
    run = metrics.RunArrays(t=t, force_x=f[:, 0], force_x_d=fd[:, 0], pos_y=x[:, -1], pos_y_d=xd[:, -1],
                            contact=contact)
    family, params = (None, {})
    if exp is not None and rep.hooks.metric_family is not None:
        family, params = rep.hooks.metric_family(exp)
    out: dict[str, Any] = {"family": family}
    try:
        if family is None:
            m0 = t >= 0.0
            out["force_rms_err_N"] = metrics.tracking_rms(t, run.force_x, run.force_x_d, 0.0 if m0.any() else None)
            out["pos_rms_err_m"] = metrics.tracking_rms(t, run.pos_y, run.pos_y_d, 0.0 if m0.any() else None)
        else:
            windows: dict = {}
            out.update(metrics.summarize(family, run, windows=windows, **params))
            out["windows"] = windows
    except metrics.MetricError as exc:
        out["error"] = str(exc)
    return out


def _count_span(rep: Replay, key: str) -> tuple[int, int, int]:
    """(messages, first log time, last log time) of a key, file order (ints, ns)."""
    c = rep.columns.get(key)
    if c is not None:
        return c.n, int(c.t[0]), int(c.t[-1])
    msgs = rep.messages[key]
    return len(msgs), msgs[0][0], msgs[-1][0]


def summarize(rep: Replay) -> dict[str, Any]:
    """Everything ``hil replay`` reports, as a JSON-able dict."""
    r = rep.report
    span = ((r.last_time - r.first_time) / 1e9) if r.first_time is not None and r.last_time is not None else 0.0
    topics = {}
    for k in rep.messages:
        n, first, last = _count_span(rep, k)
        dur = (last - first) / 1e9 if n > 1 else 0.0
        topics[rep.topics[k]] = {"key": k if k in TOPICS else None, "type": rep.types[k], "count": n,
                                 "rate_hz": (n - 1) / dur if dur > 0 else 0.0}
    events = _events(rep)
    timing: dict[str, Any] = {}
    ta = rep.arrays.get("timing")
    if ta is not None and ta["tick"].size:
        timing = {"cycles": int(ta["tick"].size),
                  "period_us": _pcts(ta["period_ns"][1:], 1e-3), "lateness_us": _pcts(ta["lateness_ns"], 1e-3),
                  "compute_us": _pcts(ta["compute_ns"], 1e-3), "sync_to_cmd_us": _pcts(ta["sync_to_cmd_ns"], 1e-3),
                  "missed_frames": int(ta["missed_frames"].sum()), "late_frames": int(ta["late_frames"].sum()),
                  "tick_gaps": int(np.count_nonzero(np.diff(ta["tick"]) != 1)) if ta["tick"].size > 1 else 0}
    health = {"complete": r.complete, "footer": r.footer, "clean_close": r.clean_close, "messages": r.messages,
              "lost_bytes": r.lost_bytes, "corrupt_chunks": r.corrupt_chunks, "undecodable": r.undecodable,
              "text": r.text()}
    closing = rep.metadata.get(METADATA_NAME + ".close")
    exp = rep.experiment
    return {
        "file": rep.path,
        "run": dict(rep.run),
        "experiment": None if exp is None else {"name": exp.name, "rate_hz": exp.rate_hz, "settle_s": exp.settle_s,
                                                "duration_s": exp.duration_s},
        "experiment_error": rep.experiment_error,
        "attachments": sorted(rep.attachments),
        "duration_s": span,
        "topics": topics,
        "events": events,
        "faults": sum(1 for e in events if e["level"] in ("WARN", "ERROR", "FATAL")),
        "e2e": {"from_frames": e2e_from_frames(rep), "runtime": _runtime_diagnostics(rep)},
        "timing": timing,
        "metrics": run_metrics(rep),
        "task": peg_replay.summary(rep),
        "recorder": closing,
        "read": health,
    }


def _fmt(v: Any) -> str:
    if isinstance(v, float):
        return f"{v:.4g}"
    return str(v)


def format_summary(s: dict[str, Any]) -> str:
    out = [f"{s['file']}"]
    run = s["run"]
    if run:
        out.append(f"  run: {run.get('experiment', '?')}  version {run.get('version', '?')}  "
                   f"commit {run.get('git_commit', '?')}  started {run.get('start_time_utc', '?')}")
    if s.get("experiment_error"):
        out.append(f"  experiment: {s['experiment_error']}")
    out.append(f"  duration {s['duration_s']:.3f} s, attachments: {', '.join(s['attachments']) or 'none'}")
    out.append("  topics:")
    for name, t in sorted(s["topics"].items()):
        out.append(f"    {name:24s} {t['type']:38s} {t['count']:8d}  {t['rate_hz']:8.1f} Hz")
    if s["metrics"]:
        out.append(f"  metrics ({s['metrics'].get('family') or 'generic'}):")
        win = s["metrics"].get("windows") or {}
        for k, v in s["metrics"].items():
            if k not in ("family", "windows"):
                at = f"  over [{win[k][0]:.4g}, {win[k][1]:.4g}] s" if k in win else ""
                out.append(f"    {k:28s} {_fmt(v)}{at}")
    if s["timing"]:
        tm = s["timing"]
        out.append(f"  timing ({tm['cycles']} cycles, missed frames {tm['missed_frames']}, "
                   f"late frames {tm['late_frames']}, tick gaps {tm['tick_gaps']}):")
        for k in ("period_us", "lateness_us", "compute_us", "sync_to_cmd_us"):
            p = tm.get(k) or {}
            if p:
                out.append(f"    {k:16s} p50 {p['p50']:9.1f}  p99 {p['p99']:9.1f}  p99.9 {p['p99.9']:9.1f}  "
                           f"max {p['max']:9.1f}")
    e2e = s["e2e"]["from_frames"]
    if e2e:
        out.append("  E2E (recorded frames re-checked):")
        for direction, d in e2e.items():
            for name, c in d.items():
                bad = {k: v for k, v in c.items() if k != "ok" and v}
                out.append(f"    {direction} {name:16s} ok {c.get('ok', c.get('frames', 0)):7d}"
                           + ("  " + "  ".join(f"{k} {v}" for k, v in bad.items()) if bad else ""))
    out.extend(peg_replay.format_lines(s.get("task") or {}))
    out.append(f"  events: {len(s['events'])} ({s['faults']} warnings/faults)")
    for e in s["events"][:50]:
        out.append(f"    {e['t_s']:9.3f} s  {e['level']:5s} {e['name']}: {e['msg']}")
    if len(s["events"]) > 50:
        out.append(f"    ... {len(s['events']) - 50} more")
    if s.get("recorder"):
        rc = s["recorder"]
        out.append(f"  recorder: written {rc.get('written')}, dropped {rc.get('dropped')}, "
                   f"queue high water {rc.get('queue_high_water')}/{rc.get('queue_capacity')}")
    out.append("  file: " + s["read"]["text"].split("\n", 1)[-1].strip().replace("\n  ", "; "))
    return "\n".join(out)


# -- CSV ------------------------------------------------------------------------

def _axes(n: int) -> tuple[str, ...]:
    return AXES[:n] if n <= len(AXES) else tuple(str(i) for i in range(n))


def _joint_cols(names: Iterable[str], what: int, prefix: str) -> list[str]:
    return [f"{prefix}_{nm} [{JOINT_UNITS.get(nm, ('', '', ''))[what]}]".replace(" []", "") for nm in names]


def _csv_rows(rep: Replay, key: str) -> tuple[list[str], list[list[Any]]] | None:
    msgs = rep.messages[key]
    t = [(tt - rep.t0_ns) / 1e9 for tt, _ in msgs]
    typ = rep.types[key]
    if typ == "can_msgs/msg/Frame":
        return (["t [s]", "id", "is_rtr", "is_extended", "is_error", "dlc", "data [hex]"],
                [[ti, f"0x{p[0]:X}", int(p[1]), int(p[2]), int(p[3]), p[4], p[5].hex()] for ti, (_, p) in zip(t, msgs)])
    if typ == "sensor_msgs/msg/JointState":
        names = list(msgs[-1][1][0])
        np_, nv, ne = (max(len(p[i]) for _, p in msgs) for i in (1, 2, 3))
        head = ["t [s]"] + _joint_cols(names[:np_], 0, "position") + _joint_cols(names[:nv], 1, "velocity") \
            + _joint_cols(names[:ne], 2, "effort")
        return head, [[ti, *p[1], *p[2], *p[3]] for ti, (_, p) in zip(t, msgs)]
    if typ == "geometry_msgs/msg/WrenchStamped":
        return ["t [s]", *FIELDS[typ]], [[ti, *p] for ti, (_, p) in zip(t, msgs)]
    if typ == "hil_msgs/msg/GaugeCounts":
        n = max(len(p) for _, p in msgs)
        return ["t [s]"] + [f"g{i + 1} [counts]" for i in range(n)], [[ti, *p] for ti, (_, p) in zip(t, msgs)]
    if typ == "hil_msgs/msg/ControllerState":
        first = msgs[0][1]
        n, nj = len(first[1]), len(first[8])
        ax = _axes(n)
        joints = [f"q{i + 1}" for i in range(nj)]
        head = ["t [s]"]
        exp = rep.experiment
        if exp is not None:
            head.append("t_exp [s]")
        head.append("tick")
        for name, unit in (("S", ""), ("x_d", "m"), ("f_d", "N"), ("x", "m"), ("f", "N"), ("x_e", "m"), ("f_e", "N")):
            head += [f"{name}_{a}" + (f" [{unit}]" if unit else "") for a in ax]
        for name in ("tau_p", "tau_f", "tau"):
            head += _joint_cols(joints, 2, name)
        rows = []
        settle = round(exp.settle_s * exp.rate_hz) if exp is not None else 0
        for ti, (_, p) in zip(t, msgs):
            row = [ti] + ([(p[0] - settle) / exp.rate_hz] if exp is not None else []) + [p[0]]
            for arr in p[1:]:
                row += list(arr)
            rows.append(row)
        return head, rows
    if typ == "hil_msgs/msg/LoopTiming":
        return ["t [s]", *FIELDS[typ]], [[ti, *p] for ti, (_, p) in zip(t, msgs)]
    if typ == "rcl_interfaces/msg/Log":
        return (["t [s]", "level", "name", "msg"],
                [[ti, ros2.LEVEL_NAMES.get(p[0], p[0]), p[1], p[2]] for ti, (_, p) in zip(t, msgs)])
    if typ == "diagnostic_msgs/msg/DiagnosticArray":
        rows = []
        for ti, (_, p) in zip(t, msgs):
            for level, name, message, hw, values in p:
                for k, v in values or (("", ""),):
                    rows.append([ti, name, level, message, hw, k, v])
        return ["t [s]", "status", "level", "message", "hardware_id", "key", "value"], rows
    if typ == "hil_msgs/msg/SimTruth":
        first = msgs[0][1]
        joints = [f"q{i + 1}" for i in range(max(len(first[1]), len(first[2]), len(first[3])))]
        head = (["t [s]", "fx [N]", "fy [N]", "fz [N]", "mx [N*m]", "my [N*m]", "mz [N*m]"]
                + _joint_cols(joints[:len(first[1])], 0, "position") + _joint_cols(joints[:len(first[2])], 1, "velocity")
                + _joint_cols(joints[:len(first[3])], 2, "effort") + ["surface_x [m]", "contact"])
        return head, [[ti, *p[0], *p[1], *p[2], *p[3], p[4], int(p[5])] for ti, (_, p) in zip(t, msgs)]
    if typ == "hil_msgs/msg/WrenchReference":
        return (["t [s]", "label", "fx [N]", "fy [N]", "fz [N]", "mx [N*m]", "my [N*m]", "mz [N*m]"],
                [[ti, p[0], *p[1]] for ti, (_, p) in zip(t, msgs)])
    if typ == "hil_msgs/msg/TaskState":
        return ["t [s]", "tick", "phase", "name"], [[ti, *p] for ti, (_, p) in zip(t, msgs)]
    if typ == "hil_msgs/msg/PegTruth":
        return (["t [s]", "tip_x [m]", "tip_y [m]", "angle [rad]", "depth [m]", "lateral [m]", "tilt [rad]",
                 "contacts", "wall_penetration [m]", "normal_force [N]", "contact_force [N]"],
                [[ti, *p[0], *p[1:]] for ti, (_, p) in zip(t, msgs)])
    return None


def write_csv(rep: Replay, out_dir: str | os.PathLike) -> list[str]:
    """One CSV per topic (named after its key); foreign topics are skipped.  Returns the paths."""
    os.makedirs(out_dir, exist_ok=True)
    written = []
    for key in rep.messages:
        table = _csv_rows(rep, key)
        if table is None:
            continue
        head, rows = table
        path = os.path.join(os.fspath(out_dir), f"{key.strip('/').replace('/', '_')}.csv")
        with open(path, "w", newline="") as f:
            w = csv.writer(f)
            w.writerow(head)
            w.writerows(rows)
        written.append(path)
    return written


# -- plots ----------------------------------------------------------------------

def write_plots(rep: Replay, out_dir: str | os.PathLike, figures: list | None = None) -> list[str]:
    """PNGs: force.png and position.png against setpoints (Figs 7-10 style), timing.png histograms.

    Sampled signals are drawn as steps (a value holds until the next sample:
    at 10 Hz a setpoint step is a step, not a ramp).  The force's 12 Hz
    zero-phase low-pass is drawn when the rate is above 24 Hz; at or below
    it the sampled signal has nothing above 12 Hz and the line is the signal
    itself (said in the legend).  In lockstep the wake-up lateness panel says
    why it has nothing (the simulated clock starts every cycle on time) and
    the per-cycle compute time is plotted against the cycle instead.
    ``figures``: a list to receive the matplotlib figures, left open (tests).
    """
    try:
        import matplotlib
        matplotlib.use("Agg")
        import matplotlib.pyplot as plt
        from matplotlib.ticker import FuncFormatter, NullFormatter
    except ImportError:
        raise ReplayError("--plot needs matplotlib (pip install hybrid-hil[plot])") from None
    os.makedirs(out_dir, exist_ok=True)
    written: list[str] = []

    def save(fig: Any, name: str) -> None:
        p = os.path.join(os.fspath(out_dir), name)
        fig.savefig(p, dpi=120)
        if figures is None:
            plt.close(fig)
        else:
            figures.append(fig)
        written.append(p)

    c = rep.arrays.get("controller")
    name = rep.run.get("experiment", os.path.basename(rep.path))
    steps = {"drawstyle": "steps-post"}
    if c is not None and c["tick"].size >= 2:
        t = c.get("t_exp", c["t"])
        xlabel = "t [s] (experiment time)" if "t_exp" in c else "t [s] from the first message"
        n = c["f"].shape[1]
        sel = c["S"][-1] if c["S"].size else np.ones(n)
        fs = 1.0 / float(np.median(np.diff(t))) if t.size > 1 and np.median(np.diff(t)) > 0 else 0.0
        # force: the force-controlled axes (S = 1), raw and 12 Hz zero-phase low-pass, with F_d
        nf = max(1, int(np.sum(sel > 0.5)))
        fig, axs = plt.subplots(nf, 1, figsize=(8, 3.2 * nf), squeeze=False)
        row = 0
        for i in range(n):
            if sel[i] <= 0.5:
                continue
            ax = axs[row][0]
            row += 1
            ax.plot(t, c["f"][:, i], color="0.75", lw=0.6, label=f"sensed C-{_axes(n)[i]} force (raw)", **steps)
            if fs > 24.0 and t.size > 12:
                ax.plot(t, metrics.lowpass_zero_phase(c["f"][:, i], fs, 12.0), color="C0", lw=1.4,
                        label="sensed, 12 Hz zero-phase low-pass")
            else:
                ax.plot(t, c["f"][:, i], color="C0", lw=1.4, label=f"sensed; at {fs:.3g} Hz nothing above 12 Hz: "
                                                                   "no low-pass needed", **steps)
            ax.plot(t, c["f_d"][:, i], color="k", lw=1.0, ls="--", label="setpoint F_d", **steps)
            ax.set_ylabel(f"C-{_axes(n)[i]} force [N]")
            ax.grid(alpha=0.3)
            ax.legend(loc="best", fontsize=8)
        axs[-1][0].set_xlabel(xlabel)
        axs[0][0].set_title(f"{name}: force")
        fig.tight_layout()
        save(fig, "force.png")
        # position: every axis against its setpoint (position-controlled ones are the tracked ones)
        fig, axs = plt.subplots(n, 1, figsize=(8, 2.8 * n), squeeze=False, sharex=True)
        truth = rep.arrays.get("sim_truth")
        for i in range(n):
            ax = axs[i][0]
            ax.plot(t, c["x"][:, i] * 1e3, color="C1", lw=1.2, label=f"C-{_axes(n)[i]} position", **steps)
            if sel[i] <= 0.5:
                ax.plot(t, c["x_d"][:, i] * 1e3, color="k", lw=1.0, ls="--", label="setpoint X_d", **steps)
            if i == 0 and truth is not None and truth["surface"].size and "t_exp" in c:
                # the surface plane, base x -> {C} x (same orientation; origin x from the config)
                ox = float(rep.experiment.frame.origin[0]) if rep.experiment is not None else 0.0
                tt = _truth_time(rep, truth)
                ax.plot(tt, (truth["surface"] - ox) * 1e3, color="C2", lw=0.8, ls=":", label="surface (truth)",
                        **steps)
            ax.set_ylabel(f"C-{_axes(n)[i]} [mm]" + (" (force ctl)" if sel[i] > 0.5 else ""))
            ax.ticklabel_format(axis="y", useOffset=False)
            ax.grid(alpha=0.3)
            ax.legend(loc="best", fontsize=8)
        axs[-1][0].set_xlabel(xlabel)
        axs[0][0].set_title(f"{name}: position")
        fig.tight_layout()
        save(fig, "position.png")
    ta = rep.arrays.get("timing")
    if ta is not None and ta["tick"].size >= 2:
        lockstep = rep.run.get("clock") == "lockstep" or not np.any(ta["lateness_ns"])
        counts = FuncFormatter(lambda v, _pos: f"{v:g}")   # 1, 10, 100: not 10^0 or 2x10^0
        fig, axs = plt.subplots(2, 2, figsize=(10, 6))
        for ax, (k, label) in zip(axs.flat, (("period_ns", "period"), ("lateness_ns", "wake-up lateness"),
                                             ("compute_ns", "compute (frames in -> command)"),
                                             ("sync_to_cmd_ns", "SYNC -> command"))):
            if k == "lateness_ns" and lockstep:
                v = ta["compute_ns"] / 1e3
                ax.plot(ta["tick"], v, color="C0", lw=0.5, **steps)
                ax.set_xlabel("cycle")
                ax.set_ylabel("compute [us]")
                ax.set_title("lockstep: no wake-up lateness (the simulated clock starts every cycle on time);\n"
                             "compute time per cycle instead", fontsize=8)
                continue
            v = ta[k][1:] / 1e3 if k == "period_ns" else ta[k] / 1e3
            ax.hist(v, bins=100, color="C0")
            ax.set_yscale("log")
            ax.yaxis.set_major_formatter(counts)
            ax.yaxis.set_minor_formatter(NullFormatter())
            ax.set_ylabel("cycles")
            ax.set_xlabel(f"{label} [us]")
            ax.axvline(float(np.percentile(v, 99)), color="C3", lw=0.8, ls="--", label="p99")
            ax.legend(fontsize=8)
        fig.suptitle(f"{name}: loop timing ({ta['tick'].size} cycles{', lockstep' if lockstep else ''})")
        fig.tight_layout()
        save(fig, "timing.png")
    task_png = peg_replay.plot(rep, out_dir, plt)
    if task_png:
        written.append(task_png)
    return written


def _truth_time(rep: Replay, truth: dict[str, np.ndarray]) -> np.ndarray:
    """Sim-truth samples in experiment time, through the controller's (log time -> t_exp) mapping."""
    c = rep.arrays["controller"]
    t_ns = rep.t_ns("controller")
    return np.interp(truth["t_ns"].astype(float), t_ns.astype(float), c["t_exp"])


# -- the bus --------------------------------------------------------------------

MIN_SPEED = 1e-3
"""The slowest replay onto a bus (``--speed``): 1 s of the recording in 1000 s."""


def replay_to_bus(path: str | os.PathLike, bus: Any, direction: str = "rx", speed: float = 1.0,
                  should_stop: Callable[[], bool] | None = None, sleep: Callable[[float], None] = time.sleep,
                  clock: Callable[[], float] = time.perf_counter) -> int:
    """Send the recorded frames (default: those the recorder saw arrive) at their recorded spacing.

    ``direction``: "rx" the frames the recorder received, "tx" those it sent,
    "both".  CAN FD frames are sent as CAN FD frames.  A replay that sent an enabled ActuatorCommand
    ends (done, stopped or interrupted) with a zero, disabled one: the device is not left holding the
    recorded torque."""
    from hybrid_hil.logs.canio import FD_FRAME_TYPE, FRAME_TYPES, to_message
    if not (MIN_SPEED <= speed < math.inf):   # (1e-300: sleep() overflowed; inf: no pacing at all)
        raise ReplayError(f"speed: must be finite and >= {MIN_SPEED:g} (1 s of the recording in at most "
                          f"{1 / MIN_SPEED:g} s), got {speed:g}")
    if direction not in ("rx", "tx", "both"):
        raise ReplayError(f"direction: {direction!r} is not one of rx, tx, both")
    import can

    from hybrid_hil.drivers.contract import load_contract
    from hybrid_hil.drivers.e2e import p01_crc
    cmd = load_contract()["ActuatorCommand"]
    n = 0
    start = 0.0
    t_first = None
    enabled = None      # the last ActuatorCommand sent, while it enables the drives
    try:
        for m in LogReader(path):
            if m.msg_type not in FRAME_TYPES or not isinstance(m.data, tuple):
                continue
            is_rx = not m.topic.endswith("/tx")
            if (direction == "rx" and not is_rx) or (direction == "tx" and is_rx):
                continue
            if should_stop is not None and should_stop():
                break
            if t_first is None:
                start, t_first = clock(), m.log_time
            due = start + (m.log_time - t_first) / 1e9 / speed  # from integer ns: no float epoch rounding
            wait = due - clock()
            if wait > 0:
                sleep(wait)
            msg = to_message(m.log_time, m.data, is_rx=is_rx, fd=m.msg_type == FD_FRAME_TYPE)
            bus.send(msg)
            n += 1
            data = bytes(msg.data)
            if (msg.arbitration_id == cmd.frame_id and not msg.is_extended_id and len(data) == 8
                    and data[0] == p01_crc(cmd.data_id, data)):   # (this contract's command, not a CiA 402 PDO)
                enabled = msg if cmd.unpack(data)[0] else None
    finally:
        if enabled is not None:   # the replay commanded torque: it ends with a zero, disabled command (next E2E counter)
            tick = cmd.unpack(bytes(enabled.data))[1]
            bus.send(can.Message(arbitration_id=cmd.frame_id, is_extended_id=False, is_fd=enabled.is_fd,
                                 bitrate_switch=enabled.bitrate_switch,
                                 data=cmd.pack((enabled.data[1] & 0x0F) + 1, 0, tick, 0.0, 0.0)))
    return n


# -- CLI ------------------------------------------------------------------------

def build_parser() -> argparse.ArgumentParser:
    ap = argparse.ArgumentParser(prog="python -m hybrid_hil.logs.replay", description=__doc__.splitlines()[0])
    ap.add_argument("log")
    ap.add_argument("--json", action="store_true")
    ap.add_argument("--plot", metavar="DIR")
    ap.add_argument("--csv", metavar="DIR")
    ap.add_argument("--export", metavar="FILE")
    ap.add_argument("--bus", action="store_true")
    ap.add_argument("--direction", choices=("rx", "tx", "both"), default="rx")
    ap.add_argument("--speed", type=float, default=1.0)
    try:
        from hybrid_hil.drivers.bus import add_bus_arguments
        add_bus_arguments(ap)
    except ImportError:  # pragma: no cover
        pass
    return ap


def main(args: argparse.Namespace | list[str] | None = None, hooks: ReplayHooks | None = None) -> int:
    if args is None or isinstance(args, list):
        args = build_parser().parse_args(args)
    path = args.log
    if not os.path.isfile(path):
        print(f"hil replay: {path}: no such file", file=sys.stderr)
        return 2
    rep = load(path, hooks=hooks)
    r = rep.report
    if r.messages == 0 and not rep.metadata:
        print(f"hil replay: nothing readable in {'; '.join(ln.strip() for ln in r.text().splitlines())}",
              file=sys.stderr)   # one line: the report's facts joined
        return 2
    if not r.complete:
        print(f"hil replay: {r.text()}", file=sys.stderr)
    if getattr(args, "rerun", False):
        print("hil replay: --rerun is not provided by logs/replay.py", file=sys.stderr)
        return 2
    s = summarize(rep)
    if getattr(args, "csv", None):
        for p in write_csv(rep, args.csv):
            print(f"wrote {p}", file=sys.stderr)
    if getattr(args, "plot", None):
        try:
            for p in write_plots(rep, args.plot):
                print(f"wrote {p}", file=sys.stderr)
        except ReplayError as exc:
            print(f"hil replay: {exc}", file=sys.stderr)
            return 2
    if getattr(args, "export", None):
        from hybrid_hil.logs.canio import export_frames
        try:
            n = export_frames(path, args.export)
        except ValueError as exc:
            print(f"hil replay: {exc}", file=sys.stderr)
            return 2
        print(f"wrote {n} frames to {args.export}", file=sys.stderr)
    if getattr(args, "bus", False):
        from hybrid_hil.drivers.bus import BusOpenError, bus_kwargs_from_args, open_bus
        try:
            bus = open_bus(None, **(bus_kwargs_from_args(args) or {}))
        except BusOpenError as exc:
            print(f"hil replay: {exc}", file=sys.stderr)
            return 2
        try:
            n = replay_to_bus(path, bus, direction=getattr(args, "direction", "rx"), speed=getattr(args, "speed", 1.0))
        except KeyboardInterrupt:
            n = -1
        finally:
            bus.shutdown()
        print(f"sent {n} frames" if n >= 0 else "interrupted", file=sys.stderr)
    if args.json:
        print(json.dumps(s, default=_json_default))
    else:
        print(format_summary(s))
    return 0


def _json_default(o: Any) -> Any:
    if isinstance(o, (np.integer,)):
        return int(o)
    if isinstance(o, (np.floating,)):
        f = float(o)
        return f if math.isfinite(f) else None
    if isinstance(o, np.ndarray):
        return o.tolist()
    if isinstance(o, bytes):
        return o.hex()
    raise TypeError(f"not JSON-able: {type(o).__name__}")


if __name__ == "__main__":
    sys.exit(main())
