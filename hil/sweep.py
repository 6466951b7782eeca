"""``hil sweep``: a parameter study, each point a lockstep ``hil run``, on every core or on a Ray cluster.

The study (hil/study.py) expands into points, each a list of ``--set`` overrides,
all validated before anything runs.  A point runs through ``hil run``'s own
code in the worker (``run_point``: its arguments parsed by the CLI's parser,
then ``hil.run.main`` with ``--json``, in-process), so a row's metrics are exactly those of
``hil run --json`` with the row's ``overrides``; nothing of the run is
re-implemented here (the CLI passes its parser in: the sweep does not import
hil/cli.py, which imports it).  This module only distributes points and collects rows:

- locally, a ``ProcessPoolExecutor`` (forkserver, the stack pre-imported) over
  the machine's cores; with ``--ray``, the same function as Ray tasks on a
  cluster (``--ray ADDRESS``) or a local Ray instance, with Ray's scheduling,
  retries (of a worker that dies) and resource accounting;
- every finished point is appended at once to ``points.jsonl`` (the journal,
  exact floats) and ``results.csv``; ``--resume`` skips the points already in
  the journal, so a killed study continues where it stopped; at the end the
  table is also written as ``results.parquet`` and the worst case of each
  metric as ``worst.csv``;
- a point that crashes is a row with status ``failed`` and its error: the
  study goes on.
"""
from __future__ import annotations

import io
import json
import math
import os
import shlex
import signal
import sys
import time
from contextlib import redirect_stderr, redirect_stdout
from pathlib import Path
from typing import Any, Callable, Iterable, Iterator

from hybrid_hil.hil.study import Point, Study, StudyError, load_study, shipped_studies
from hybrid_hil.hil.sweep_table import (CSV_FILE, JOURNAL, PARQUET_FILE, RECORDINGS, STUDY_FILE, Results, metric_columns,
                                        read_rows, worst_cases)

ParseArgs = Callable[[list[str]], Any]   # argv -> argparse.Namespace of the hil command (hil/cli.py's parser)

# ------------------------------------------------------------------------------------- one point
def task_of(study: Study, point: Point, out_dir: Path | None, parse_args: ParseArgs) -> dict[str, Any]:
    """What a worker needs to run one point: plain data (pickles to a process or a Ray task).

    ``parse_args`` is the ``hil`` command's own argument parser (passed in by hil/cli.py):
    the point's ``hil run`` arguments are parsed here, exactly as the command parses them.
    """
    recording = None
    if study.record != "none" and out_dir is not None:
        recording = str((out_dir / RECORDINGS / f"point-{point.index:05d}.mcap").resolve())
    argv = run_argv(study.experiment, point.overrides, recording)
    try:
        args = parse_args(argv)
    except SystemExit:
        raise StudyError(f"{study.source}: point {point.index}: hil {shlex.join(argv)}: not a valid command") from None
    return {"index": point.index, "values": dict(point.values), "args": args,
            "overrides": list(point.overrides), "recording": recording, "record": study.record,
            "bounds": {k: list(v) for k, v in study.bounds.items()}}


def run_argv(experiment: str, overrides: Iterable[str], recording: str | None) -> list[str]:
    """The ``hil`` command line of one point (what a user types to reproduce a row)."""
    argv = ["run", experiment, "--json", "--quiet"]
    for s in overrides:
        argv += ["--set", s]
    argv += ["--out", recording] if recording else ["--no-record"]
    return argv


def check_bounds(values: dict[str, Any], bounds: dict[str, Any]) -> list[str]:
    """The bounds a row misses, as 'metric=value > max' texts (a metric not computed misses its bound)."""
    out = []
    for metric, (lo, hi) in bounds.items():
        v = values.get(metric)
        if not isinstance(v, (int, float)) or isinstance(v, bool) or math.isnan(v):
            out.append(f"{metric} not computed")
        elif v > hi:
            out.append(f"{metric}={v:.4g} > {hi:g}")
        elif v < lo:
            out.append(f"{metric}={v:.4g} < {lo:g}")
    return out


def run_point(task: dict[str, Any]) -> dict[str, Any]:
    """Run one point as ``hil run --json`` does, in this process; the row of the results table.

    Never raises: a point that crashes (or whose config fails in the worker) is a row with
    status ``failed`` and the error's first line.
    """
    from hybrid_hil.hil import run as run_mod

    row: dict[str, Any] = {"point": task["index"], **task["values"]}
    recording = task.get("recording")
    saved = {s: signal.getsignal(s) for s in (signal.SIGINT, signal.SIGTERM)} if _main_thread() else {}
    out, err = io.StringIO(), io.StringIO()
    t0 = time.perf_counter()
    try:
        if recording:
            Path(recording).parent.mkdir(parents=True, exist_ok=True)
        from hybrid_hil.hil.tasks import is_task
        main = run_mod.main
        if is_task(task["args"].experiment):
            from hybrid_hil.hil.taskloop import main   # a task's point (hil/tasks): as `hil run TASK` runs it
        with redirect_stdout(out), redirect_stderr(err):
            rc = main(task["args"])
        summary = json.loads(out.getvalue())
    except SystemExit as exc:
        summary, rc = None, exc.code
        error = (err.getvalue().strip().splitlines() or [f"exit {exc.code}"])[-1]
    except BaseException as exc:  # noqa: BLE001 - a crashing point is a row, never the end of the study
        if isinstance(exc, KeyboardInterrupt):
            raise
        summary, rc = None, None
        text = str(exc).strip().splitlines()
        error = f"{type(exc).__name__}: {text[0]}" if text else type(exc).__name__
    finally:
        for s, h in saved.items():
            if h is not None:
                signal.signal(s, h)
    row["wall_s"] = time.perf_counter() - t0
    if summary is None:
        row.update(status="failed", reason=error, within_bounds=False, violations="")
        if recording and Path(recording).exists():   # record: failures or all: a crash is a failure
            row["recording"] = recording
        row["overrides"] = shlex.join(task["overrides"])
        return row
    status = summary["status"]
    if status == "completed":
        row["status"], row["reason"] = "completed", ""
    else:
        kind, _, reason = status.partition(":")
        row["status"], row["reason"] = ("safe_stop" if kind == "safe_stop" else kind), reason.strip()
    row["exit"] = rc
    row["cycles"] = summary.get("cycles")
    row["speed_x_realtime"] = summary.get("speed_x_realtime")
    metrics = dict(summary.get("metrics") or {})
    if "error" in metrics:
        row["metric_error"] = str(metrics.pop("error"))
    for k, v in {**metrics, **(summary.get("timing") or {})}.items():
        row[f"metric_{k}" if k in task["values"] else k] = v   # an axis keeps its column
    missed = check_bounds({**metrics, **(summary.get("timing") or {})}, task["bounds"])
    row["within_bounds"] = row["status"] == "completed" and not missed   # a safe stop meets no bound
    row["violations"] = "; ".join(missed)
    if recording:
        keep = task["record"] == "all" or row["status"] != "completed" or missed
        if keep:
            row["recording"] = recording
        else:
            try:
                Path(recording).unlink()
            except OSError:
                pass
    row["overrides"] = shlex.join(task["overrides"])
    return row


def _main_thread() -> bool:
    import threading
    return threading.current_thread() is threading.main_thread()


def _worker_init() -> None:
    # Ctrl-C reaches the whole process group: the parent decides, a worker's point safe-stops
    signal.signal(signal.SIGINT, signal.SIG_IGN)


# ------------------------------------------------------------------------------------- executors
def run_local(tasks: list[dict], workers: int) -> Iterator[dict]:
    """Rows as points finish, from a process pool of `workers` processes."""
    import multiprocessing
    from concurrent.futures import FIRST_COMPLETED, ProcessPoolExecutor, wait

    if "forkserver" in multiprocessing.get_all_start_methods():
        ctx = multiprocessing.get_context("forkserver")   # workers fork from a server with the stack imported
        ctx.set_forkserver_preload(["hybrid_hil.hil.run", "hybrid_hil.hil.sweep"])
    else:  # pragma: no cover - Windows
        ctx = multiprocessing.get_context("spawn")
    pool = ProcessPoolExecutor(max_workers=workers, mp_context=ctx, initializer=_worker_init)
    try:
        pending = {pool.submit(run_point, t): t for t in tasks}
        while pending:
            done, _ = wait(pending, return_when=FIRST_COMPLETED)
            for fut in done:
                task = pending.pop(fut)
                try:
                    yield fut.result()
                except Exception as exc:  # noqa: BLE001 - the worker process died (BrokenProcessPool ...)
                    yield _failed_row(task, exc)
    finally:
        pool.shutdown(wait=True, cancel_futures=True)


def check_ray_address(address: str, timeout_s: float = 5.0) -> None:
    """Fail in one line, at once, where ``host:port`` does not answer (Ray itself retries for minutes)."""
    import importlib.util
    if importlib.util.find_spec("ray") is None:
        raise StudyError("--ray needs Ray: pip install 'hybrid-hil[ray]' (or pip install ray)")
    if address in ("local", "auto") or "://" in address:
        return
    host, sep, port = address.rpartition(":")
    if not sep or not port.isdigit():
        raise StudyError(f"--ray {address}: expected host:port, auto, or ray://host:port")
    import socket
    try:
        socket.create_connection((host or "127.0.0.1", int(port)), timeout=timeout_s).close()
    except OSError as exc:
        raise StudyError(f"--ray {address}: no Ray cluster answers there ({exc.strerror or exc})") from None


def run_ray(tasks: list[dict], address: str, workers: int | None) -> Iterator[dict]:
    """Rows as points finish, from Ray tasks: on the cluster at `address`, or a local instance ('local')."""
    try:
        import ray
    except ImportError:
        raise StudyError("--ray needs Ray: pip install 'hybrid-hil[ray]' (or pip install ray)") from None
    started = not ray.is_initialized()
    if started:
        kwargs: dict[str, Any] = {"include_dashboard": False, "log_to_driver": False, "configure_logging": False}
        if address == "local":
            kwargs["address"] = "local"
            if workers:
                kwargs["num_cpus"] = workers
        else:
            kwargs["address"] = address
        try:
            ray.init(**kwargs)
        except Exception as exc:  # noqa: BLE001 - ConnectionError, RuntimeError, ...
            raise StudyError(f"--ray {address}: cannot start or reach a Ray cluster: "
                             f"{(str(exc).strip().splitlines() or [type(exc).__name__])[0]}") from None
    remote = ray.remote(num_cpus=1, max_retries=2)(run_point)
    refs = {remote.remote(t): t for t in tasks}
    try:
        pending = list(refs)
        while pending:
            done, pending = ray.wait(pending, num_returns=1)
            for ref in done:
                task = refs.pop(ref)
                try:
                    yield ray.get(ref)
                except Exception as exc:  # noqa: BLE001 - a task whose worker died past its retries
                    yield _failed_row(task, exc)
    finally:
        for ref in refs:
            ray.cancel(ref, force=True)
        if started:
            ray.shutdown()


def _failed_row(task: dict, exc: BaseException) -> dict:
    text = (str(exc).strip().splitlines() or [""])[0]
    return {"point": task["index"], **task["values"], "wall_s": float("nan"), "status": "failed",
            "reason": f"worker lost: {type(exc).__name__}: {text}".rstrip(": "), "within_bounds": False,
            "violations": "", "worker_lost": True, "overrides": shlex.join(task["overrides"])}


# ------------------------------------------------------------------------------------- progress
class Progress:
    """One line on stderr: points done, failures, rate and ETA (\\r-updated on a terminal)."""

    def __init__(self, total: int, skipped: int, quiet: bool, stream=None) -> None:
        self.total, self.skipped = total, skipped
        self.done = self.failed = self.out_of_bounds = 0
        self.t0 = time.perf_counter()
        self.stream = stream or sys.stderr
        self.quiet = quiet
        self.tty = hasattr(self.stream, "isatty") and self.stream.isatty()
        self._last = 0.0

    def update(self, row: dict) -> None:
        self.done += 1
        if row["status"] != "completed":
            self.failed += 1
        elif not row.get("within_bounds", True):
            self.out_of_bounds += 1
        now = time.perf_counter()
        if not self.quiet and (self.tty or now - self._last >= 5.0 or self.done + self.skipped == self.total):
            self._last = now
            self._write(now)

    def _write(self, now: float) -> None:
        elapsed = now - self.t0
        left = self.total - self.skipped - self.done
        eta = elapsed / self.done * left if self.done else float("nan")
        text = (f"sweep: {self.skipped + self.done}/{self.total} points"
                f"{f' ({self.skipped} resumed)' if self.skipped else ''}, {self.failed} stopped or failed, "
                f"{self.out_of_bounds} out of bounds, {elapsed:.0f} s, ETA {_duration(eta)}")
        self.stream.write(("\r" + text + "   ") if self.tty else (text + "\n"))
        self.stream.flush()

    def finish(self) -> None:
        if not self.quiet and self.tty:
            self.stream.write("\n")
            self.stream.flush()


def _duration(s: float) -> str:
    if not math.isfinite(s):
        return "--"
    s = int(round(s))
    return f"{s // 3600}h{s % 3600 // 60:02d}m" if s >= 3600 else f"{s // 60}m{s % 60:02d}s"


# ------------------------------------------------------------------------------------- the study
def run_study(study: Study, out_dir: Path, parse_args: ParseArgs, *, workers: int | None = None,
              ray_address: str | None = None, resume: bool = False, quiet: bool = False,
              executor: Callable[[list[dict]], Iterator[dict]] | None = None) -> Results:
    """Run every point not yet in `out_dir`'s table; return the results (closed: CSV, Parquet, worst)."""
    if ray_address and executor is None:
        check_ray_address(ray_address)
    results = Results(out_dir, study, resume)
    done = results.done_keys
    todo = [p for p in study.points if p.key not in done]
    tasks = [task_of(study, p, out_dir, parse_args) for p in todo]
    n_workers = max(1, min(workers or _cores(), len(tasks) or 1))
    progress = Progress(len(study.points), len(study.points) - len(todo), quiet)
    if results.torn and not quiet:
        print(f"hil: warning: {results.torn} torn row(s) in {JOURNAL} dropped: those points run again", file=sys.stderr)
    if results.lost and not quiet:
        print(f"hil: sweep: {results.lost} point(s) whose worker died run again", file=sys.stderr)
    if not quiet:
        where = f"Ray ({ray_address})" if ray_address else f"{n_workers} local worker(s)"
        print(f"hil: sweep {study.name}: {len(study.points)} points of {Path(study.experiment).name}, "
              f"{len(todo)} to run on {where}; results in {out_dir}", file=sys.stderr)
    if executor is None:
        executor = ((lambda ts: run_ray(ts, ray_address, workers)) if ray_address
                    else (lambda ts: run_local(ts, n_workers)))
    previous = signal.getsignal(signal.SIGTERM) if _main_thread() else None

    def on_term(signum, frame):  # noqa: ARG001 - SIGTERM ends the study like Ctrl-C: table flushed
        raise KeyboardInterrupt
    if previous is not None:
        signal.signal(signal.SIGTERM, on_term)
    try:
        if tasks:
            for row in executor(tasks):
                results.add(row)
                progress.update(row)
    finally:
        if previous is not None:
            signal.signal(signal.SIGTERM, previous)
        progress.finish()
        notes = results.close()
        for n in notes:
            if not quiet:
                print(f"hil: warning: {n}", file=sys.stderr)
    return results


def _cores() -> int:
    try:
        return len(os.sched_getaffinity(0))
    except AttributeError:  # pragma: no cover - not Linux
        return os.cpu_count() or 1


def format_report(results: Results, by: str | None = None) -> str:
    rows = results.ordered_rows()
    study = results.study
    n = len(rows)
    completed = sum(r["status"] == "completed" for r in rows)
    stops = sum(r["status"] == "safe_stop" for r in rows)
    failed = sum(r["status"] == "failed" for r in rows)
    oob = sum(r["status"] == "completed" and not r.get("within_bounds", True) for r in rows)
    lines = [f"  study      {study.name} ({Path(study.experiment).name}): {n}/{len(study.points)} points",
             f"  completed  {completed}   safe stops {stops}   failed {failed}   out of bounds {oob}"]
    groups: list[tuple[str, list[dict]]] = [("", rows)]
    if by:
        keys = []
        for r in rows:
            if r.get(by) not in keys:
                keys.append(r.get(by))
        groups = [(f"{by}={k}", [r for r in rows if r.get(by) == k]) for k in keys]
    metrics = metric_columns(rows, study)
    for label, grp in groups:
        worst = worst_cases(grp, metrics)
        if not worst:
            continue
        lines.append(f"  worst case{' at ' + label if label else ''}:")
        width = max(len(m) for m in worst)
        for m, (v, direction, r) in worst.items():
            where = ", ".join(f"{c}={r.get(c)}" for c in study.columns if c != by)
            lines.append(f"    {m:<{width}}  {v:<12.5g} ({direction}) point {r['point']}: {where}")
    bad = [r for r in rows if r["status"] != "completed"][:5]
    for r in bad:
        lines.append(f"  point {r['point']} {r['status']}: {r.get('reason', '')}")
    lines.append(f"  table      {results.dir / CSV_FILE}"
                 f"{' and ' + PARQUET_FILE if (results.dir / PARQUET_FILE).exists() else ''}")
    return "\n".join(lines)


# ------------------------------------------------------------------------------------- command
def default_out(study: Study) -> Path:
    return Path("runs") / f"sweep-{study.name}"


def main(args, parse_args: ParseArgs) -> int:
    """``hil sweep``; ``parse_args`` parses a ``hil`` command line (hil/cli.py passes its parser's)."""
    if args.list:
        for name, desc in shipped_studies().items():
            print(f"{name:20s} {desc}")
        return 0
    if args.workers is not None and args.workers < 1:
        raise StudyError(f"--workers: expected a number >= 1, got {args.workers}")
    if args.study is None and args.ray and (args.ray.endswith((".yaml", ".yml")) or args.ray in shipped_studies()):
        args.study, args.ray = args.ray, "local"   # `hil sweep --ray STUDY`: the study, on a local instance
    if args.study is None:
        if args.plot and args.out:
            return _plot(args, Path(args.out), None)
        raise StudyError("sweep: name a study (a YAML file or a shipped study, see --list), or --plot METRIC --out DIR")
    study = load_study(args.study, args.set, experiment=args.experiment)
    out_dir = Path(args.out) if args.out else default_out(study)
    if args.dry_run:
        for p in study.points:
            print(f"{p.index:5d}  " + " ".join(f"--set {s}" for s in p.overrides))
        print(f"hil: sweep {study.name}: {len(study.points)} points, all valid", file=sys.stderr)
        return 0
    if args.plot and not args.resume and (out_dir / JOURNAL).exists() and _complete(out_dir, study):
        return _plot(args, out_dir, study)   # the study has run: only draw
    try:
        results = run_study(study, out_dir, parse_args, workers=args.workers, ray_address=args.ray, resume=args.resume,
                            quiet=args.quiet or args.json)
    except KeyboardInterrupt:
        print(f"hil: sweep interrupted: the finished points are in {out_dir}; --resume continues", file=sys.stderr)
        return 130
    if args.json:
        worst = worst_cases(results.rows, metric_columns(results.rows, study))
        print(json.dumps({"study": study.name, "points": len(study.points), "rows": results.ordered_rows(),
                          "worst": {m: {"value": v, "direction": d, "point": r["point"]}
                                    for m, (v, d, r) in worst.items()}}, default=float))
    else:
        print(format_report(results, by=args.by))
    if args.plot:
        _plot(args, out_dir, study)
    return 0 if all(r["status"] == "completed" and r.get("within_bounds", True) for r in results.rows) else 3


def _complete(out_dir: Path, study: Study) -> bool:
    keys = {r.get("overrides") for r in read_rows(out_dir)}
    return all(p.key in keys for p in study.points)


def _plot(args, out_dir: Path, study: Study | None) -> int:
    from hybrid_hil.hil.sweep_plot import plot_metric
    rows = read_rows(out_dir)
    if study is not None:
        axes = study.columns
        logs = {a.name for a in study.axes if a.log}
    else:
        meta = json.loads((out_dir / STUDY_FILE).read_text()) if (out_dir / STUDY_FILE).exists() else {}
        axes, logs = list(meta.get("axes") or []), set(meta.get("log_axes") or [])
    path = plot_metric(rows, args.plot, axes, x=args.x, y=args.y, log_axes=logs,
                       out=Path(args.plot_file) if args.plot_file else None, out_dir=out_dir, agg=args.agg)
    print(f"hil: sweep: plot written to {path}", file=sys.stderr)
    return 0


__all__ = ["run_point", "run_study", "run_local", "run_ray", "Results", "read_rows", "worst_cases", "check_bounds",
           "load_study", "StudyError", "main"]
