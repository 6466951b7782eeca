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
"""
from __future__ import annotations


def _frame(key: str):
    def expand(t_ns: int, msg):
        return ((key, t_ns, (msg.arbitration_id, msg.is_remote_frame, msg.is_extended_id, msg.is_error_frame,
                             msg.dlc, msg.data)),)
    return expand


def _fd_frame(key: str):
    def expand(t_ns: int, msg):
        return ((key, t_ns, (msg.arbitration_id, msg.is_extended_id, msg.is_error_frame, msg.bitrate_switch,
                             msg.error_state_indicator, msg.data)),)
    return expand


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
    return recorder.deferred(CYCLE_KEYS, expand)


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
