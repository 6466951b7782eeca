"""Exact reductions over long columns read block by block: the summary's figures in bounded memory.

numpy's whole-array reductions are reproduced bit for bit from blocks of a
column, so that the end-of-run summary of a long run (hil/summary.py) need
not hold whole columns (issue 10):

- ``PairwiseSum``: ``np.add.reduce`` of a contiguous float64 array is a
  pairwise sum (halves rounded down to a multiple of 8, leaves of at most 128
  summed 8-wide); fed the same values in the same order with their count
  known up front, this gives the same float by summing leaves of at most
  ``LEAF`` values with ``np.add.reduce`` and adding them up the same tree.
- ``OrderStats``: the exact multiset of a column's values (sorted distinct
  values and their counts, merged block by block), from which ``median`` and
  ``percentile`` (numpy's default 'linear' method) pick the same order
  statistics numpy's partition would, and interpolate with numpy's formulas.
  Memory: 16 bytes per DISTINCT value (timing columns in ns have far fewer
  distinct values than rows; a column of all-distinct values costs as much
  as the column itself, never more than twice).
- ``Biquad``: the 2nd-order section of logs/metrics.py's low-pass, one block
  at a time with its state carried (the same Python float arithmetic).

``ColumnSource`` reads one component of a column (a 1-D array or one column
of an n x N array, in memory or an ``np.memmap``) block by block into fresh
float64 arrays; for a memmap it drops the pages it read from this process
(``madvise(MADV_DONTNEED)``) so that a file-backed column does not stay in
the resident set once read.  The tests (tests/logs/test_streaming.py)
compare each reduction with numpy's own over many sizes.
"""
from __future__ import annotations

import mmap
from typing import Callable, Iterator

import numpy as np

LEAF = 8192
"""Largest block summed by one np.add.reduce (any node of numpy's pairwise tree will do)."""
BLOCK = 1 << 16
"""Rows per block read from a column."""


# -- reading ----------------------------------------------------------------------------------

class ColumnSource:
    """Named 1-D float64 views of columns, read in blocks: ``read(name, i, j)`` is a fresh array."""

    def __init__(self, columns: dict[str, tuple[np.ndarray, int | None]], block: int = BLOCK) -> None:
        self.columns = columns
        self.block = block
        sizes = {a.shape[0] for a, _ in columns.values()}
        if len(sizes) > 1:
            raise ValueError(f"columns differ in length: {sorted(sizes)}")
        self.n = sizes.pop() if sizes else 0

    def read(self, name: str, i: int, j: int, dtype=np.float64) -> np.ndarray:
        a, comp = self.columns[name]
        view = a[i:j] if comp is None else a[i:j, comp]
        out = np.array(view, dtype=dtype)       # a copy: nothing of the column is kept
        _drop_pages(a)
        return out

    def ranges(self, lo: int = 0, hi: int | None = None) -> Iterator[tuple[int, int]]:
        hi = self.n if hi is None else hi
        for i in range(lo, hi, self.block):
            yield i, min(hi, i + self.block)

    def blocks(self, *names: str, dtype=np.float64) -> Iterator[tuple[np.ndarray, ...]]:
        for i, j in self.ranges():
            yield tuple(self.read(n, i, j, dtype) for n in names)


def _drop_pages(a: np.ndarray) -> None:
    """Release the resident pages of a memory-mapped array from this process (they stay in the file)."""
    mm = getattr(a, "_mmap", None)
    if mm is None or not hasattr(mm, "madvise"):
        return
    try:
        mm.madvise(mmap.MADV_DONTNEED)
    except (OSError, ValueError):
        pass


# -- sums ---------------------------------------------------------------------------------------

def _tree(n: int, leaf: int, out: list[int]) -> None:
    if n <= leaf:
        out.append(n)
        return
    n2 = n // 2
    n2 -= n2 % 8
    _tree(n2, leaf, out)
    _tree(n - n2, leaf, out)


class PairwiseSum:
    """``np.add.reduce`` over ``n`` float64 values given in blocks, bit for bit (module docstring)."""

    def __init__(self, n: int, leaf: int = LEAF) -> None:
        self.n = n
        self.leaf = leaf
        self._sizes: list[int] = []
        if n > 0:
            _tree(n, leaf, self._sizes)
        self._leaves: list[float] = []
        self._buf: list[np.ndarray] = []
        self._have = 0
        self._fed = 0

    def add(self, values: np.ndarray) -> None:
        values = np.ascontiguousarray(values, dtype=np.float64)
        self._fed += values.size
        if self._fed > self.n:
            raise ValueError(f"PairwiseSum: more than the {self.n} values announced")
        while values.size:
            want = self._sizes[len(self._leaves)] - self._have
            take, values = values[:want], values[want:]
            self._buf.append(take)
            self._have += take.size
            if self._have == self._sizes[len(self._leaves)]:
                blk = self._buf[0] if len(self._buf) == 1 else np.concatenate(self._buf)
                self._leaves.append(np.add.reduce(blk))
                self._buf, self._have = [], 0

    def total(self) -> float:
        if self._fed != self.n:
            raise ValueError(f"PairwiseSum: {self._fed} values fed, {self.n} announced")
        if self.n == 0:
            return 0.0
        it = iter(self._leaves)

        def combine(n: int):
            if n <= self.leaf:
                return next(it)
            n2 = n // 2
            n2 -= n2 % 8
            a = combine(n2)
            return a + combine(n - n2)
        return float(combine(self.n))


# -- order statistics ------------------------------------------------------------------------

class OrderStats:
    """The exact multiset of the values fed (sorted distinct values, counts), for median / percentile."""

    def __init__(self) -> None:
        self.values = np.zeros(0)
        self.counts = np.zeros(0, dtype=np.int64)
        self.n = 0
        self.nan = False

    def add(self, values: np.ndarray) -> None:
        values = np.asarray(values)
        if values.size == 0:
            return
        if values.dtype.kind == "f" and np.isnan(values).any():
            self.nan = True
            values = values[~np.isnan(values)]
        self.n += values.size
        u, c = np.unique(values, return_counts=True)
        if self.values.size == 0:
            self.values, self.counts = u, c.astype(np.int64)
            return
        allv = np.concatenate((self.values.astype(u.dtype, copy=False) if self.values.dtype != u.dtype
                               else self.values, u))
        allc = np.concatenate((self.counts, c))
        order = np.argsort(allv, kind="stable")
        allv, allc = allv[order], allc[order]
        start = np.flatnonzero(np.concatenate(([True], allv[1:] != allv[:-1])))
        self.values, self.counts = allv[start], np.add.reduceat(allc, start)

    def kth(self, k: int):
        """The k-th smallest value (0-based), as numpy's partition would place it."""
        cum = np.cumsum(self.counts)
        return self.values[int(np.searchsorted(cum, k, side="right"))]

    def _convert(self, v, scale: Callable | None):
        return scale(v) if scale is not None else np.float64(v)

    def median(self, scale: Callable | None = None) -> float:
        """``np.median`` of the values (after ``scale``, a monotone map such as ``v / 1e3``)."""
        if self.nan:
            return float("nan")
        n = self.n
        if n == 0:
            return float("nan")
        if n % 2:
            return float(self._convert(self.kth(n // 2), scale))
        a, b = self._convert(self.kth(n // 2 - 1), scale), self._convert(self.kth(n // 2), scale)
        return float(np.add.reduce(np.array([a, b], dtype=np.float64)) / 2)

    def percentile(self, q: float, scale: Callable | None = None) -> float:
        """``np.percentile(values, q)`` (method 'linear'), values after ``scale`` (monotone)."""
        if self.nan:
            return float("nan")
        n = self.n
        quant = np.true_divide(q, 100)
        virtual = np.asanyarray((n - 1) * quant)
        prev = np.floor(virtual)
        nxt = prev + 1
        if virtual >= n - 1:
            ip = inx = n - 1
        elif virtual < 0:
            ip = inx = 0
        else:
            ip, inx = int(prev), int(nxt)
        a = np.float64(self._convert(self.kth(ip), scale))
        b = np.float64(self._convert(self.kth(inx), scale))
        gamma = np.asanyarray(virtual - prev, dtype=virtual.dtype)
        diff = b - a
        out = a + diff * gamma
        if gamma >= 0.5:
            out = b - diff * (1 - gamma)
        return float(out)


# -- filtering ---------------------------------------------------------------------------------

class Biquad:
    """logs/metrics.py's ``_biquad`` one block at a time: the same state and arithmetic, carried over."""

    def __init__(self, b: tuple[float, float, float], a: tuple[float, float]) -> None:
        self.b, self.a = b, a
        self.state: tuple[float, float, float, float] | None = None

    def run(self, x: np.ndarray) -> np.ndarray:
        b0, b1, b2 = self.b
        a1, a2 = self.a
        y = np.empty_like(x)
        if x.size == 0:
            return y
        if self.state is None:                   # the steady state of the first sample
            v = float(x[0])
            self.state = (v, v, v, v)
        x1, x2, y1, y2 = self.state
        for i, xi in enumerate(x.tolist()):
            yi = b0 * xi + b1 * x1 + b2 * x2 - a1 * y1 - a2 * y2
            x2, x1 = x1, xi
            y2, y1 = y1, yi
            y[i] = yi
        self.state = (x1, x2, y1, y2)
        return y
