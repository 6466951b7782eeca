"""The loop's per-cycle rows in bounded memory: chunks spilled to temporary files off the loop thread.

The control loop hands one plain tuple per cycle to ``CycleLog.add`` (a list
append).  Every ``chunk`` rows the full list is handed to a spill thread,
which turns it into one array per column (``COLUMNS``) and appends each
column's bytes to an unlinked temporary file of its own; the loop goes on
with a fresh list.  Memory is then one or two chunks of tuples whatever the
length of the run (a 1 h run at 1 kHz keeps ~4096 rows, not 3.6 million).

``arrays()`` at the end gives one array per column, exactly the values the
rows held (the same conversions as one big ``np.asarray`` over all rows, so
the end-of-run metrics are bit-identical to building them from a full list):
plain in-memory arrays for a short run, read-only ``np.memmap`` views of the
files for a long one (the kernel pages them in as the metrics read them).
"""
from __future__ import annotations

import queue
import tempfile
import threading

import numpy as np

COLUMNS = ("t", "tick", "x", "f", "x_d", "f_d", "tau", "contact",
           "period_ns", "lateness_ns", "compute_ns", "latency_ns", "missed")
VECTORS = ("x", "f", "x_d", "f_d", "tau")
CHUNK = 4096
IN_MEMORY_BYTES = 64 << 20
"""Runs whose columns take less than this come back as plain arrays; longer ones as memmaps."""


def _dtype(name: str):
    if name in VECTORS or name == "t":
        return np.float64
    if name == "contact":
        return np.bool_
    return np.int64


def columns(rows: list[tuple], n_dof: int) -> dict[str, np.ndarray]:
    """The per-cycle tuples as one array per column (vectors as n x N arrays)."""
    if not rows:
        return {c: (np.zeros((0, n_dof)) if c in VECTORS else np.zeros(0, dtype=_dtype(c))) for c in COLUMNS}
    out = {}
    for name, col in zip(COLUMNS, zip(*rows)):
        a = np.asarray(col, dtype=_dtype(name))
        out[name] = a.reshape(len(rows), -1) if name in VECTORS else a
    return out


class CycleLog:
    """Rows in, columns out, bounded memory in between (module docstring)."""

    def __init__(self, n_dof: int, chunk: int = CHUNK, in_memory_bytes: int = IN_MEMORY_BYTES) -> None:
        self.n_dof = n_dof
        self.chunk = chunk
        self.in_memory_bytes = in_memory_bytes
        self.rows: list[tuple] = []
        self._prev: list[tuple] = []
        self.spilled = 0
        self._files = None
        self._q: queue.Queue | None = None
        self._thread: threading.Thread | None = None
        self._error: BaseException | None = None
        self._widths: dict[str, int] = {}

    def __len__(self) -> int:
        return self.spilled + len(self.rows)

    # -- the loop's side ------------------------------------------------------------------
    def add(self, row: tuple) -> None:
        rows = self.rows
        rows.append(row)
        if len(rows) >= self.chunk:
            self._hand_over()

    def last(self, n: int) -> list[tuple]:
        """The last n rows (for the safe stop's event)."""
        if len(self.rows) >= n:
            return self.rows[-n:]
        return (self._prev + self.rows)[-n:]

    def _hand_over(self) -> None:
        full = self.rows
        self._prev = full
        self.rows = []
        if self._thread is None:
            self._files = {c: tempfile.TemporaryFile(prefix=f"hil-cycles-{c}-") for c in COLUMNS}
            self._q = queue.Queue(maxsize=4)     # at most 4 chunks waiting: back-pressure, never unbounded
            self._thread = threading.Thread(target=self._spill_loop, name="hil-cyclelog", daemon=True)
            self._thread.start()
        self._q.put(full)
        self.spilled += len(full)

    def write_columns(self, cols: dict[str, np.ndarray]) -> None:
        """Append one block given as columns (each ``COLUMNS`` name, vectors n x N), synchronously.

        For benches and tests that build a long log without the loop's tuples; the
        loop itself only calls ``add``.  Mixing it with ``add`` is not supported.
        """
        if self._files is None:
            self._files = {c: tempfile.TemporaryFile(prefix=f"hil-cycles-{c}-") for c in COLUMNS}
            self._thread = threading.Thread(target=self._spill_loop, name="hil-cyclelog", daemon=True)
            self._q = queue.Queue(maxsize=4)
            self._thread.start()
        n = len(cols["t"])
        for name in COLUMNS:
            a = np.ascontiguousarray(cols[name], dtype=_dtype(name))
            if name in VECTORS:
                a = a.reshape(n, -1)
                self._widths[name] = a.shape[1]
            self._files[name].write(a.tobytes())
        self.spilled += n

    # -- the spill thread -----------------------------------------------------------------
    def _spill_loop(self) -> None:
        while True:
            rows = self._q.get()
            if rows is None:
                return
            try:
                self._write(rows)
            except BaseException as exc:   # noqa: BLE001 - reported by arrays()
                self._error = exc

    def _write(self, rows: list[tuple]) -> None:
        for name, a in columns(rows, self.n_dof).items():
            if a.ndim == 2:
                self._widths[name] = a.shape[1]
            self._files[name].write(np.ascontiguousarray(a).tobytes())

    # -- the end --------------------------------------------------------------------------
    def arrays(self) -> dict[str, np.ndarray]:
        """Every row as columns (see the module docstring); ends the spill thread."""
        if self._thread is None:
            return columns(self.rows, self.n_dof)
        self._q.put(None)
        self._thread.join()
        self._thread = None
        if self._error is not None:
            raise OSError(f"per-cycle log spill failed: {self._error}") from self._error
        if self.rows:
            self._write(self.rows)
            self.spilled += len(self.rows)
            self.rows = []
        n = self.spilled
        per_row = sum(np.dtype(_dtype(c)).itemsize * (self._widths.get(c, 1)) for c in COLUMNS)
        small = n * per_row <= self.in_memory_bytes
        out = {}
        for name in COLUMNS:
            f = self._files[name]
            f.flush()
            shape = (n, self._widths[name]) if name in VECTORS else (n,)
            if small:
                f.seek(0)
                out[name] = np.frombuffer(f.read(), dtype=_dtype(name)).reshape(shape).copy()
                f.close()
            else:
                out[name] = np.memmap(f, dtype=_dtype(name), mode="r", shape=shape)
        return out
