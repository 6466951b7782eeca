"""The end-of-run summary of a long run, block by block (issue 10): the same figures, bounded memory.

A long run's per-cycle columns come back memory-mapped (hil/cyclelog.py) and the
summary then reads them in blocks (logs/streaming.py).  These tests check that the
figures are the whole-array ones exactly (a real lockstep run, respilled to a
memory-mapped log; a synthetic long log) and that the block-wise summary's traced
allocations stay below one column where the whole-array one holds several.
"""
from __future__ import annotations

import importlib.util
import tracemalloc
from pathlib import Path

import numpy as np
import pytest

from hybrid_hil.hil.cyclelog import COLUMNS, CycleLog
from hybrid_hil.hil.experiment import load_experiment
from hybrid_hil.hil.summary import run_metrics, timing_stats
from hybrid_hil.logs import streaming

_spec = importlib.util.spec_from_file_location(
    "summary_memory", Path(__file__).parents[2] / "bench" / "summary_memory.py")
summary_memory = importlib.util.module_from_spec(_spec)
_spec.loader.exec_module(summary_memory)


def _lockstep(name, overrides=()):
    exp = load_experiment(name, list(overrides))
    result = summary_memory.lockstep_run(exp)
    assert result.status == "completed"
    return exp, result.arrays


def _memory_mapped(arrays):
    """The same columns as a long run hands them over: spilled and memory-mapped."""
    log = CycleLog(arrays["x"].shape[1], in_memory_bytes=0)
    n = arrays["t"].size
    for i in range(0, n, 700):                     # blocks that do not line up with the reader's
        log.write_columns({c: arrays[c][i:i + 700] for c in COLUMNS})
    out = log.arrays()
    assert isinstance(out["t"], np.memmap)
    return out


def _summary(exp, arrays, **kw):
    windows = {}
    met = run_metrics(exp, arrays, have_truth=True, windows=windows, **kw)
    return met, windows, timing_stats(arrays, 1.0 / exp.rate_hz, lockstep=True, **kw), \
        timing_stats(arrays, 1.0 / exp.rate_hz, lockstep=False, **kw)


@pytest.mark.parametrize("name, overrides", [("fig9", ()), ("fig10", ()),
                                             ("fig8", ("duration_s=3.8",))])
def test_a_lockstep_runs_summary_is_the_same_block_by_block(name, overrides):
    exp, arrays = _lockstep(name, overrides)
    assert not isinstance(arrays["t"], np.memmap)            # a short run: whole arrays, the old path
    whole = _summary(exp, arrays)
    blocks = _summary(exp, _memory_mapped(arrays))            # memory-mapped: block by block by default
    assert "error" not in whole[0] and len(whole[0]) >= 3
    assert blocks == whole                                    # every float bit for bit


def test_a_long_synthetic_logs_summary_is_the_same_block_by_block():
    arrays = summary_memory.synthetic_log(300_000).arrays()
    mem = {k: np.array(v) for k, v in arrays.items()}
    for name in ("fig9", "fig8", "fig10", "fig7"):
        exp = load_experiment(name)
        assert _summary(exp, arrays) == _summary(exp, mem, blockwise=False)


def test_the_no_family_fallback_is_the_same_block_by_block(monkeypatch):
    from hybrid_hil.hil import summary
    arrays = summary_memory.synthetic_log(100_000).arrays()
    mem = {k: np.array(v) for k, v in arrays.items()}
    monkeypatch.setattr(summary, "metric_family", lambda exp: (None, {}))
    exp = load_experiment("fig9")
    got, want = _summary(exp, arrays), _summary(exp, mem, blockwise=False)
    assert set(got[0]) == {"force_rms_err_N", "pos_rms_err_m"} and got == want


def _traced_peak(fn) -> int:
    tracemalloc.start()
    try:
        fn()
        return tracemalloc.get_traced_memory()[1]
    finally:
        tracemalloc.stop()


def _peaks(rows):
    arrays = summary_memory.synthetic_log(rows).arrays()
    exp = load_experiment("fig9")
    return (_traced_peak(lambda: run_metrics(exp, arrays, have_truth=True)),
            _traced_peak(lambda: timing_stats(arrays, 1e-3, lockstep=False)), arrays, exp)


def test_the_block_wise_summary_does_not_hold_whole_columns():
    rows = 1_000_000
    column = rows * 8                                           # one float64 column, bytes
    metrics_peak, timing_peak, arrays, exp = _peaks(rows)
    block = streaming.BLOCK * 8                                 # one block of one column, bytes
    # a few blocks of 64 k rows at a time (the filter's Python floats included), not the columns
    assert metrics_peak < 12 * block, metrics_peak / block
    # the order statistics: a histogram, a block and at most 64 k collected values
    assert timing_peak < 12 * block, timing_peak / block
    # flat in the length of the run: a quarter of the rows needs about as much
    small_metrics, small_timing, _, _ = _peaks(rows // 4)
    assert metrics_peak < 1.2 * small_metrics and timing_peak < 1.2 * small_timing, \
        (metrics_peak, small_metrics, timing_peak, small_timing)
    # the whole-array path over the same log holds several columns at once: the measure can tell
    whole_peak = _traced_peak(lambda: run_metrics(exp, arrays, have_truth=True, blockwise=False))
    assert whole_peak > 3 * column, whole_peak / column
