"""The node's answer to a SYNC compiled in one numba kernel (a pure model: no I/O, no clock).

One call does what sim_node/node.py's per-SYNC path does in Python, in the same order and with the
same floating-point operations, so the frames are bit-identical:

1. the plant over one control period: ``_integrate`` of sim_node/plant.py (eqs 5-9, 11), the same
   kernel ``ArmPlant.advance_steps`` calls;
2. the plant's outputs (``ArmPlant.outputs``): the sensed wrist force ^H F = -Kw R^T (p - Lambda(q)),
   the penetration into the surface (eq 9), the contact force;
3. the finite check of q and ^H F (the node's internal fault when it fails);
4. the encoders (sim_node/encoders.py: round(q / resolution) * resolution) and the wrist's eight
   gauge counts for the planar force (``WristSensor.counts_from_planar``: the same noise sample,
   rounding half up, clipping, stuck gauges);
5. the three sensor frames packed as drivers/contract.py's generated codecs pack them (the DBC's
   layouts, taken from the contract at load: ``frame_layout``), with each frame's E2E Profile 1
   alive counter and CRC (drivers/e2e.py's table and data-ID prefix).

It commits the sensor side (counters; the caller moves the noise index) only when every value fits
its signal: a value the DBC cannot carry (an encoder beyond its range) returns ``ENCODE`` and the
node takes its Python path for that SYNC, which raises the codec's own ``EncodeError``.  The
node's state machine, watchdog, limit checks, fault injection and the sending stay in Python.
Under NUMBA_DISABLE_JIT=1 this is the same code in pure Python (tests/sim_node/test_node.py checks
the kernel's frames against the Python path's either way).
"""
from __future__ import annotations

import math
import os

import numpy as np
from numba import njit

from hybrid_hil.drivers import e2e
from hybrid_hil.sim_node import plant as _plant
from hybrid_hil.sim_node.plant import _integrate

OK, NOT_FINITE, ENCODE, BAD_TAU = 0, 1, 2, 3
"""``answer_sync``'s status: frames packed; plant state not finite; a value outside its signal; tau not finite."""

# F, the constants (float64): geometry and surface, encoder resolution, then the wrist's tables
F_H, F_DX, F_DY, F_L, F_KW, F_KR, F_R1, F_R2, F_GLO, F_GHI = range(10)
F_BASE = 10                  # 8 no-load counts, then 8 counts per N of ^H Fx, then 8 per N of ^H Fy
F_LAYOUT = F_BASE + 24       # the three frames' layouts: MAX_SIGNALS x SIG_FIELDS each
MAX_SIGNALS = 5
SIG_FIELDS = 6               # start bit, length, scale, offset, lowest raw value, highest raw value
FRAME_BYTES = 8
# I, the integers (int64): CRC table, the frames' data-ID prefixes, lengths and signal counts
I_TABLE = 0
I_PREFIX = 256
I_LENGTH = 259
I_NSIG = 262
I_SIZE = 265
# out (float64): the plant's outputs after the period
O_Q1, O_Q2, O_Q1D, O_Q2D, O_HX, O_HY, O_FX, O_FY, O_CONTACT, O_PEN, O_STUCK1, O_STUCK2 = range(12)
O_SIZE = 12


def frame_layout(codec) -> list[list[float]]:
    """A frame's payload signals as the kernel packs them: (start, length, scale, offset, lo, hi) each,
    straight from the contract's codec (the DBC), padded to MAX_SIGNALS rows."""
    rows = [[float(s.start), float(s.length), s.scale, s.offset, float(lo), float(hi)]
            for s, (lo, hi) in zip(codec.payload, codec.raw_bounds)]
    if len(rows) > MAX_SIGNALS or codec.length > FRAME_BYTES:
        raise ValueError(f"{codec.name}: {len(rows)} signals in {codec.length} bytes do not fit the sync kernel")
    return rows + [[0.0] * SIG_FIELDS] * (MAX_SIGNALS - len(rows))


def build_tables(plant, wrist, resolution, codecs) -> tuple[np.ndarray, np.ndarray]:
    """(F, I) for ``answer_sync``: the plant's geometry and surface direction, the encoder resolution, the
    wrist's tables and the three frames' layouts, CRC prefixes and lengths (from the contract)."""
    p = plant.params
    dx, dy = plant._dir
    f = [plant._h, dx, dy, p.geometry.link_offset, p.Kw, p.Kr,
         float(resolution[0]), float(resolution[1]), float(wrist._lo), float(wrist._hi)]
    f += wrist._base_l + wrist._sx_l + wrist._sy_l
    for codec in codecs:
        for row in frame_layout(codec):
            f += row
    ints = list(e2e.CRC_TABLE) + [e2e.crc8_prefix(c.data_id) for c in codecs] + [c.length for c in codecs] \
        + [len(c.payload) for c in codecs]
    return np.array(f, dtype=np.float64), np.array(ints, dtype=np.int64)


@njit(cache=True)
def _pack(F, I, frame, values, counter, frames):
    """One frame of the contract: ``MessageCodec.pack(counter, *values)`` into frames[8 frame:], CRC in
    byte 0.  False (nothing written) when a value does not fit its signal."""
    base = F_LAYOUT + frame * MAX_SIGNALS * SIG_FIELDS
    w = int(counter % 15) << 8     # int(): a Python int under NUMBA_DISABLE_JIT (a numpy int64 would overflow)
    for i in range(I[I_NSIG + frame]):
        row = base + i * SIG_FIELDS
        start = int(F[row])
        length = int(F[row + 1])
        # (v - offset) / scale rounded half to even, as the codec's round(); v - 0.0 and v / 1.0 are v
        y = (values[i] - F[row + 3]) / F[row + 2]
        if not (F[row + 4] - 1.0 <= y <= F[row + 5] + 1.0):    # NaN and the far out of range too
            return False
        r = round(y)
        if not (F[row + 4] <= r <= F[row + 5]):
            return False
        w |= (r & ((1 << length) - 1)) << start
    n = I[I_LENGTH + frame]
    crc = I[I_PREFIX + frame]
    for j in range(1, n):
        crc = I[I_TABLE + (crc ^ ((w >> (8 * j)) & 255))]
    o = frame * FRAME_BYTES
    frames[o] = crc
    for j in range(1, n):
        frames[o + j] = (w >> (8 * j)) & 255
    return True


@njit(cache=True)
def answer_sync(n, tau1, tau2, tick, xs, k, freeze, x, stuck, p, F, I, counters, gstuck, noise, out, frames):
    """Advance the plant n steps with (tau1, tau2) held, then sense and pack the SYNC's three frames.

    xs: the surface's position (n > 0: a fixed surface, the same all period; n = 0: the caller
    advanced the plant, xs is where ``outputs`` puts the surface); k: the wrist's noise index (its
    8 samples noise[k:k + 8]); freeze: the frozen-counter fault; counters: the three frames' alive
    counters (in place); gstuck: the wrist's stuck gauges (-1: free).  Writes the
    plant's outputs to ``out`` and the frames (JointEncoders, GaugesA, GaugesB: 8 bytes each) to
    ``frames``; returns OK, NOT_FINITE, ENCODE or BAD_TAU (module docstring)."""
    if not (math.isfinite(tau1) and math.isfinite(tau2)):
        return BAD_TAU
    if n > 0:
        _integrate(n, F[F_H], x, stuck, tau1, tau2, p, xs, 0.0, F[F_DX], F[F_DY])
    # ArmPlant.outputs, the same operations in the same order
    q1 = x[0]
    q2 = x[1]
    hx = x[4]
    hy = x[5]
    l = F[F_L]
    c = math.cos(q1)
    s = math.sin(q1)
    ex = hx - (q2 * c + l * s)
    ey = hy - (q2 * s - l * c)
    pen = hx * F[F_DX] + hy * F[F_DY] - xs
    kw = F[F_KW]
    fx = -kw * (c * ex + s * ey)
    fy = -kw * (-s * ex + c * ey)
    out[O_Q1] = q1
    out[O_Q2] = q2
    out[O_Q1D] = x[2]
    out[O_Q2D] = x[3]
    out[O_HX] = hx
    out[O_HY] = hy
    out[O_FX] = fx
    out[O_FY] = fy
    out[O_CONTACT] = F[F_KR] * pen if pen > 0.0 else 0.0
    out[O_PEN] = pen
    out[O_STUCK1] = stuck[0]
    out[O_STUCK2] = stuck[1]
    if not (math.isfinite(q1) and math.isfinite(q2) and math.isfinite(fx) and math.isfinite(fy)):
        return NOT_FINITE
    # the encoders, quantized to their resolution
    r1 = F[F_R1]
    r2 = F[F_R2]
    values = np.empty(MAX_SIGNALS, dtype=np.float64)
    values[0] = tick & 1023
    y1 = q1 / r1
    y2 = q2 / r2
    if not (abs(y1) < 2.0 ** 52 and abs(y2) < 2.0 ** 52):
        return ENCODE              # far outside any encoder's signal (and round() would overflow int64)
    values[1] = round(y1) * r1
    values[2] = round(y2) * r2
    # the alive counters as they would be after this SYNC (committed only if all three frames pack)
    c0 = counters[0]
    c1 = counters[1]
    c2 = counters[2]
    if not freeze:
        c0 = (c0 + 1) % 15
        c1 = (c1 + 1) % 15
        c2 = (c2 + 1) % 15
    if not _pack(F, I, 0, values, c0, frames):
        return ENCODE
    # the wrist: floor(b + sx Fx + sy Fy + noise + 0.5), clipped to the ADC, stuck gauges held
    lo = F[F_GLO]
    hi = F[F_GHI]
    g = tick & 15
    for half in range(2):
        values[0] = g
        for j in range(4):
            i = 4 * half + j
            v = F[F_BASE + i] + F[F_BASE + 8 + i] * fx + F[F_BASE + 16 + i] * fy + noise[k + i] + 0.5
            if not math.isfinite(v):
                return ENCODE           # math.floor raises on the Python path
            # clip(floor(v)) without flooring a huge v: floor(v) < lo iff v < lo, > hi iff v >= hi + 1
            if v < lo:
                q = lo
            elif v >= hi + 1.0:
                q = hi
            else:
                q = float(math.floor(v))
            if gstuck[i] >= 0:
                q = float(gstuck[i])
            values[1 + j] = q
        if not _pack(F, I, 1 + half, values, c1 if half == 0 else c2, frames):
            return ENCODE
    counters[0] = c0
    counters[1] = c1
    counters[2] = c2
    return OK


def _stamp_with_callees(kernel, *modules) -> None:
    """numba's on-disk cache of ``kernel`` is keyed on its own file's stamp (mtime, size) only, and
    the compiled code includes the kernels it calls (the plant's ``_integrate``): make the key
    include their files too, so an edit of sim_node/plant.py recompiles this kernel instead of
    loading a stale one."""
    try:
        cache_file = kernel._cache._cache_file
    except AttributeError:          # NUMBA_DISABLE_JIT=1: a plain function, nothing cached
        return
    stamps = []
    for m in modules:
        st = os.stat(m.__file__)
        stamps.append((st.st_mtime, st.st_size))
    cache_file._source_stamp = (cache_file._source_stamp, *stamps)


_stamp_with_callees(answer_sync, _plant)
