"""logs/streaming.py: each blockwise reduction equals numpy's whole-array one, bit for bit."""
from __future__ import annotations

import numpy as np
import pytest

from hybrid_hil.logs import metrics
from hybrid_hil.logs.streaming import Biquad, ColumnSource, OrderStats, PairwiseSum

SIZES = [1, 2, 7, 8, 9, 127, 128, 129, 1000, 8191, 8192, 8193, 16385, 65536, 100_003, 1_000_001]


def _feed(acc, a, block):
    for i in range(0, a.size, block):
        acc.add(a[i:i + block])
    return acc


@pytest.mark.parametrize("n", SIZES)
def test_pairwise_sum_equals_numpy(n):
    rng = np.random.default_rng(n)
    a = rng.standard_normal(n) * 10.0 ** rng.integers(-3, 6, n)
    for block in (1, 5, 4096, 65536):
        if n > 200_000 and block < 4096:
            continue
        assert _feed(PairwiseSum(n), a, block).total() == np.add.reduce(a)
        assert _feed(PairwiseSum(n), a, block).total() / n == np.mean(a)


def test_pairwise_sum_checks_its_count():
    acc = PairwiseSum(10)
    acc.add(np.ones(4))
    with pytest.raises(ValueError):
        acc.total()
    with pytest.raises(ValueError):
        acc.add(np.ones(7))


def _stats(a, block):
    return OrderStats(lambda: (a[i:i + block] for i in range(0, a.size, block)))


@pytest.mark.parametrize("n", [1, 2, 3, 10, 101, 1000, 65537, 300_001])
def test_order_stats_equal_numpy(n):
    rng = np.random.default_rng(n + 1)
    for ns in (rng.integers(40_000, 400_000, n), rng.integers(0, 50, n), np.full(n, 1234),
               # a narrow bulk and one far outlier: the refinement must go several levels down
               np.where(rng.random(n) < 1e-4, 50_000_000, rng.integers(40_000, 40_100, n))):
        acc = _stats(ns, 7919)
        us = ns / 1e3
        scale = lambda v: v / 1e3          # noqa: E731 - the summary's ns -> us
        assert acc.median(scale) == np.median(us)
        for q in (1, 50, 99, 99.9, 0, 100):
            assert acc.percentile(q, scale) == np.percentile(us, q)
    f = rng.standard_normal(n)
    acc = _stats(f, 1000)
    assert acc.median() == np.median(f) and acc.percentile(99) == np.percentile(f, 99)


def test_order_stats_small_collect_and_adjacent_floats():
    rng = np.random.default_rng(5)
    x = 1.0 + np.spacing(1.0) * rng.integers(0, 3, 200_000)     # three adjacent floats, many ties
    y = np.concatenate([x, rng.standard_normal(1000) * 1e6])
    for a in (x, y):
        acc = _stats(a, 4096)
        acc.COLLECT = 64                      # force the refinement all the way down
        for k in (0, 1, a.size // 2, a.size - 1):
            assert acc.kth(k) == np.partition(a, k)[k]
        assert acc.median() == np.median(a) and acc.percentile(99) == np.percentile(a, 99)


def test_order_stats_nan_like_numpy():
    a = np.array([1.0, np.nan, 3.0])
    acc = _stats(a, 2)
    assert np.isnan(acc.median()) and np.isnan(np.median(a))
    assert np.isnan(acc.percentile(99)) and np.isnan(np.percentile(a, 99))


def test_biquad_in_blocks_equals_the_zero_phase_filter():
    rng = np.random.default_rng(3)
    x = 10.0 + rng.standard_normal(50_001)
    b, a = metrics.butter2_lowpass_coeffs(1000.0, 12.0)
    fwd = Biquad(b, a)
    y = np.concatenate([fwd.run(x[i:i + 4097]) for i in range(0, x.size, 4097)])
    back = Biquad(b, a)
    yr = y[::-1].copy()
    z = np.concatenate([back.run(yr[i:i + 1000]) for i in range(0, yr.size, 1000)])[::-1]
    assert np.array_equal(z, metrics.lowpass_zero_phase(x, 1000.0, 12.0))


def test_column_source_reads_memmaps_and_drops_their_pages(tmp_path):
    a = np.arange(200_000, dtype=np.float64).reshape(100_000, 2)
    p = tmp_path / "c.bin"
    a.tofile(p)
    mm = np.memmap(p, dtype=np.float64, mode="r", shape=(100_000, 2))
    src = ColumnSource({"y": (mm, 1), "x": (a, 0)}, block=30_000)
    got = np.concatenate([y for (y,) in src.blocks("y")])
    assert np.array_equal(got, a[:, 1]) and got.flags.c_contiguous
    assert np.array_equal(np.concatenate([x for (x,) in src.blocks("x")]), a[:, 0])
