"""The recording taps: callbacks that the ports, the simulated node and the loop call, feeding a Recorder.

``frame_tap`` records every CAN frame, both directions, raw (can_rx / can_tx);
``truth_recorder`` the simulated plant's ground truth per SYNC (sim_truth);
``cycle_recorder`` the control loop's six per-cycle topics from one row.
Each is built around a ``Recorder`` (logs/recorder.py) and a ``stamp()``
clock (ns) that the caller chooses.  All three are ``Recorder.deferred``
producers: on the caller's thread a call appends what it was given (the
frame, the plant's outputs, the loop's row) to the queue as it is, one entry;
the recorder thread builds the payload tuples of logs/topics.py from it.
What is recorded is the same as one ``put`` per message (the same messages,
in the same order); what the caller hands over must not change afterwards
(python-can Messages, PlantOutputs and the loop's tuples do not).

Each tap also has a packed path (its expander's ``records``, see ``Recorder.deferred``): once its
channels exist, the recorder thread packs an entry's whole MCAP message records
(the record prefix, then the CDR fields of logs/ros2.py) with one ``struct``
call -- the six records of a cycle row in one -- instead of building the
payload tuples, encoding each and appending each.  The layouts are built with
ros2.py's own ``_Layout`` and checked on the first entry against the encoders
(``Recorder._install_fast``); an entry of another shape, or one the packer
refuses (a value out of range, data longer than 8 bytes), goes the general
way with its errors, so the file is the same byte for byte.
"""
from __future__ import annotations

import operator
import struct

from hybrid_hil.logs import ros2
from hybrid_hil.logs.mcap_format import Opcode

_NS = 1_000_000_000
_H = ros2.CDR_LE_HEADER
_OP = int(Opcode.MESSAGE)
_RECORD = "BQHIQQ"   # a message record's prefix: opcode, length, channel id, sequence, log time, publish time


class _Msg:
    """One message's record layout, from ``steps`` (``_Layout`` calls after the header, as the encoder in
    logs/ros2.py makes them; ``("names", names)``: JointState's ``string[]`` at its aligned offset).
    ``fmt``: its struct codes (record prefix + CDR, no byte order, so records pack back to back);
    ``length``: the record's length field; ``size``: its bytes; ``flen``/``fid``: the header frame_id
    as CDR packs it; ``block``: the packed names."""

    def __init__(self, frame_id: str, *steps: tuple) -> None:
        fid = frame_id.encode()
        self.flen, self.fid = len(fid) + 1, fid
        self.block = b""
        lay = ros2._Layout()
        lay.header(len(fid))
        for name, *args in steps:
            if name == "names":
                lay.align(4)
                self.block, _ = ros2._string_seq_block(args[0], lay.off)
                lay.blob(len(self.block))
            else:
                getattr(lay, name)(*args)
        self.fmt = _RECORD + "".join(lay.parts)[1:]
        self.size = struct.calcsize("<" + self.fmt)
        self.length = self.size - (1 + 8)     # all but the opcode and the length itself


def _frame(key: str):
    def expand(t_ns: int, msg):
        return ((key, t_ns, (msg.arbitration_id, msg.is_remote_frame, msg.is_extended_id, msg.is_error_frame,
                             msg.dlc, msg.data)),)
    expand.records = _frame_records
    return expand


def _fd_frame(key: str):
    def expand(t_ns: int, msg):
        return ((key, t_ns, (msg.arbitration_id, msg.is_extended_id, msg.is_error_frame, msg.bitrate_switch,
                             msg.error_state_indicator, msg.data)),)
    return expand


def _frame_records(file, chans, frame_ids, t_ns, msg):
    """The packed path of a classic frame: one can_msgs/Frame record per frame."""
    m = _Msg(frame_ids[0], ("prim", "I", 4), ("prim", "?", 1), ("prim", "?", 1), ("prim", "?", 1),
             ("prim", "B", 1), ("blob", 8))
    pack = struct.Struct("<" + m.fmt).pack
    ch = chans[0]
    cid, length, flen, fid = ch.cid, m.length, m.flen, m.fid
    add = file.add_record

    def fast(t: int, msg) -> int:
        try:
            data = msg.data
            if len(data) > 8:    # can_msgs/Frame holds 8: the encoder's error, on the general path
                return 0
            seq = ch.seq
            rec = pack(_OP, length, cid, seq, t, t, _H, t // _NS, t % _NS, flen, fid, msg.arbitration_id,
                       msg.is_remote_frame, msg.is_extended_id, msg.is_error_frame, msg.dlc, data)
        except Exception:
            return 0
        ch.seq = seq + 1
        add(cid, t, rec)
        return 1
    return fast


def frame_tap(recorder, stamp):
    """Every CAN frame, both directions, raw, to the recorder (classic frames as can_msgs/Frame on
    can_rx/can_tx, CAN FD frames as hil_msgs/CanFdFrame on canfd_rx/canfd_tx)."""
    rx = recorder.deferred(("can_rx",), _frame("can_rx"))
    tx = recorder.deferred(("can_tx",), _frame("can_tx"))
    fd_rx = recorder.deferred(("canfd_rx",), _fd_frame("canfd_rx"))
    fd_tx = recorder.deferred(("canfd_tx",), _fd_frame("canfd_tx"))

    def tap(t: float, msg, is_rx: bool) -> None:
        if msg.is_fd:
            (fd_rx if is_rx else fd_tx)(stamp(), msg)
        else:
            (rx if is_rx else tx)(stamp(), msg)
    return tap


def _truth(t_ns: int, raw):
    out, tau = raw
    return (("sim_truth", t_ns, ((out.wrist_force_Hx, out.wrist_force_Hy, 0.0, 0.0, 0.0, 0.0), (out.q1, out.q2),
                                 (out.q1d, out.q2d), tau, out.surface_x, out.in_contact)),)


def _truth_records(file, chans, frame_ids, t_ns, raw):
    """The packed path of the truth sample: one hil_msgs/SimTruth record."""
    nt = len(raw[1])
    m = _Msg(frame_ids[0], ("prim", "d", 8, 6), ("seq", "d", 8, 2), ("seq", "d", 8, 2), ("seq", "d", 8, nt),
             ("prim", "d", 8), ("prim", "?", 1))
    pack = struct.Struct("<" + m.fmt).pack
    ch = chans[0]
    cid, length, flen, fid = ch.cid, m.length, m.flen, m.fid
    add = file.add_record

    def fast(t: int, raw) -> int:
        try:
            out, tau = raw
            if len(tau) != nt:
                return 0
            seq = ch.seq
            rec = pack(_OP, length, cid, seq, t, t, _H, t // _NS, t % _NS, flen, fid,
                       out.wrist_force_Hx, out.wrist_force_Hy, 0.0, 0.0, 0.0, 0.0, 2, out.q1, out.q2,
                       2, out.q1d, out.q2d, nt, *tau, out.surface_x, out.in_contact)
        except Exception:
            return 0
        ch.seq = seq + 1
        add(cid, t, rec)
        return 1
    return fast


_truth.records = _truth_records


def truth_recorder(recorder, stamp):
    """The plant's ground truth after each SYNC (the node's ``truth(t, out, tau, node)`` hook)."""
    put = recorder.deferred(("sim_truth",), _truth)

    def truth(t, out, tau, node) -> None:
        put(stamp(), (out, tau))
    return truth


CYCLE_KEYS = ("joint_states", "joint_commands", "wrench", "gauges", "controller", "timing")
"""The loop's per-cycle topics, in the order they are recorded."""


def cycle_recorder(recorder, names: tuple[str, ...], selection: tuple[float, ...]):
    """``put(t_ns, row)``: the control loop's six per-cycle messages (CYCLE_KEYS) from one row

        row = (q, tau, f_h, counts, tick, x_d, f_d, x_c, f_c, x_err, f_err, tau_p, tau_f,
               period_ns, lateness_ns, compute_ns, sync_to_cmd_ns, missed)

    ``f_h`` the sensed planar wrench (fx, fy) or (fx, fy, mz) (a 3-joint arm's moment goes to mz).

    ``names`` the joint names, ``selection`` the diagonal of S (eq 15) for the controller state's
    x_e = (I-S) x_err and f_e = S f_err, both computed on the recorder thread."""
    sel = tuple(selection)
    names = tuple(names)

    def expand(ts: int, row):
        return _cycle_messages(ts, row, names, sel)
    expand.records = _cycle_records(names, sel)
    return recorder.deferred(CYCLE_KEYS, expand)


def _cycle_records(names: tuple[str, ...], sel: tuple[float, ...]):
    """The packed path of the loop's row: its six records (CYCLE_KEYS) in one ``struct`` call, for the
    shape of the first row (vector lengths); x_e = (I-S) x_err and f_e = S f_err as ``_cycle_messages``
    computes them (the same products, so the same bits)."""
    n = len(sel)
    one_minus_s = tuple(1 - s for s in sel)
    mul = operator.mul

    def factory(file, chans, frame_ids, t_ns, row):
        (q, tau, f_h, counts, tick, x_d, f_d, x_c, f_c, x_err, f_err, tau_p, tau_f, *_) = row
        shape = tuple(map(len, (q, tau, counts, x_d, f_d, x_c, f_c, x_err, f_err, tau_p, tau_f)))
        if shape[7] != n or shape[8] != n or len(f_h) not in (2, 3):
            return None
        nq, nt, nc, nxd, nfd, nxc, nfc, _nxe, _nfe, ntp, ntf = shape
        msgs = (
            _Msg(frame_ids[0], ("names", names), ("seq", "d", 8, nq), ("seq", "d", 8, 0), ("seq", "d", 8, 0)),
            _Msg(frame_ids[1], ("names", names), ("seq", "d", 8, 0), ("seq", "d", 8, 0), ("seq", "d", 8, nt)),
            _Msg(frame_ids[2], ("prim", "d", 8, 6)),
            _Msg(frame_ids[3], ("seq", "i", 4, nc)),
            _Msg(frame_ids[4], ("prim", "Q", 8),
                 *(("seq", "d", 8, k) for k in (n, nxd, nfd, nxc, nfc, n, n, ntp, ntf, nt))),
            _Msg(frame_ids[5], ("prim", "Q", 8), ("prim", "q", 8, 4), ("prim", "I", 4, 2)),
        )
        pack = struct.Struct("<" + "".join(m.fmt for m in msgs)).pack
        starts, at = [], 0
        for m in msgs:
            starts.append(at)
            at += m.size
        starts = tuple(starts)
        (l0, l1, l2, l3, l4, l5) = (m.length for m in msgs)
        (f0, f1, f2, f3, f4, f5) = (m.flen for m in msgs)
        (i0, i1, i2, i3, i4, i5) = (m.fid for m in msgs)
        b0, b1 = msgs[0].block, msgs[1].block
        c0, c1, c2, c3, c4, c5 = chans
        cids = tuple(c.cid for c in chans)
        (d0, d1, d2, d3, d4, d5) = cids
        add = file.add_records

        def fast(ts: int, row) -> int:
            try:
                (q, tau, f_h, counts, tick, x_d, f_d, x_c, f_c, x_err, f_err, tau_p, tau_f,
                 period_ns, lateness_ns, compute_ns, latency_ns, missed) = row
                if (len(q), len(tau), len(counts), len(x_d), len(f_d), len(x_c), len(f_c), len(x_err),
                        len(f_err), len(tau_p), len(tau_f)) != shape or not 2 <= len(f_h) <= 3:
                    return 0
                s0, s1, s2, s3, s4, s5 = c0.seq, c1.seq, c2.seq, c3.seq, c4.seq, c5.seq
                sec, nsec = ts // _NS, ts % _NS
                blob = pack(
                    _OP, l0, d0, s0, ts, ts, _H, sec, nsec, f0, i0, b0, nq, *q, 0, 0,
                    _OP, l1, d1, s1, ts, ts, _H, sec, nsec, f1, i1, b1, 0, 0, nt, *tau,
                    _OP, l2, d2, s2, ts, ts, _H, sec, nsec, f2, i2, f_h[0], f_h[1], 0.0, 0.0, 0.0,
                    f_h[2] if len(f_h) > 2 else 0.0,
                    _OP, l3, d3, s3, ts, ts, _H, sec, nsec, f3, i3, nc, *counts,
                    _OP, l4, d4, s4, ts, ts, _H, sec, nsec, f4, i4, tick, n, *sel, nxd, *x_d, nfd, *f_d,
                    nxc, *x_c, nfc, *f_c, n, *map(mul, one_minus_s, x_err), n, *map(mul, sel, f_err),
                    ntp, *tau_p, ntf, *tau_f, nt, *tau,
                    _OP, l5, d5, s5, ts, ts, _H, sec, nsec, f5, i5, tick, period_ns, lateness_ns, compute_ns,
                    latency_ns, missed, 0)
            except Exception:
                return 0
            c0.seq, c1.seq, c2.seq, c3.seq, c4.seq, c5.seq = s0 + 1, s1 + 1, s2 + 1, s3 + 1, s4 + 1, s5 + 1
            add(blob, ts, cids, starts)
            return 6
        return fast
    return factory


def _cycle_messages(ts: int, row, names, sel):
    (q, tau, f_h, counts, tick, x_d, f_d, x_c, f_c, x_err, f_err, tau_p, tau_f,
     period_ns, lateness_ns, compute_ns, latency_ns, missed) = row
    return (("joint_states", ts, (names, q, (), ())),
            ("joint_commands", ts, (names, (), (), tau)),
            ("wrench", ts, (f_h[0], f_h[1], 0.0, 0.0, 0.0, f_h[2] if len(f_h) > 2 else 0.0)),
            ("gauges", ts, counts),
            ("controller", ts, (tick, sel, x_d, f_d, x_c, f_c,
                                tuple((1 - s) * e for s, e in zip(sel, x_err)),
                                tuple(s * e for s, e in zip(sel, f_err)),
                                tau_p, tau_f, tau)),
            ("timing", ts, (tick, period_ns, lateness_ns, compute_ns, latency_ns, missed, 0)))


TASK_CYCLE_KEYS = CYCLE_KEYS + ("task",)


def task_cycle_recorder(recorder, names: tuple[str, ...]):
    """``cycle_recorder`` for a task run (hil/taskloop.py): the row carries, after the 18 items above,
    the phase's S, the phase's index and its name; S is the phase's (it changes with the phase), and
    the phase goes to the ``task`` topic."""
    names = tuple(names)

    def expand(ts: int, row):
        sel, phase, name = row[18], row[19], row[20]
        return _cycle_messages(ts, row[:18], names, sel) + (("task", ts, (row[4], phase, name)),)
    return recorder.deferred(TASK_CYCLE_KEYS, expand)
