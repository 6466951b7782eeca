"""``hil replay LOG --rerun``: the recorded sensor frames through the controller, offline.

The recording is self-describing: its attachments hold the experiment file
and the calibration.  We rebuild the experiment (with the run's overrides),
the controller and the wrist calibration, feed every recorded received frame
to the controller's drivers in file order, and at every recorded actuator
command step the controller exactly as the loop did (tick -> experiment
time -> setpoints) and compare its torques with the ones that went out.  For
a lockstep run they are identical, bit for bit.
"""
from __future__ import annotations

import json
import sys

import can

from hybrid_hil.drivers import calibration as cal_mod
from hybrid_hil.drivers.contract import load_contract
from hybrid_hil.drivers.ports import ControllerPort
from hybrid_hil.hil.controller import HybridController
from hybrid_hil.hil.experiment import experiment_from_text, overrides_from_metadata


class _NoBus(can.BusABC):
    """A bus that is never read or written: the drivers only decode what we hand them."""

    def __init__(self) -> None:
        super().__init__(channel="rerun")

    def send(self, msg, timeout=None) -> None:
        pass

    def _recv_internal(self, timeout):
        return None, False


def rerun(path: str) -> dict:
    from hybrid_hil.logs.reader import LogReader
    reader = LogReader(path, topics=["/can/rx", "/can/tx", "/can/fd/rx", "/can/fd/tx"])
    frames = list(reader)
    fd = any(m.topic.startswith("/can/fd/") for m in frames)   # the bus contract on CAN FD (--fd)
    att = reader.attachments
    meta = reader.metadata.get("hil", {})
    if "config.yaml" not in att or "calibration.yaml" not in att:
        raise ValueError(f"{path}: the recording has no config.yaml / calibration.yaml attachment to rerun from")
    if meta.get("kind") == "task":
        from hybrid_hil.drivers.errors import UsageError
        raise UsageError(f"{path}: a task run ({meta.get('experiment', 'task')}: a strategy on the 3-joint rig) "
                         f"cannot be re-driven by --rerun yet; hil replay shows and plots it")
    overrides = overrides_from_metadata(meta.get("overrides", ""))
    exp = experiment_from_text(att["config.yaml"].decode(), meta.get("experiment", "experiment"), overrides)
    calibration = cal_mod.loads(att["calibration.yaml"].decode())
    contract = load_contract()
    bus = _NoBus()
    port = ControllerPort(bus, calibration=calibration, fd=fd)
    bus.shutdown()
    ctl = HybridController(exp.controller_params())
    sync_id, cmd_id = contract["Sync"].frame_id, contract["ActuatorCommand"].frame_id
    unpack_sync, unpack_cmd = contract["Sync"].unpack, contract["ActuatorCommand"].unpack
    settle_ticks = round(exp.settle_s * exp.rate_hz)
    period = 1.0 / exp.rate_hz
    n_dof = len(exp.selection)
    tick = None
    enabled = False
    # a damaged file (chunks skipped): the commands after a gap came from frames the file lost, so the
    # comparison stops at the first SYNC tick that does not follow the one before, or at the first command
    # whose cycle's sensor frames or SYNC are not all there (``stopped_at_tick``: the last SYNC
    # tick before the gap; a lockstep cycle has them all)
    r = reader.report
    damaged = bool(r.skipped or r.corrupt_chunks or r.undecodable or r.orphans)
    stopped_at = None
    sensor_ids = ({contract["SensorsFD"].frame_id} if fd else
                  {contract[n].frame_id for n in ("JointEncoders", "GaugesA", "GaugesB")})
    sensed = 0
    compared = identical = 0
    max_diff = 0.0
    for m in frames:
        if m.topic.startswith("/can/fd/"):      # hil_msgs/CanFdFrame: (id, is_extended, is_error, brs, esi, data)
            fid, _ext, is_error, brs, _esi, data = m.data
        else:
            fid, _rtr, _ext, is_error, _dlc, data = m.data
        if m.topic in ("/can/rx", "/can/fd/rx"):
            sensed += fid in sensor_ids
            port.dispatch(can.Message(arbitration_id=fid, data=data, is_extended_id=False,
                                      is_error_frame=is_error, timestamp=m.log_time / 1e9,
                                      is_fd=m.topic == "/can/fd/rx"))
            continue
        if fid == sync_id:
            last = tick
            (tick,) = unpack_sync(data)
            if damaged and last is not None and tick != last + 1 and tick != 0:   # (each phase of the
                # session, fixture calibration, tare, run, starts its ticks at 0)
                stopped_at = last
                break
            port.new_cycle()        # as send_sync does in the run
            sensed = 0
            continue
        if fid != cmd_id or tick is None:
            continue
        enable, tick_low, tau1, tau2 = unpack_cmd(data)
        if not enable:
            continue
        if damaged and (sensed < len(sensor_ids) or tick_low != tick % 1024):   # (its SYNC lost: not this tick's)
            stopped_at = tick
            break
        q = (port.encoders.q1, port.encoders.q2)
        f_h = port.wrist.planar_force()
        if not enabled:
            ctl.reset(q, f_h)
            enabled = True
        t_exp = (tick - settle_ticks) * period
        x_d, xd_d, f_d = exp.trajectory.sample(t_exp if t_exp > 0.0 else 0.0)
        if t_exp < 0.0:
            xd_d = (0.0,) * n_dof
        out = ctl.step(q, f_h, x_d, xd_d, f_d)
        # the bus carries 1 mN*m / 1 mN: compare what the same encoder would have sent
        sent = unpack_cmd(contract["ActuatorCommand"].pack(0, 1, 0, out.tau[0], out.tau[1]))[2:]
        diff = max(abs(sent[0] - tau1), abs(sent[1] - tau2))
        compared += 1
        identical += diff == 0.0
        max_diff = max(max_diff, diff)
    return {"commands_compared": compared, "identical": identical, "max_abs_difference": max_diff,
            "clock": meta.get("clock", "unknown"), "complete_file": reader.report.complete,
            "damaged_file": damaged, "stopped_at_tick": stopped_at}


def main(args) -> int:
    try:
        result = rerun(args.log)
    except (ValueError, KeyError) as exc:
        print(f"hil: error: {str(exc).splitlines()[0]}", file=sys.stderr)
        return 2
    if result["commands_compared"] == 0:
        why = ("the recording ends before the run's first cycle" if result["stopped_at_tick"] is None else
               f"the recording lost frames before the run's first cycle: a gap after SYNC tick {result['stopped_at_tick']}")
        print(f"hil: error: {args.log}: no enabled actuator command to compare ({why})", file=sys.stderr)
        return 2
    if result["damaged_file"]:
        where = (f"compared up to the first gap (after SYNC tick {result['stopped_at_tick']})"
                 if result["stopped_at_tick"] is not None else "no CAN frame of the cycles lost: every command compared")
        print(f"hil: warning: {args.log}: the recording is damaged: {where}", file=sys.stderr)
    if args.json:
        print(json.dumps(result))
    else:
        print(f"rerun: {result['commands_compared']} commands compared, {result['identical']} identical, "
              f"max |difference| {result['max_abs_difference']:.6g} (N*m, N); recorded clock: {result['clock']}")
    return 0 if result["identical"] == result["commands_compared"] or result["clock"] != "lockstep" else 1
