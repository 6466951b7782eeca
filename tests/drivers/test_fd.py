"""The bus contract on CAN FD (--fd): the cycle in three frames, the FD bus budget, and the same run."""
import numpy as np
import pytest

from hybrid_hil.drivers.contract import FD_LENGTHS, fd_frame_bits_worst_case, frame_bits_worst_case, load_contract
from hybrid_hil.drivers.e2e import E2EReceiver, FrameStatus

C = load_contract()


def test_the_fd_cycle_is_three_frames_and_the_sensor_frame_is_fd():
    assert C.cycle(fd=True) == ("Sync", "SensorsFD", "ActuatorCommand")
    msg = C.database.get_message_by_name("SensorsFD")
    assert msg.is_fd and msg.length in FD_LENGTHS and msg.length > 8
    # it carries exactly what the three classic sensor frames carry, at the same scaling
    fd = {s.name: s for s in C["SensorsFD"].payload}
    classic = {s.name: s for n in C.SENSOR_FRAMES for s in C[n].payload if s.name != "Tick"}
    for name, s in classic.items():
        assert (fd[name].length, fd[name].scale, fd[name].signed) == (s.length, s.scale, s.signed), name
    assert fd["Tick"].length == C["JointEncoders"].payload[0].length


def test_fd_frame_bits():
    # 8 data bytes: 34 nominal bits; data phase 5 + 64 + 17 stuff + 4 + 17 CRC + 6 fixed stuff
    assert fd_frame_bits_worst_case(8) == (34, 113)
    assert fd_frame_bits_worst_case(20) == (34, 5 + 160 + 41 + 4 + 21 + 7)
    with pytest.raises(ValueError):
        fd_frame_bits_worst_case(9)
    # at equal bit rates an FD frame is never cheaper than a classic one of the same payload
    assert sum(fd_frame_bits_worst_case(8)) >= frame_bits_worst_case(8) - 2


def test_fd_budget_allows_a_higher_rate():
    classic = C.max_rate_hz(1_000_000, 0.70)
    fd = C.max_rate_hz(1_000_000, 0.70, fd=True)
    assert fd > 3 * classic
    t = C.cycle_time_s(True)
    assert fd * t + C.background_load(True) == pytest.approx(0.70)
    # at 2 Mbit/s data phase still well above classic
    assert C.max_rate_hz(1_000_000, 0.70, fd=True, data_bitrate=2_000_000) > 2 * classic


def test_profile1_on_the_fd_frame_passes_the_independent_check():
    p01 = pytest.importorskip("e2e.p01")
    codec = C["SensorsFD"]
    for k in range(30):
        data = codec.pack(k, k & 1023, 0.01 * k, 0.5, *range(100 + k, 108 + k))
        assert len(data) == codec.length
        assert p01.e2e_p01_check(bytearray(data), codec.data_id, data_id_mode=p01.E2E_P01_DATAID_BOTH)
    rx = E2EReceiver(codec)
    assert rx.classify(codec.pack(3, 1, 0.1, 0.2, *range(8))) == FrameStatus.OK


def test_an_fd_run_is_the_classic_run_bit_for_bit_in_fewer_frames():
    """Lockstep fig7 on the embedded rig, classic and FD: identical per-cycle arrays, 3 frames a cycle on FD."""
    from hybrid_hil.drivers.ports import ControllerPort
    from hybrid_hil.hil.calibrate import calibrate_embedded
    from hybrid_hil.hil.controller import HybridController
    from hybrid_hil.hil.experiment import load_experiment
    from hybrid_hil.hil.loop import ControlLoop
    from hybrid_hil.hil.rig import EmbeddedRig
    exp = load_experiment("fig7", ["duration_s=0.3"])
    arrays, frames = [], []
    for fd in (False, True):
        with EmbeddedRig(exp.sim_config(), fd=fd) as rig:
            port = ControllerPort(rig.controller_bus, fd=fd)
            port.wrist.calibration = calibrate_embedded(exp.sim_config(), port, rig.idle, exp.rate_hz, True)
            before = port.frames_received + port.frames_sent
            result = ControlLoop(port, HybridController(exp.controller_params()), exp, lockstep=True,
                                 idle=rig.idle, truth_contact=rig.contact).run()
            assert result.status == "completed"
            frames.append((port.frames_received + port.frames_sent - before) / result.cycles)
            arrays.append(result.arrays)
    for key in ("x", "f", "tau", "tick", "missed"):
        assert np.array_equal(arrays[0][key], arrays[1][key]), key
    assert frames[0] >= 5 > frames[1] >= 3        # per cycle: 5 (+ heartbeat) classic, 3 (+ heartbeat) FD


def test_fd_rate_above_the_classic_limit_is_accepted_only_on_fd():
    from hybrid_hil.hil.experiment import load_experiment
    with pytest.raises(Exception, match="classic CAN"):
        load_experiment("fig7", ["rate_hz=2000"])
    assert load_experiment("fig7", ["rate_hz=2000", "bus.fd=true"]).rate_hz == 2000
