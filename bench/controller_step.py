"""Cost of one ``HybridController.step``: median and p99 microseconds per call, per preset, rate and stage.

    .venv/bin/python bench/controller_step.py [--n 20000] [--rounds 5] [--ablate] [--hooks] [--split]
                                              [--compare-rev REV] [--profile CASE]

Cases: the ``default`` preset at 1000, 500, 250 and 120 Hz, ``paper`` at 60 and 1000 Hz (2-DOF arm)
and Fig 11's 3-DOF controller (hil/tasks/fig11.yaml, the general-N path).  Input: a fixed
in-contact state (the hand at C = (0.70, 0.30) m, 4.9 N sensed, F_d 5 N) with a small joint and
force jitter, so the velocity and every stage work.  Each figure is the median over ``--n``
steps, timed one call at a time in interleaved rounds (the machine may be loaded: quote medians).

``--ablate``: per case, the median cost with each active stage switched off in turn
(``stages.NAME.enabled=false``): the difference is that stage's cost (and that of any numbers it
changes downstream).  ``--hooks``: each stage hook timed alone inside the running controller
(the clock's own cost, measured by an empty hook, subtracted).  ``--split``: the whole step, the
step with every hook an empty function, with no hook called (the law and the Cycle record) and
with every stage off (the law alone), interleaved.  ``--compare-rev REV``: the controller package
(hil/control/*.py) as of git revision REV, with today's preset YAMLs, timed in the same rounds
(interleaved), so the ratio survives a loaded machine.  ``--profile CASE`` (e.g. ``default@1000``):
a cProfile table of that case (cProfile's own overhead inflates small functions; the split
between them is what it shows).
"""
from __future__ import annotations

import argparse
import atexit
import importlib
import pathlib
import shutil
import statistics
import subprocess
import sys
import tempfile
import time

from hybrid_hil.drivers.config import apply_override, build, to_plain
from hybrid_hil.hil.control import HybridController, presets

REPO = pathlib.Path(__file__).resolve().parents[1]
CASES = (("default", 1000.0), ("default", 500.0), ("default", 250.0), ("default", 120.0),
         ("paper", 60.0), ("paper", 1000.0), ("fig11", 1000.0))


class Impl:
    """One controller implementation: this checkout's, or the package at a git revision."""

    def __init__(self, pkg: str = "hybrid_hil.hil.control") -> None:
        self.pkg = importlib.import_module(pkg)
        self.name = pkg

    def params(self, preset: str, overrides: tuple[str, ...] = ()):
        if preset == "fig11":
            from hybrid_hil.hil.fig11 import load_task
            task = load_task("fig11")
            base = task.controller_params(task.strategy.phases[2].selection)
            data = to_plain(base)
            self.kin = lambda: __import__("hybrid_hil.drivers.arm3", fromlist=["x"]).Arm3Kinematics(
                task.model_geometry)
        else:
            table = self.pkg.presets() if getattr(self, "own_presets", False) else presets()
            data = to_plain(table[preset])
            self.kin = lambda: None
        for a in overrides:
            apply_override(data, a)
        return build(self.pkg.ControllerParams, data)

    def make(self, preset: str, rate: float, overrides: tuple[str, ...] = ()):
        p = self.params(preset, overrides)
        return self.pkg.HybridController(p, rate_hz=rate, kinematics=self.kin())


def from_revision(rev: str) -> Impl:
    """hil/control/*.py at ``rev`` as a package of its own (imports rewritten), today's preset YAMLs,
    or the revision's own where today's name a stage kind the revision does not have."""
    root = pathlib.Path(tempfile.mkdtemp(prefix="ctlrev-"))
    atexit.register(shutil.rmtree, root, ignore_errors=True)
    name = "ctlrev_" + "".join(ch for ch in rev if ch.isalnum())
    pkg = root / name
    (pkg / "preset_files").mkdir(parents=True)
    files = subprocess.run(["git", "-C", str(REPO), "ls-tree", "--name-only", f"{rev}:hil/control"],
                           check=True, capture_output=True, text=True).stdout.split()
    for f in files:
        if f.endswith(".py"):
            text = subprocess.run(["git", "-C", str(REPO), "show", f"{rev}:hil/control/{f}"], check=True,
                                  capture_output=True, text=True).stdout
            (pkg / f).write_text(text.replace("hybrid_hil.hil.control", name))
    for y in (REPO / "hil/control/preset_files").glob("*.yaml"):
        (pkg / "preset_files" / y.name).write_text(y.read_text())
    (pkg / "preset_files" / "__init__.py").write_text("")
    sys.path.insert(0, str(root))
    impl = Impl(name)
    impl.name = f"rev {rev}"
    try:
        impl.pkg.presets()
    except Exception as exc:            # today's presets need stages the revision lacks
        for y in (REPO / "hil/control/preset_files").glob("*.yaml"):
            text = subprocess.run(["git", "-C", str(REPO), "show", f"{rev}:hil/control/preset_files/{y.name}"],
                                  capture_output=True, text=True).stdout
            (pkg / "preset_files" / y.name).write_text(text)
        impl.pkg._load_presets.cache_clear()
        impl.name = f"rev {rev} (its own presets)"
        print(f"note: today's presets do not build at {rev} ({str(exc).splitlines()[0][:80]}): "
              f"{rev}'s own presets there", flush=True)
    impl.own_presets = impl.name.endswith("(its own presets)")
    return impl


def _inputs(k: int, n: int):
    if n == 3:
        q = (0.0 + 1e-6 * (k % 3), 0.7965, 1e-6 * (k % 2))
        return q, (4.9 + 0.01 * (k % 5), 0.1, 0.0), (0.0, 0.0, 0.0), (0.0, 0.0, 0.0), (5.0, 0.0, 0.0)
    q = (0.2204, 0.6831 + 1e-6 * (k % 3))
    return q, (4.9 + 0.01 * (k % 5), 0.1), (0.0, 0.3), (0.0, 0.0), (5.0, 0.0)


def time_steps(ctl, n: int) -> list[float]:
    """Per-call wall time of ``n`` steps, s."""
    nd = ctl.n
    q0 = _inputs(0, nd)[0]
    ctl.reset(q0, (0.0,) * nd)
    step = ctl.step
    inputs = [_inputs(k, nd) for k in range(15)]
    out = []
    clock = time.perf_counter
    for k in range(n):
        a = inputs[k % 15]
        t0 = clock()
        step(*a)
        out.append(clock() - t0)
    return out


def median_us(samples: list[float]) -> float:
    return statistics.median(samples) * 1e6


def p99_us(samples: list[float]) -> float:
    return sorted(samples)[int(len(samples) * 0.99)] * 1e6


def timed(makers: list, n: int, rounds: int = 5) -> list[list[float]]:
    """Interleaved rounds: every maker's controller sees the same machine load."""
    ctls = [m() for m in makers]
    out: list[list[float]] = [[] for _ in ctls]
    for _ in range(rounds):
        for i, c in enumerate(ctls):
            out[i] += time_steps(c, n // rounds)
    return out


def hook_costs(ctl, n: int) -> dict[str, float]:
    """Median us of each stage hook of ``ctl`` over ``n`` steps (each call wrapped in two clock reads)."""
    from hybrid_hil.hil.control.law import _HOOKS
    clock = time.perf_counter_ns
    samples: dict[str, list[int]] = {}

    def wrap(name, h):
        lst = samples.setdefault(name, [])

        def timed_hook(c):
            t0 = clock()
            h(c)
            lst.append(clock() - t0)
        return timed_hook

    attrs = dict(zip(_HOOKS, ("_h_ref", "_h_measure", "_h_schedule", "_h_task", "_h_int", "_h_joint", "_h_after")))
    for hk, attr in attrs.items():
        names = [st.name for st in ctl.stages.values() if st.implements(hk)]
        setattr(ctl, attr, tuple(wrap(f"{nm}.{hk}", h) for nm, h in zip(names, getattr(ctl, attr))))
    ctl._h_after += (wrap("(clock)", lambda c: None),)
    time_steps(ctl, n)
    base = statistics.median(samples.pop("(clock)"))
    return {k: (statistics.median(v) - base) / 1000.0 for k, v in samples.items()}


_HOOK_ATTRS = ("_h_ref", "_h_measure", "_h_schedule", "_h_task", "_h_int", "_h_joint", "_h_after")


def split(impl: Impl, preset: str, rate: float, n: int, rounds: int) -> dict[str, float]:
    """Median us of the whole step; with every hook an empty function (the law, the record and the
    hook calls); with no hooks (the law and the record); with every stage off (the law alone)."""
    def hooks_as(fn):
        def make():
            ctl = impl.make(preset, rate)
            for attr in _HOOK_ATTRS:
                setattr(ctl, attr, tuple(fn for _ in getattr(ctl, attr)) if fn else ())
            return ctl
        return make

    names = list(impl.make(preset, rate).stages)
    off = tuple(f"stages.{nm}.enabled=false" for nm in names)
    res = timed([lambda: impl.make(preset, rate), hooks_as(lambda c: None), hooks_as(None),
                 lambda: impl.make(preset, rate, off)], n, rounds)
    labels = ("whole step", "hooks as empty functions", "no hook calls (law + record)", "every stage off (law)")
    return {k: median_us(r) for k, r in zip(labels, res)}


def main(argv: list[str] | None = None) -> int:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--n", type=int, default=20000, help="steps per figure")
    ap.add_argument("--rounds", type=int, default=5,
                    help="interleaved rounds the steps are split into (more: finer interleaving on a loaded machine)")
    ap.add_argument("--ablate", action="store_true", help="each active stage switched off in turn")
    ap.add_argument("--hooks", action="store_true", help="each stage hook timed alone")
    ap.add_argument("--split", action="store_true",
                    help="the step split: hooks as no-ops, no hooks (the record alone), every stage off")
    ap.add_argument("--compare-rev", help="also time hil/control as of this git revision (e.g. main)")
    ap.add_argument("--cases", help="comma-separated preset@rate (default: all)")
    ap.add_argument("--profile", help="cProfile one case (preset@rate) and stop")
    args = ap.parse_args(argv)
    cases = CASES
    if args.cases:
        cases = tuple((c.split("@")[0], float(c.split("@")[1])) for c in args.cases.split(","))
    this = Impl()
    if args.profile:
        import cProfile
        import pstats
        preset, rate = args.profile.split("@")
        ctl = this.make(preset, float(rate))
        prof = tempfile.mkstemp(suffix=".prof")[1]      # not a fixed /tmp name: other runs share /tmp
        atexit.register(pathlib.Path(prof).unlink, missing_ok=True)
        cProfile.runctx("time_steps(ctl, args.n)", globals(), {"ctl": ctl, "args": args}, prof)
        pstats.Stats(prof).sort_stats("tottime").print_stats(20)
        return 0
    other = from_revision(args.compare_rev) if args.compare_rev else None
    head = "| case | stages | median / p99 us |"
    if other:
        head += f" {other.name}: median / p99 us | ratio |"
    print(head)
    print("|" + "---|" * (head.count("|") - 1))
    for preset, rate in cases:
        ctl = this.make(preset, rate)
        makers = [lambda: this.make(preset, rate)]
        if other:
            makers.append(lambda: other.make(preset, rate))
        res = timed(makers, args.n, args.rounds)
        line = f"| {preset} @ {rate:g} Hz | {len(ctl.stages)} | {median_us(res[0]):.1f} / {p99_us(res[0]):.1f} |"
        if other:
            line += f" {median_us(res[1]):.1f} / {p99_us(res[1]):.1f} | {median_us(res[0]) / median_us(res[1]):.2f} |"
        print(line, flush=True)
        if args.ablate and ctl.stages:
            names = list(ctl.stages)
            makers = [lambda: this.make(preset, rate)] + [
                (lambda nm=nm: this.make(preset, rate, (f"stages.{nm}.enabled=false",))) for nm in names]
            res = timed(makers, args.n)
            full = median_us(res[0])
            print(f"|   all {len(names)} stages | | {full:.1f} |")
            for nm, r in zip(names, res[1:]):
                print(f"|   without {nm} | | {median_us(r):.1f} (stage: {full - median_us(r):+.1f}) |")
            nostage = tuple(f"stages.{nm}.enabled=false" for nm in names)
            law = timed([lambda: this.make(preset, rate, nostage)], args.n)[0]
            print(f"|   the law alone | | {median_us(law):.1f} |", flush=True)
        if args.split and ctl.stages:
            for label, us in split(this, preset, rate, args.n, args.rounds).items():
                print(f"|   {label} | | {us:.2f} |", flush=True)
        if args.hooks and ctl.stages:
            for name, us in hook_costs(this.make(preset, rate), args.n).items():
                print(f"|   hook {name} | | {us:.2f} |", flush=True)
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
