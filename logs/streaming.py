"""Exact reductions over long columns read block by block: the summary's figures in bounded memory.

numpy's whole-array reductions are reproduced bit for bit from blocks of a
column, so that the end-of-run summary of a long run (hil/summary.py) need
not hold whole columns (issue 10):

- ``PairwiseSum``: ``np.add.reduce`` of a contiguous float64 array is a
  pairwise sum (halves rounded down to a multiple of 8, leaves of at most 128
  summed 8-wide); fed the same values in the same order with their count
  known up front, this gives the same float by summing leaves of at most
  ``LEAF`` values with ``np.add.reduce`` and adding them up the same tree.
- ``OrderStats``: exact order statistics by histogram refinement over
  several passes (its docstring), from which ``median`` and ``percentile``
  (numpy's default 'linear' method) take the same order statistics numpy's
  partition would and interpolate with numpy's own formulas.  Memory: a
  4096-bin histogram, one block and at most 64 k values, whatever the data.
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
from typing import Callable, Iterable, Iterator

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
    """Exact order statistics of a column read in blocks (several passes), for median / percentile.

    ``blocks()`` gives a fresh iterator over the column's blocks each time it is called.
    The k-th smallest value is found by refinement: count the values per bin of a fixed
    histogram (``BINS`` bins over the range still in question), keep the bin that holds
    rank k, repeat inside it until at most ``COLLECT`` values are left (or they are all
    equal), then sort those few.  Exact for any data (the same value numpy's partition
    puts at k); memory: the histogram, one block and at most ``COLLECT`` values; each
    refinement level is one more pass over the column.  Values are compared as float64
    (integers below 2**53, such as the timing columns in ns, exactly).
    """

    BINS = 4096
    COLLECT = 1 << 16

    def __init__(self, blocks: Callable[[], Iterable[np.ndarray]]) -> None:
        self.blocks = blocks
        self.n, self.nan = 0, False
        lo, hi = np.inf, -np.inf
        for blk in blocks():
            blk = np.asarray(blk, dtype=np.float64)
            if blk.size == 0:
                continue
            if np.isnan(blk).any():
                self.nan = True
                blk = blk[~np.isnan(blk)]
                if blk.size == 0:
                    continue
            self.n += blk.size
            lo, hi = min(lo, float(blk.min())), max(hi, float(blk.max()))
        self.lo, self.hi = lo, hi
        self._cache: dict[int, float] = {}

    def _in(self, v: np.ndarray, a: float, b: float, closed: bool) -> np.ndarray:
        return (v >= a) & ((v <= b) if closed else (v < b))

    def kth(self, k: int) -> float:
        """The k-th smallest value (0-based; NaN left out), as numpy's partition would place it."""
        if k in self._cache:
            return self._cache[k]
        if not 0 <= k < self.n:
            raise IndexError(f"order statistic {k} of {self.n} values")
        a, b, closed, r = self.lo, self.hi, True, k
        while True:
            if a == b:
                break
            edges = np.linspace(a, b, self.BINS + 1)
            counts = np.zeros(self.BINS, dtype=np.int64)
            vmin, vmax, total = np.inf, -np.inf, 0
            for blk in self.blocks():
                v = np.asarray(blk, dtype=np.float64)
                v = v[self._in(v, a, b, closed)]
                if v.size == 0:
                    continue
                total += v.size
                vmin, vmax = min(vmin, float(v.min())), max(vmax, float(v.max()))
                idx = np.clip(np.searchsorted(edges, v, side="right") - 1, 0, self.BINS - 1)
                counts += np.bincount(idx, minlength=self.BINS)
            if vmin == vmax:
                a = b = vmin
                break
            if total <= self.COLLECT:
                keep = []
                for blk in self.blocks():
                    v = np.asarray(blk, dtype=np.float64)
                    keep.append(v[self._in(v, a, b, closed)])
                vals = np.sort(np.concatenate(keep))
                self._cache[k] = float(vals[r])
                return self._cache[k]
            cum = np.cumsum(counts)
            i = int(np.searchsorted(cum, r, side="right"))
            r -= int(cum[i - 1]) if i else 0
            last = i == self.BINS - 1
            na, nb, nclosed = float(edges[i]), float(edges[i + 1]), closed if last else False
            if (na, nb, nclosed) == (a, b, closed):
                # a range a few ulps wide that the bins cannot split: its few distinct values, counted
                self._cache[k] = self._by_counts(a, b, closed, r)
                return self._cache[k]
            a, b, closed = na, nb, nclosed
        self._cache[k] = float(a)
        return self._cache[k]

    def _by_counts(self, a: float, b: float, closed: bool, r: int) -> float:
        counts: dict[float, int] = {}
        for blk in self.blocks():
            v = np.asarray(blk, dtype=np.float64)
            u, c = np.unique(v[self._in(v, a, b, closed)], return_counts=True)
            for x, m in zip(u.tolist(), c.tolist()):
                counts[x] = counts.get(x, 0) + m
        for x in sorted(counts):
            if r < counts[x]:
                return x
            r -= counts[x]
        raise AssertionError("rank beyond the values counted")

    def median(self, scale: Callable | None = None) -> float:
        """``np.median`` of the values (after ``scale``, a monotone map such as ``v / 1e3``)."""
        if self.nan or self.n == 0:
            return float("nan")
        n = self.n
        conv = scale if scale is not None else np.float64
        if n % 2:
            return float(conv(np.float64(self.kth(n // 2))))
        a, b = conv(np.float64(self.kth(n // 2 - 1))), conv(np.float64(self.kth(n // 2)))
        return float(np.add.reduce(np.array([a, b], dtype=np.float64)) / 2)

    def percentile(self, q: float, scale: Callable | None = None) -> float:
        """``np.percentile(values, q)`` (method 'linear'), values after ``scale`` (monotone)."""
        if self.nan or self.n == 0:
            return float("nan")
        n = self.n
        conv = scale if scale is not None else np.float64
        quant = np.true_divide(q, 100)
        virtual = np.asanyarray((n - 1) * quant)
        prev = np.floor(virtual)
        if virtual >= n - 1:
            ip = inx = n - 1
        elif virtual < 0:
            ip = inx = 0
        else:
            ip, inx = int(prev), int(prev) + 1
        a = np.float64(conv(np.float64(self.kth(ip))))
        b = np.float64(conv(np.float64(self.kth(inx))))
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
        for k in range(0, x.size, 8192):          # Python floats for 8 k samples at a time
            for i, xi in enumerate(x[k:k + 8192].tolist(), k):
                yi = b0 * xi + b1 * x1 + b2 * x2 - a1 * y1 - a2 * y2
                x2, x1 = x1, xi
                y2, y1 = y1, yi
                y[i] = yi
        self.state = (x1, x2, y1, y2)
        return y


# -- the acceptance metrics over blocks -------------------------------------------------------

STREAMED = ("fig8", "fig9", "fig10")
"""Families ``summarize_blocks`` computes; fig7 (crossing searches) is left to logs/metrics.summarize."""


class _Scratch:
    """A float64 column in an unlinked temporary file: written at row offsets, read in blocks."""

    def __init__(self, n: int) -> None:
        import tempfile
        self.n = n
        self.f = tempfile.TemporaryFile(prefix="hil-summary-")

    def write(self, i: int, a: np.ndarray) -> None:
        self.f.seek(i * 8)
        self.f.write(np.ascontiguousarray(a, dtype=np.float64).tobytes())

    def read(self, i: int, j: int) -> np.ndarray:
        self.f.seek(i * 8)
        return np.frombuffer(self.f.read((j - i) * 8), dtype=np.float64).copy()

    def close(self) -> None:
        self.f.close()


def lowpass_zero_phase_blocks(src: ColumnSource, name: str, fs: float, fc: float = 12.0) -> _Scratch:
    """``metrics.lowpass_zero_phase`` of column ``name``, bit for bit, into a scratch file."""
    from hybrid_hil.logs.metrics import butter2_lowpass_coeffs
    b, a = butter2_lowpass_coeffs(fs, fc)
    fwd, out = _Scratch(src.n), _Scratch(src.n)
    try:
        bq = Biquad(b, a)
        for i, j in src.ranges():
            fwd.write(i, bq.run(src.read(name, i, j)))
        bq = Biquad(b, a)
        for i, j in reversed(list(src.ranges())):
            out.write(i, bq.run(fwd.read(i, j)[::-1].copy())[::-1])
    finally:
        fwd.close()
    return out


def summarize_blocks(experiment: str, src: ColumnSource, windows: dict | None = None,
                     **params: float) -> dict[str, float]:
    """``metrics.summarize`` for fig8 / fig9 / fig10 over a ``ColumnSource``, the same floats.

    ``src`` names "t", "force_x", "force_x_d", "pos_y", "pos_y_d" and, where the truth
    is known, "contact".  Memory: a few blocks, the filtered force in a scratch file.
    """
    from hybrid_hil.logs.metrics import MetricError
    if experiment not in STREAMED:
        raise MetricError(f"experiment: {experiment!r} is not one of {STREAMED} (blockwise)")
    n = src.n
    if n == 0:
        raise MetricError("empty arrays")
    if n < 2:
        raise MetricError("need at least two samples for a sample rate")
    # the sample rate and the last sample's interval: the median spacing (metrics.sample_rate)
    def spacings():
        prev = None
        for i, j in src.ranges():
            t = src.read("t", i, j)
            yield np.diff(t) if prev is None else np.diff(t, prepend=prev)
            prev = t[-1]
    spacing = OrderStats(spacings)
    t_first_contact = None
    have_contact = "contact" in src.columns
    for i, j in src.ranges():
        t = src.read("t", i, j)
        prev = t[-1]
        flag = (src.read("contact", i, j) != 0) if have_contact else (src.read("force_x", i, j) > 0.0)
        hit = np.flatnonzero(flag & (t >= 0.0))
        if hit.size:
            t_first_contact = float(t[hit[0]])
            break
    prev = src.read("t", src.n - 1, src.n)[0]
    end = float(prev)
    med = spacing.median()
    if not med > 0:
        raise MetricError("time must increase")
    fs = 1.0 / med
    t_first = t_first_contact if t_first_contact is not None else 0.0
    filtered = lowpass_zero_phase_blocks(src, "force_x", fs, 12.0) if fs > 24.0 else None
    try:
        def fx(i, j):
            return filtered.read(i, j) if filtered is not None else src.read("force_x", i, j)
        return _summarize_blocks(experiment, src, fx, t_first, end, med, windows, params)
    finally:
        if filtered is not None:
            filtered.close()


def tracking_rms_blocks(src: ColumnSource, y: str, setpoint: str, t0: float | None = None,
                        t1: float | None = None) -> float:
    """``metrics.tracking_rms(t, y, setpoint, t0, t1)`` over a ``ColumnSource``, the same float."""
    count = 0
    for i, j in src.ranges():
        count += int(np.count_nonzero(_window_mask(src.read("t", i, j), t0, t1)))
    if src.n == 0:
        from hybrid_hil.logs.metrics import MetricError
        raise MetricError("empty arrays")
    if count == 0:
        raise _no_samples(t0, t1)
    acc = PairwiseSum(count)
    for i, j in src.ranges():
        m = _window_mask(src.read("t", i, j), t0, t1)
        e = src.read(y, i, j)[m] - src.read(setpoint, i, j)[m]
        acc.add(e * e)
    return float(np.sqrt(acc.total() / count))


def _window_mask(t: np.ndarray, t0: float | None, t1: float | None) -> np.ndarray:
    lo = -np.inf if t0 is None else t0
    hi = np.inf if t1 is None else t1
    return (t >= lo) & (t <= hi)


def _no_samples(t0, t1):
    from hybrid_hil.logs.metrics import MetricError
    lo = -np.inf if t0 is None else t0
    hi = np.inf if t1 is None else t1
    return MetricError(f"no samples in the window [{lo}, {hi}] s")


def _summarize_blocks(experiment, src, fx, t_first, end, med, windows, params):
    from hybrid_hil.logs.metrics import MetricError
    settle = params.get("settle", 0.5)
    have_contact = "contact" in src.columns
    # what each metric needs, by pass: pass 1 counts windows and takes the maxima and the
    # coupling's samples; pass 2 feeds the pairwise sums (their counts known after pass 1)
    maxes: dict[str, tuple[float | None, float | None, str]] = {}   # name -> (t0, t1, "force"|"pos")
    rms: dict[str, tuple[float | None, float | None, str]] = {}
    win: dict[str, list[float]] = {}
    if experiment == "fig8":
        m0, m1 = params.get("motion_start", 1.0), params.get("motion_end", 3.0)
        edge = params.get("edge", 0.1)
        maxes.update(max_err_moving_N=(m0 + edge, m1 - edge, "force"),
                     max_err_moving_incl_edges_N=(m0, m1 + edge, "force"),
                     max_err_after_N=(m1 + settle, None, "force"))
        win.update(max_err_moving_N=[m0 + edge, m1 - edge], max_err_moving_incl_edges_N=[m0, m1 + edge],
                   max_err_after_N=[m1 + settle, end])
        order = ["max_err_moving_N", "max_err_moving_incl_edges_N", "max_err_after_N"]
    elif experiment == "fig9":
        t_step = params.get("step_at", 1.0)
        rms["pos_rms_m"] = (0.0, None, "pos")
        maxes["pos_max_m"] = (0.0, None, "pos")
        maxes["force_err_settled_N"] = (t_step + settle, None, "force")
        win.update(pos_rms_m=[0.0, end], pos_max_m=[0.0, end], coupling_m=[t_step - 0.2, t_step + 0.3],
                   force_err_settled_N=[t_step + settle, end])
        order = ["pos_rms_m", "pos_max_m", "coupling_m", "force_err_settled_N"]
    else:   # fig10
        rms["rms_err_N"] = (0.0, None, "force")
        maxes["max_err_N"] = (0.0, None, "force")
        win.update(rms_err_N=[0.0, end], max_err_N=[0.0, end])
        order = ["rms_err_N", "max_err_N"]
    counts = {k: 0 for k in rms}
    best = {k: None for k in maxes}
    seen = {k: False for k in maxes}
    pre_t, pre_e, post_t, post_e = [], [], [], []
    lost_n = after_first = 0
    for i, j in src.ranges():
        t = src.read("t", i, j)
        e = {"force": fx(i, j) - src.read("force_x_d", i, j)}
        if experiment == "fig9":
            e["pos"] = src.read("pos_y", i, j) - src.read("pos_y_d", i, j)
            pre = _window_mask(t, t_step - 0.2, t_step)
            post = (t > t_step) & (t <= t_step + 0.3)
            if pre.any():
                pre_t.append(t[pre]), pre_e.append(e["pos"][pre])
            if post.any():
                post_t.append(t[post]), post_e.append(e["pos"][post])
        for k, (t0, t1, what) in maxes.items():
            m = _window_mask(t, t0, t1)
            if m.any():
                v = np.abs(e[what][m]).max()
                best[k] = v if best[k] is None else np.maximum(best[k], v)
                seen[k] = True
        for k, (t0, t1, _) in rms.items():
            counts[k] += int(np.count_nonzero(_window_mask(t, t0, t1)))
        flag = (src.read("contact", i, j) != 0) if have_contact else (src.read("force_x", i, j) > 0.0)
        lost_n += int(np.count_nonzero(~flag & (t >= t_first)))
        after_first += int(np.count_nonzero(t >= t_first))
    if after_first == 0:
        raise _no_samples(t_first, None)
    out: dict[str, float] = {}
    for k, (t0, t1, _) in maxes.items():
        if not seen[k]:
            raise _no_samples(t0, t1)
        out[k] = float(best[k])
    sums = {}
    for k, (t0, t1, _) in rms.items():
        if counts[k] == 0:
            raise _no_samples(t0, t1)
        sums[k] = PairwiseSum(counts[k])
    lost = PairwiseSum(lost_n)
    for i, j in src.ranges():
        t = src.read("t", i, j)
        for k, (t0, t1, what) in rms.items():
            m = _window_mask(t, t0, t1)
            ev = (fx(i, j) - src.read("force_x_d", i, j)) if what == "force" else \
                (src.read("pos_y", i, j) - src.read("pos_y_d", i, j))
            ev = ev[m]
            sums[k].add(ev * ev)
        if lost_n:
            flag = (src.read("contact", i, j) != 0) if have_contact else (src.read("force_x", i, j) > 0.0)
            # each sample's interval to the next (the last: the median spacing), metrics.time_out_of_contact
            tn = src.read("t", i + 1, min(j + 1, src.n))
            if tn.size < t.size:
                tn = np.append(tn, t[-1] + med)
            dt = tn - t
            lost.add(dt[~flag & (t >= t_first)])
    for k in rms:
        out[k] = float(np.sqrt(sums[k].total() / counts[k]))
    if experiment == "fig9":
        if not pre_t:
            raise _no_samples(t_step - 0.2, t_step)
        ta, ea = np.concatenate(pre_t), np.concatenate(pre_e)
        if ta.size < 2:
            raise MetricError("coupling: fewer than two samples before the step")
        if not post_t:
            raise MetricError("coupling: no samples after the step")
        slope, icpt = np.polyfit(ta - t_step, ea, 1)
        tp, ep = np.concatenate(post_t), np.concatenate(post_e)
        out["coupling_m"] = float(np.abs(ep - (icpt + slope * (tp - t_step))).max())
    out = {k: out[k] for k in order}
    out["contact_lost_s"] = float(lost.total())
    win["contact_lost_s"] = [t_first, end]
    if windows is not None:
        windows.update({k: [float(a), float(b)] for k, (a, b) in win.items()})
    return out
