"""The one table of recorded topics: key -> MCAP topic, ROS 2 type, header frame_id, tuple layout.

The runtime calls ``Recorder.put(key, t_ns, payload)`` with ``payload`` a plain
tuple laid out as below (sequences may be tuples, lists or numpy arrays; they
are only read).  ``t_ns`` is the message time in integer nanoseconds on the
run's clock (it becomes both the MCAP log time and the message's header stamp);
for CAN frames it is the frame's receive (rx) or send (tx) timestamp, e.g.
``int(msg.timestamp * 1e9)`` of a python-can Message.  The reader
(logs/reader.py) decodes every message back to the same tuple.

Units: SI (m, rad, N, N*m, s) unless the field name says otherwise (``*_ns``).
Frames: {B} base, {H} hand/sensor, {C} constraint (see notes/common.md).

=============  ===========================  =====================================  ============================================
key            topic                        type                                   payload tuple
=============  ===========================  =====================================  ============================================
can_rx         /can/rx                      can_msgs/msg/Frame                     (id, is_rtr, is_extended, is_error, dlc, data)
can_tx         /can/tx                      can_msgs/msg/Frame                     same; frames the controller (or node) sent
canfd_rx       /can/fd/rx                   hil_msgs/msg/CanFdFrame                (id, is_extended, is_error, brs, esi, data)
canfd_tx       /can/fd/tx                   hil_msgs/msg/CanFdFrame                same; CAN FD frames sent
joint_states   /joint_states                sensor_msgs/msg/JointState             (names, position, velocity, effort)
joint_commands /joint_commands              sensor_msgs/msg/JointState             (names, (), (), tau): commanded torques as effort
wrench         /wrist/wrench                geometry_msgs/msg/WrenchStamped        (fx, fy, fz, mx, my, mz): sensed, sensor frame {H}
gauges         /wrist/gauges                hil_msgs/msg/GaugeCounts               (count_1, ..., count_8): raw ADC counts
controller     /controller/state            hil_msgs/msg/ControllerState           (tick, S, x_d, f_d, x, f, x_e, f_e, tau_p, tau_f, tau)
timing         /loop/timing                 hil_msgs/msg/LoopTiming                (tick, period_ns, lateness_ns, compute_ns,
                                                                                    sync_to_cmd_ns, missed_frames, late_frames)
events         /rosout                      rcl_interfaces/msg/Log                 (level, name, msg); level 10/20/30/40/50
diagnostics    /diagnostics                 diagnostic_msgs/msg/DiagnosticArray    ((level, name, message, hardware_id,
                                                                                     ((key, value), ...)), ...)  at 1 Hz
sim_truth      /sim/truth                   hil_msgs/msg/SimTruth                  ((fx, fy, fz, mx, my, mz), position, velocity,
                                                                                    effort, surface_position, contact)
calib_ref      /calibration/reference       hil_msgs/msg/WrenchReference           (label, (fx, fy, fz, mx, my, mz))
task           /task/state                  hil_msgs/msg/TaskState                 (tick, phase, name): the strategy's phase
peg_truth      /sim/peg                     hil_msgs/msg/PegTruth                  ((x, y, angle), depth, lateral, tilt, contacts,
                                                                                    wall_penetration, normal_force, contact_force)
=============  ===========================  =====================================  ============================================

Details:

- CAN frames: ``id`` the arbitration ID (int), flags bools, ``dlc`` int 0..8,
  ``data`` bytes/bytearray of at most 8 bytes (decoded back as ``bytes`` of
  length ``dlc``; empty for remote frames).  can_msgs/Frame has 8 data bytes:
  CAN FD frames go to ``canfd_rx``/``canfd_tx`` (``brs`` bit rate switch,
  ``esi`` error state indicator, ``data`` 0..64 bytes).  Both accept an
  optional 7th item, the CAN channel (str), written as the header frame_id
  of that frame; without it the recorder's frame_id for the topic is used.
- Direction: ``*_rx`` are frames this recorder received from the bus
  (whoever sent them: python-can marks frames of another process on the same
  host ``is_rx=False``, they are still received here), ``*_tx`` frames this
  process sent.
- ControllerState: ``tick`` int; each other entry a length-N float sequence in
  {C} (S, x_d, f_d, x, f, x_e, f_e) or one per joint (tau_p, tau_f, tau).
  ``S`` is the diagonal of the compliance selection matrix (eq 15): 1 = force
  controlled.  ``x_e = (I-S)(x_d - x)``, ``f_e = S(f_d - f)``.
- LoopTiming: ints; ``period_ns`` start-to-start, ``lateness_ns`` actual minus
  scheduled start, ``compute_ns`` sensor frames in -> command ready,
  ``sync_to_cmd_ns`` SYNC sent -> command sent; frame counts for this cycle.
- events: prefer ``Recorder.log_event(t_ns, level, name, msg)``; ``name`` is the
  emitting component ("loop", "e2e", "recorder", ...).
- diagnostics: one tuple per status; level 0 OK, 1 WARN, 2 ERROR, 3 STALE;
  values are (key, value) string pairs, e.g. ("e2e.JointEncoders.corrupt", "0").
  The recorder appends its own "recorder" status (written, dropped, queue).
"""
from __future__ import annotations

from dataclasses import dataclass


@dataclass(frozen=True)
class Topic:
    key: str
    topic: str
    msg_type: str
    frame_id: str
    layout: str


TOPICS: dict[str, Topic] = {t.key: t for t in (
    Topic("can_rx", "/can/rx", "can_msgs/msg/Frame", "can0",
          "(id, is_rtr, is_extended, is_error, dlc, data)"),
    Topic("can_tx", "/can/tx", "can_msgs/msg/Frame", "can0",
          "(id, is_rtr, is_extended, is_error, dlc, data)"),
    Topic("canfd_rx", "/can/fd/rx", "hil_msgs/msg/CanFdFrame", "can0",
          "(id, is_extended, is_error, brs, esi, data)"),
    Topic("canfd_tx", "/can/fd/tx", "hil_msgs/msg/CanFdFrame", "can0",
          "(id, is_extended, is_error, brs, esi, data)"),
    Topic("joint_states", "/joint_states", "sensor_msgs/msg/JointState", "",
          "(names, position, velocity, effort)"),
    Topic("joint_commands", "/joint_commands", "sensor_msgs/msg/JointState", "",
          "(names, (), (), tau)"),
    Topic("wrench", "/wrist/wrench", "geometry_msgs/msg/WrenchStamped", "H",
          "(fx, fy, fz, mx, my, mz)"),
    Topic("gauges", "/wrist/gauges", "hil_msgs/msg/GaugeCounts", "wrist",
          "(count_1, ..., count_n)"),
    Topic("controller", "/controller/state", "hil_msgs/msg/ControllerState", "C",
          "(tick, S, x_d, f_d, x, f, x_e, f_e, tau_p, tau_f, tau)"),
    Topic("timing", "/loop/timing", "hil_msgs/msg/LoopTiming", "",
          "(tick, period_ns, lateness_ns, compute_ns, sync_to_cmd_ns, missed_frames, late_frames)"),
    Topic("events", "/rosout", "rcl_interfaces/msg/Log", "",
          "(level, name, msg)"),
    Topic("diagnostics", "/diagnostics", "diagnostic_msgs/msg/DiagnosticArray", "",
          "((level, name, message, hardware_id, ((key, value), ...)), ...)"),
    Topic("sim_truth", "/sim/truth", "hil_msgs/msg/SimTruth", "H",
          "((fx, fy, fz, mx, my, mz), position, velocity, effort, surface_position, contact)"),
    Topic("calib_ref", "/calibration/reference", "hil_msgs/msg/WrenchReference", "H",
          "(label, (fx, fy, fz, mx, my, mz))"),
    Topic("task", "/task/state", "hil_msgs/msg/TaskState", "C", "(tick, phase, name)"),
    Topic("peg_truth", "/sim/peg", "hil_msgs/msg/PegTruth", "B",
          "((x, y, angle), depth, lateral, tilt, contacts, wall_penetration, normal_force, contact_force)"),
)}

TOPIC_BY_NAME: dict[str, Topic] = {t.topic: t for t in TOPICS.values()}

# Field names of each payload tuple, for CSV columns and dict views (units in brackets).
FIELDS: dict[str, tuple[str, ...]] = {
    "can_msgs/msg/Frame": ("id", "is_rtr", "is_extended", "is_error", "dlc", "data"),
    "hil_msgs/msg/CanFdFrame": ("id", "is_extended", "is_error", "brs", "esi", "data"),
    "sensor_msgs/msg/JointState": ("name", "position", "velocity", "effort"),
    "geometry_msgs/msg/WrenchStamped": ("fx [N]", "fy [N]", "fz [N]", "mx [N*m]", "my [N*m]", "mz [N*m]"),
    "hil_msgs/msg/GaugeCounts": ("counts",),
    "hil_msgs/msg/ControllerState": ("tick", "S", "x_d [m]", "f_d [N]", "x [m]", "f [N]", "x_e [m]",
                                     "f_e [N]", "tau_p", "tau_f", "tau"),
    "hil_msgs/msg/LoopTiming": ("tick", "period [ns]", "lateness [ns]", "compute [ns]", "sync_to_cmd [ns]",
                                "missed_frames", "late_frames"),
    "rcl_interfaces/msg/Log": ("level", "name", "msg"),
    "diagnostic_msgs/msg/DiagnosticArray": ("status",),
    "hil_msgs/msg/SimTruth": ("wrench", "position", "velocity", "effort", "surface_position [m]", "contact"),
    "hil_msgs/msg/WrenchReference": ("label", "wrench"),
    "hil_msgs/msg/TaskState": ("tick", "phase", "name"),
    "hil_msgs/msg/PegTruth": ("tip [m, m, rad]", "depth [m]", "lateral [m]", "tilt [rad]", "contacts",
                              "wall_penetration [m]", "normal_force [N]", "contact_force [N]"),
}

# Standard names of the self-description records (see Recorder / reader.run_info).
METADATA_NAME = "hil"
"""MCAP metadata record holding the run's key/value description (version, git_commit, experiment, ...)."""
ATTACHMENT_CONFIG = "config.yaml"
ATTACHMENT_CALIBRATION = "calibration.yaml"
