"""Recorded messages as columns: the bulk decode behind ``hil replay`` (no Python object per message).

``LogReader.collect_columns`` (logs/reader.py) hands every decompressed chunk
to a ``ColumnCollector``: the chunk's records are walked once (``walk``: one
``struct`` unpack per record, no decode; for long files the compiled twin in
logs/chunkwalk.py), the message offsets are gathered in batches of a few MB,
and per channel and payload length the payloads are copied into one
``(n, length)`` byte array each (``_rows_at``: one row copy each; the raw
chunk bytes are not kept).  At the end each such group is decoded in bulk:

- a message *shape* (logs/ros2.py's ``_Plan``: every field at a fixed offset
  for the counts the first message of the group has) becomes a numpy
  structured dtype, one field per value the decoder reads; rows whose counts
  (and CDR header) match are decoded by that view, all at once;
- rows of another shape get a shape of their own (up to ``_SHAPES_MAX`` per
  group); the rest, and every group too small to pay for a shape, are decoded
  one by one by the reader's own decoder (``ros2.DECODERS``): the same tuple,
  the same ``DecodeError`` (counted as undecodable);
- CAN frames (``dec_frame`` has no plan: its layout is set by the header's
  frame_id length) get their shape from that length.

``KeyColumns`` is one topic key's messages in file order: ``t`` (log times)
and, when every message has the one shape (``uniform``), ``element(j)``: the
payload tuple's j-th item (or the whole payload) as an array, the same numbers
``np.array`` of the decoded tuples gives; ``frames()``: CAN frames as arrays
(any mix of layouts).  ``rows()`` builds
the old ``[(log_time, payload), ...]`` list (``LogReader.collect``'s) from the
columns, for the consumers that want tuples (CSV, plots, the task summary).

The layouts come from logs/ros2.py's own decoder machinery (``_Trace``, ``_Flat``,
``_M``, ``_expr``), so a decoder change there is followed here; tests/logs/
test_columns.py checks the result against ``LogReader.collect`` message by message.

Memory: the payload bytes of the decoded messages (about the decompressed size
of the file less the 31-byte record headers) plus a batch of chunks; no chunk
or per-message object is kept.
"""
from __future__ import annotations

import struct
from typing import Any, Callable

import numpy as np

from hybrid_hil.logs import ros2

_DATA = 31
"""Message record: opcode u8, length u64, channel u16, sequence u32, log time u64, publish time u64, data."""
_HDR = np.dtype({"names": ["length", "cid", "t"], "formats": ["<u8", "<u2", "<u8"], "offsets": [1, 9, 15],
                 "itemsize": _DATA})
_BATCH_BYTES = 8 << 20
"""Decompressed chunks gathered before their messages are sorted out (bounded memory)."""
_MIN_BULK = 8
"""A (channel, length) group with fewer messages in the whole file is decoded one by one (a shape costs
more than it saves); counted over the file, not per batch, so that where chunks close does not matter."""
_SHAPES_MAX = 4
_NP_CODE = {"d": "<f8", "f": "<f4", "Q": "<u8", "q": "<i8", "I": "<u4", "i": "<i4", "H": "<u2", "h": "<i2",
            "B": "u1", "b": "i1", "?": "?"}

_RAW_FN = {t: getattr(ros2, d.__name__) for t, d in ros2.DECODERS.items()}
"""msg_type -> the undecorated decoder (``ros2._safe`` keeps its name), which takes the reader ``R``."""


WALK_ERRORS = ("", "record runs past the end of its chunk", "message record shorter than its header",
               "trailing bytes at the end of a chunk")
_REC = struct.Struct("<BQ")


def walk_py(records: bytes) -> tuple:
    """``chunkwalk.walk_kernel`` in plain Python (``struct``): what runs when numba's JIT is disabled, and for the
    first ``KERNEL_AFTER`` records of a file (the kernel's load would cost more)."""
    offs: list[int] = []
    add = offs.append
    other: list[tuple[int, int]] = []     # (index, opcode) of the records that are not messages (rare)
    p = 0
    n = len(records)
    unpack = _REC.unpack_from
    err = 0
    while p + 9 <= n:
        op, length = unpack(records, p)
        end = p + 9 + length
        if end > n:
            err = 1
            break
        if op != 5:
            other.append((len(offs), op))
        elif length < 22:
            err = 2
            break
        add(p)
        p = end
    if err == 0 and p != n:
        err = 3
    ops = np.full(len(offs), 5, dtype=np.uint8)
    for i, op in other:
        ops[i] = op
    return np.array(offs, dtype=np.int64), ops, err


KERNEL_AFTER = 2_000_000
"""Records walked in Python before the kernel takes over: loading the compiled kernel from numba's
cache costs ~0.4 s (its first call in a process), the Python walk ~0.16 us a record."""


def walk(records: bytes, kernel: bool = True) -> tuple:
    """(offsets, opcodes, error) of a decompressed chunk's records: the kernel (logs/chunkwalk.py, numba,
    imported only here), or (``kernel`` false, or numba's JIT disabled) its twin in Python; the same arrays."""
    if not kernel:
        return walk_py(records)
    from hybrid_hil.logs.chunkwalk import JIT, walk_kernel
    if not JIT:
        return walk_py(records)
    return walk_kernel(np.frombuffer(records, dtype=np.uint8))


def _rows_at(buf: np.ndarray, starts: np.ndarray, length: int) -> np.ndarray:
    """``buf[s:s + length]`` for every start, as one (n, length) array: one row copy each (a strided
    view of every window of the buffer, indexed on its first axis)."""
    if length == 0:
        return np.zeros((starts.size, 0), dtype=np.uint8)
    windows = np.lib.stride_tricks.as_strided(buf, shape=(buf.size - length + 1, length), strides=(1, 1),
                                              writeable=False)
    return windows[starts]


class Shape:
    """One message layout: a structured dtype over the payload bytes, one field ``v<i>`` per value the
    decoder reads (``struct`` order), the counts that layout needs, and how the payload is built."""

    __slots__ = ("dtype", "checks", "ops", "build", "fn", "tree", "blobs", "offsets", "kinds")

    def __init__(self, fields: list[tuple[int, str]], length: int, checks: list[tuple[int, int]],
                 ops: tuple, build: Callable | None, fn: Callable | None, tree: Any, kinds: tuple = ()) -> None:
        self.dtype = np.dtype({"names": [f"v{i}" for i in range(len(fields))], "formats": [f for _, f in fields],
                               "offsets": [o for o, _ in fields], "itemsize": length})
        self.checks = checks
        """(value index, expected count) a row must have to fit."""
        self.ops = ops
        self.build = build
        self.fn = fn
        self.tree = tree
        """The decoder's output over value indices (ints) where it only passes values through, else None."""
        self.blobs = {i: (o, int(f[1:])) for i, (o, f) in enumerate(fields) if f.startswith("V")}
        self.offsets = [o for o, _ in fields]
        self.kinds = kinds
        """(kind, struct code, count) of each read of the decoder, as ``ops`` (p: values, u: a count, s: text)."""

    def fits(self, rows: np.ndarray, view: np.ndarray) -> np.ndarray:
        ok = rows[:, 1] == 1 if self.fn is not None else np.ones(rows.shape[0], bool)
        for i, want in self.checks:
            ok &= view[f"v{i}"] == want
        return ok

    def payload(self, data: bytes, v: tuple) -> Any:
        if self.build is not None:
            return self.build(v)
        return self.fn(data, ros2._Flat(data, v, self.ops))


def plan_shape(fn: Callable, data: bytes) -> Shape | None:
    """The shape of ``data`` for decoder ``fn`` (as ros2._Plan traces it), or None (no sequential layout)."""
    try:
        trace = ros2._Trace(data)
        fn(data, lambda d: trace)
    except (ros2.DecodeError, struct.error, UnicodeDecodeError, IndexError, ValueError):
        return None
    fields: list[tuple[int, str]] = []
    ops: list[tuple[int, int]] = []
    checks: list[tuple[int, int]] = []
    pos = 0
    markers: list[Any] = []
    kinds: list[tuple] = []
    for op in trace.ops:
        kind, off = op[0], op[1]
        kinds.append((kind, op[2], op[3]) if kind == "p" else (kind, "", 1))
        if off < pos:
            return None
        i = len(fields)
        if kind == "p":
            _, _, code, n, size = op
            if code not in _NP_CODE:
                return None
            fields.extend((off + size * k, _NP_CODE[code]) for k in range(n))
            ops.append((i, i + n))
            markers.extend(ros2._M(i + k) for k in range(n))
            pos = off + size * n
        elif kind == "u":
            fields.append((off, "<u4"))
            ops.append((i, i + 1))
            checks.append((i, op[2]))
            markers.append(op[2])
            pos = off + 4
        else:
            fields.append((off, f"V{op[2]}"))
            ops.append((i, i + 1))
            markers.append(ros2._M(i, text=True))
            pos = off + op[2]
    build = tree = None
    try:
        out = fn(b"\x00\x01\x00\x00", ros2._MarkerFlat(b"", tuple(markers), tuple(ops)))
        build = eval(f"lambda v: {ros2._expr(out)}", {})   # noqa: S307 - built from markers, as ros2._Plan
        tree = _tree(out)
    except Exception:   # noqa: BLE001 - a decoder that computes on its values: rows replay it over _Flat
        build = None
    return Shape(fields, len(data), checks, tuple(ops), build, fn, tree, tuple(kinds))


def _tree(obj: Any) -> Any:
    """A marker output -> the same structure with value indices (str for text, ints as constants)."""
    if isinstance(obj, ros2._M):
        return ("t", obj.i) if obj.text else obj.i
    if type(obj) is tuple:
        return tuple(_tree(x) for x in obj)
    return ("c", obj)


def frame_shape(flen: int, length: int) -> Shape | None:
    """``dec_frame``'s layout for a header frame_id of ``flen`` bytes (NUL included), as ros2._frame_unpack."""
    p = 16 + flen
    p += -(p - 4) % 4
    if p + 16 > length:
        return None     # too short for the frame: the decoder says why, row by row
    fields = [(p, "<u4"), (p + 4, "?"), (p + 5, "?"), (p + 6, "?"), (p + 7, "u1"), (p + 8, "V8")]

    def build(v: tuple) -> tuple:
        return (v[0], v[1], v[2], v[3], v[4], b"" if v[1] else v[5][:v[4]])
    return Shape(fields, length, [], (), build, None, None)


class _Part:
    """Rows of one key in one layout (``shape`` and a byte array), or decoded one by one (``objs``)."""

    __slots__ = ("gidx", "t", "shape", "rows", "objs")

    def __init__(self, gidx: np.ndarray, t: np.ndarray, shape: Shape | None = None, rows: np.ndarray | None = None,
                 objs: list | None = None) -> None:
        self.gidx, self.t, self.shape, self.rows, self.objs = gidx, t, shape, rows, objs


class KeyColumns:
    """One topic key's messages, file order: ``t`` (uint64 log times, ns) and the payloads as columns."""

    def __init__(self, parts: list[_Part], msg_type: str, topic: str) -> None:
        self.msg_type = msg_type
        self.topic = topic
        if len(parts) > 1:
            order = np.argsort(np.concatenate([p.gidx for p in parts]), kind="stable")
        else:
            order = None
        self._parts = parts
        self._order = order
        self.t = parts[0].t if order is None else np.concatenate([p.t for p in parts])[order]
        self.n = int(self.t.size)
        one = parts[0] if len(parts) == 1 and parts[0].shape is not None else None
        self.uniform = one is not None
        """Every message has the one layout: ``element``, ``matrix``, ``frames`` serve."""
        self._rows = one.rows if one is not None else None
        self.shape = one.shape if one is not None else None
        self._view = one.rows.view(one.shape.dtype).reshape(-1) if one is not None else None
        self._list: list | None = None

    def __len__(self) -> int:
        return self.n

    def value(self, i: int) -> np.ndarray:
        """Value ``i`` of the layout, one per message (a strided view)."""
        return self._view[f"v{i}"]

    def _value_as(self, i: int, dtype: Any) -> np.ndarray:
        v = self.value(i)
        if v.dtype == np.bool_:      # as struct's "?": any byte but 0 is True
            v = v.view(np.uint8) != 0
        if np.dtype(dtype) == np.bool_:
            return v if v.dtype == np.bool_ else v != 0
        return v.astype(dtype)

    def _array(self, node: Any, dtype: Any) -> np.ndarray | None:
        if isinstance(node, int):
            return self._value_as(node, dtype)
        if type(node) is tuple and all(isinstance(x, int) for x in node):
            out = np.empty((self.n, len(node)), dtype=dtype)
            for k, i in enumerate(node):
                out[:, k] = self._value_as(i, dtype)
            return out
        return None

    def element(self, j: int | None, dtype: Any = float) -> np.ndarray | None:
        """The payload's item ``j`` (None: the payload itself) as an array: (n,) for a value, (n, k) for a
        tuple of values (k may be 0); None when it is not plain values (text, computed) or not uniform."""
        tree = self.shape.tree if self.shape is not None else None
        if tree is None:
            return None
        if j is not None:
            if type(tree) is not tuple or j >= len(tree):
                return None
            tree = tree[j]
        if tree == ("c", ()):
            return np.zeros((self.n, 0), dtype=dtype)
        return self._array(tree, dtype)

    def frames(self) -> tuple[np.ndarray, ...] | None:
        """CAN frames, file order: (id, is_rtr, is_extended, is_error, data (n, w) uint8, data length), or
        None.  Per layout: classic (``dec_frame``: 8 data bytes) or CAN FD (``dec_fd_frame``: the layout's
        data bytes; never remote); messages decoded one by one are taken from their tuples."""
        if self.msg_type not in (FRAME_TYPE, FD_FRAME_TYPE):
            return None
        parts = [_part_frames(p, self.msg_type == FD_FRAME_TYPE) for p in self._parts]
        if any(f is None for f in parts):
            return None
        if len(parts) == 1:
            return parts[0]
        width = max(f[4].shape[1] for f in parts)
        out = [np.concatenate([f[j] for f in parts]) for j in range(4)]
        data = np.concatenate([np.pad(f[4], ((0, 0), (0, width - f[4].shape[1]))) for f in parts])
        lens = np.concatenate([f[5] for f in parts])
        o = self._order
        return (out[0][o], out[1][o], out[2][o], out[3][o], data[o], lens[o])

    def row(self, i: int) -> Any:
        """The payload of message ``i`` (negative: from the end), as the reader decodes it."""
        if self._list is not None:
            return self._list[i][1]
        if self.uniform:
            r = self._rows[i]
            return self.shape.payload(r.tobytes(), self._view[i].item())
        return self.rows()[i][1]

    def rows(self) -> list[tuple[int, Any]]:
        """``[(log_time, payload), ...]``: ``LogReader.collect``'s list for this key (built once, kept)."""
        if self._list is None:
            out: list = []
            for p in self._parts:
                ts = p.t.tolist()
                if p.objs is not None:
                    out.extend(zip(ts, p.objs))
                    continue
                sh = p.shape
                vals = p.rows.view(sh.dtype).reshape(-1).tolist()
                if sh.build is not None:
                    b = sh.build
                    out.extend(zip(ts, map(b, vals)))
                else:
                    out.extend((t, sh.payload(r.tobytes(), v)) for t, r, v in zip(ts, p.rows, vals))
            if self._order is not None:
                out = [out[i] for i in self._order.tolist()]
            self._list = out
        return self._list


FRAME_TYPE = "can_msgs/msg/Frame"
FD_FRAME_TYPE = "hil_msgs/msg/CanFdFrame"


def _part_frames(p: _Part, fd: bool) -> tuple[np.ndarray, ...] | None:
    """``KeyColumns.frames`` of one part."""
    if p.objs is not None:
        frames = [(x[0], False, x[1], x[2], x[5]) if fd else (x[0], x[1], x[2], x[3], x[5]) for x in p.objs]
        width = max([2] + [len(x[4]) for x in frames])
        data = np.zeros((len(frames), width), dtype=np.uint8)
        for i, x in enumerate(frames):
            data[i, :len(x[4])] = np.frombuffer(x[4], dtype=np.uint8)
        return (np.array([x[0] for x in frames], dtype=np.int64), np.array([bool(x[1]) for x in frames], dtype=bool),
                np.array([bool(x[2]) for x in frames], dtype=bool), np.array([bool(x[3]) for x in frames], dtype=bool),
                data, np.array([len(x[4]) for x in frames], dtype=np.int64))
    s = p.shape
    v = p.rows.view(s.dtype).reshape(-1)

    def val(i: int) -> np.ndarray:
        x = v[f"v{i}"]
        return x.view(np.uint8) != 0 if x.dtype == np.bool_ else x
    n = p.rows.shape[0]
    if fd:
        if s.fn is not ros2.dec_fd_frame:
            return None
        # dec_fd_frame's reads: header (count, text if any), id (I), ext err brs esi n (5 B), count, data (B)
        k = s.kinds
        j = 2 if len(k) > 1 and k[1][0] == "s" else 1
        if k[j:j + 3] != (("p", "I", 1), ("p", "B", 5), ("u", "", 1)) or len(k) not in (j + 3, j + 4):
            return None
        b0 = s.ops[j + 1][0]
        if len(k) == j + 4:
            if k[j + 3][:2] != ("p", "B"):
                return None
            off, m = s.offsets[s.ops[j + 3][0]], k[j + 3][2]
            data = p.rows[:, off:off + m]
        else:
            m = 0
            data = np.zeros((n, 0), dtype=np.uint8)
        lens = np.minimum(val(b0 + 4), m).astype(np.int64)     # bytes(d)[:n]
        return (val(s.ops[j][0]).astype(np.int64), np.zeros(n, dtype=bool), val(b0) != 0, val(b0 + 1) != 0,
                data, lens)
    if s.fn is not None or 5 not in s.blobs:
        return None
    off, size = s.blobs[5]
    rtr = val(1)
    lens = np.where(rtr, 0, np.minimum(val(4), size)).astype(np.int64)     # b"" if rtr else data[:dlc]
    return val(0).astype(np.int64), rtr, val(2), val(3), p.rows[:, off:off + size], lens


class _Group:
    """The payloads of one channel of one length: byte arrays per batch, concatenated at the end."""

    __slots__ = ("rows", "gidx", "t")

    def __init__(self) -> None:
        self.rows: list[np.ndarray] = []
        self.gidx: list[np.ndarray] = []
        self.t: list[np.ndarray] = []


class ColumnCollector:
    """What ``LogReader.collect_columns`` fills: chunks in, ``finish()`` -> {key: KeyColumns}."""

    def __init__(self, reader: Any) -> None:
        self.r = reader
        self._chunks: list[bytes] = []
        self._bytes = 0
        self.offs: list[np.ndarray] = []
        """Offsets of message records in the current batch (the chunks joined), an array per chunk."""
        self.base = 0
        self._seq = 0
        self._groups: dict[tuple[int, int], _Group] = {}    # (id(ChannelInfo), length) -> payloads
        self._objs: dict[int, tuple[list, list, list]] = {}  # id(ChannelInfo) -> (gidx, t, payloads)
        self._chan: dict[int, Any] = {}                      # id(ChannelInfo) -> (ChannelInfo, first gidx, decoder)
        self.decoded = 0
        self.walked = 0
        """Records walked so far (the kernel walks once this passes ``KERNEL_AFTER``)."""

    def add_chunk(self, records: bytes) -> int:
        """Keep a chunk for the batch; its base offset in the batch."""
        base = self.base
        self._chunks.append(records)
        self.base += len(records)
        self._bytes += len(records)
        return base

    def maybe_flush(self) -> None:
        if self._bytes >= _BATCH_BYTES:
            self.flush()

    def _obj_list(self, ch: Any) -> tuple[list, list, list]:
        k = id(ch)
        lst = self._objs.get(k)
        if lst is None:
            lst = self._objs[k] = ([], [], [])
        return lst

    def flush(self) -> None:
        """Sort the batch's messages out by channel: payload bytes per (channel, length), or decoded now."""
        offs = self.offs
        if not offs:
            self._chunks.clear()
            self.base = self._bytes = 0
            return
        buf = np.frombuffer(b"".join(self._chunks) if len(self._chunks) > 1 else self._chunks[0], dtype=np.uint8)
        o = np.concatenate(offs) if len(offs) > 1 else offs[0]
        self.offs = []
        self._chunks = []
        self.base = self._bytes = 0
        hdr = _rows_at(buf, o, _DATA).view(_HDR).reshape(-1)
        m = o.size
        gidx = np.arange(self._seq, self._seq + m, dtype=np.int64)
        self._seq += m
        lengths = hdr["length"].astype(np.int64) - (_DATA - 9)
        cids = hdr["cid"]
        times = hdr["t"]
        order = np.argsort(cids, kind="stable")
        sc = cids[order]
        cuts = np.flatnonzero(np.diff(sc)) + 1
        rep = self.r.report
        channels = self.r.channels
        for sel in np.split(order, cuts):
            cid = int(cids[sel[0]])
            ch = channels.get(cid)
            if ch is None:
                rep.orphans += int(sel.size)
                continue
            if not self.r._wanted[cid]:
                continue
            k = id(ch)
            dec = self.r._decoders[cid]
            if k not in self._chan:
                self._chan[k] = (ch, int(gidx[sel[0]]), dec)
            if dec is None or cid in self.r._event_cids or ch.msg_type not in _RAW_FN:
                self._one_by_one(ch, cid, dec, buf, o[sel] + _DATA, lengths[sel], times[sel], gidx[sel])
                continue
            ls = lengths[sel]
            if (ls == ls[0]).all():
                parts = [(int(ls[0]), sel)]
            else:
                lo = np.argsort(ls, kind="stable")
                parts = [(int(ls[s[0]]), sel[s]) for s in np.split(lo, np.flatnonzero(np.diff(ls[lo])) + 1)]
            for length, s in parts:
                g = self._groups.get((k, length))
                if g is None:
                    g = self._groups[(k, length)] = _Group()
                g.rows.append(_rows_at(buf, o[s] + _DATA, length))
                g.gidx.append(gidx[s])
                g.t.append(times[s])

    def _one_by_one(self, ch: Any, cid: int, dec: Any, buf: np.ndarray, starts: np.ndarray, lengths: np.ndarray,
                    times: np.ndarray, gidx: np.ndarray) -> None:
        """The reader's own per-message path (events: the recorder's drop counts, in file order)."""
        lst = self._obj_list(ch)
        rep = self.r.report
        is_event = cid in self.r._event_cids
        for s, n, t, g in zip(starts.tolist(), lengths.tolist(), times.tolist(), gidx.tolist()):
            data = buf[s:s + n].tobytes()
            if dec is not None:
                try:
                    data = dec(data)
                except ros2.DecodeError:
                    rep.undecodable += 1
                    continue
                if is_event:
                    self.r._recorder_event(data)
            lst[0].append(g)
            lst[1].append(t)
            lst[2].append(data)
            self.decoded += 1

    # -- the end -----------------------------------------------------------------
    def finish(self) -> tuple[dict[str, KeyColumns], dict[str, tuple[str, str]]]:
        self.flush()
        rep = self.r.report
        parts: dict[int, list[_Part]] = {}
        for (k, length), g in self._groups.items():
            ch, _g, dec = self._chan[k]
            rows = np.concatenate(g.rows) if len(g.rows) > 1 else g.rows[0]
            gi = np.concatenate(g.gidx)
            ts = np.concatenate(g.t)
            g.rows = []
            parts.setdefault(k, []).extend(self._decode(ch, dec, rows, gi, ts))
        for k, (gi, ts, objs) in self._objs.items():
            if gi:
                parts.setdefault(k, []).append(_Part(np.array(gi, dtype=np.int64), np.array(ts, dtype=np.uint64),
                                                     objs=objs))
        self._groups = {}
        self._objs = {}
        # keys in the order of their channels' first message (as collect()'s dict), empty ones dropped
        by_key: dict[str, list[_Part]] = {}
        types: dict[str, tuple[str, str]] = {}
        for k, (ch, _g, _d) in sorted(self._chan.items(), key=lambda kv: kv[1][1]):
            key = ch.key or ch.topic
            by_key.setdefault(key, [])
            types[key] = (ch.msg_type, ch.topic)
            by_key[key].extend(p for p in parts.get(k, ()) if p.t.size)
        out = {}
        for key, ps in by_key.items():
            if ps:
                out[key] = KeyColumns(ps, *types[key])
            else:
                types.pop(key)
        rep.messages += self.decoded
        return out, types

    def _decode(self, ch: Any, dec: Any, rows: np.ndarray, gidx: np.ndarray, ts: np.ndarray) -> list[_Part]:
        """One (channel, length) group: shapes in bulk, the rest one by one through the reader's decoder."""
        fn = _RAW_FN[ch.msg_type]
        length = rows.shape[1]
        out: list[_Part] = []
        rest = np.arange(rows.shape[0])
        frame = fn is ros2.dec_frame
        flen = rows[:, 12:16].copy().view("<u4").reshape(-1) if frame and length >= 16 else None
        for _ in range(_SHAPES_MAX):
            if rest.size < _MIN_BULK:
                break
            first = rows[rest[0]].tobytes()
            if frame:
                if flen is None:
                    break
                f0 = int(flen[rest[0]])
                shape = frame_shape(f0, length)
                ok = flen[rest] == f0
            else:
                shape = plan_shape(fn, first)
                ok = None
            if shape is None:
                break
            sub = rows[rest] if rest.size != rows.shape[0] else rows
            if ok is None:
                ok = shape.fits(sub, sub.view(shape.dtype).reshape(-1))
            if not ok[0]:
                break
            hit = rest[ok]
            out.append(_Part(gidx[hit], ts[hit], shape, rows[hit] if hit.size != rows.shape[0] else rows))
            self.decoded += int(hit.size)
            rest = rest[~ok]
        if rest.size:
            objs, gi, tt = [], [], []
            rep = self.r.report
            for i in rest.tolist():
                try:
                    objs.append(dec(rows[i].tobytes()))
                except ros2.DecodeError:
                    rep.undecodable += 1
                    continue
                gi.append(int(gidx[i]))
                tt.append(int(ts[i]))
            if objs:
                out.append(_Part(np.array(gi, dtype=np.int64), np.array(tt, dtype=np.uint64), objs=objs))
                self.decoded += len(objs)
        return out
