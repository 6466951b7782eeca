"""The recording taps: callbacks that the ports and the simulated node call, feeding a Recorder.

``frame_tap`` records every CAN frame, both directions, raw (can_rx / can_tx);
``truth_recorder`` the simulated plant's ground truth per SYNC (sim_truth).
Both are built around a ``Recorder`` (logs/recorder.py) and a ``stamp()``
clock (ns) that the caller chooses, and do no more than one ``put`` per call.
"""
from __future__ import annotations


def frame_tap(recorder, stamp):
    """Every CAN frame, both directions, raw, to the recorder (classic frames as can_msgs/Frame on
    can_rx/can_tx, CAN FD frames as hil_msgs/CanFdFrame on canfd_rx/canfd_tx)."""
    put = recorder.put

    def tap(t: float, msg, is_rx: bool) -> None:
        if msg.is_fd:
            put("canfd_rx" if is_rx else "canfd_tx", stamp(),
                (msg.arbitration_id, msg.is_extended_id, msg.is_error_frame, msg.bitrate_switch,
                 msg.error_state_indicator, msg.data))
            return
        put("can_rx" if is_rx else "can_tx", stamp(),
            (msg.arbitration_id, msg.is_remote_frame, msg.is_extended_id, msg.is_error_frame, msg.dlc, msg.data))
    return tap


def truth_recorder(recorder, stamp):
    put = recorder.put

    def truth(t, out, tau, node) -> None:
        put("sim_truth", stamp(), ((out.wrist_force_Hx, out.wrist_force_Hy, 0.0, 0.0, 0.0, 0.0),
                                   (out.q1, out.q2), (out.q1d, out.q2d), tau, out.surface_x, out.in_contact))
    return truth
