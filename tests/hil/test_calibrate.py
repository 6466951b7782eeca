"""hil calibrate: live on the rig's fixture, from a recording, interactively, tare, and the quality bar."""
import io
import threading
import uuid

import numpy as np

from hybrid_hil.drivers import calibration as cal_mod
from hybrid_hil.drivers.contract import load_contract
from hybrid_hil.drivers.e2e import AliveCounter
from hybrid_hil.drivers.inproc import InProcessBus
from hybrid_hil.drivers.loadsets import default_load_set
from hybrid_hil.hil.cli import main
from hybrid_hil.sim_node.wrist import WristParams, WristSensor


def cli(capsys, *argv):
    rc = main(list(argv))
    out, err = capsys.readouterr()
    return rc, out, err


def test_live_calibration_recovers_the_true_matrix_and_logs_it(capsys, tmp_path):
    out, log = tmp_path / "wrist.yaml", tmp_path / "cal.mcap"
    rc, text, _ = cli(capsys, "calibrate", "--out", str(out), "--record", str(log))
    assert rc == 0 and "condition number" in text
    cal = cal_mod.load(out)
    truth = WristSensor(WristParams())
    rel = np.linalg.norm(np.asarray(cal.matrix) - truth.true_calibration()) / np.linalg.norm(truth.true_calibration())
    assert rel < 0.01
    assert max(cal.report.validation.max_pct) < 0.5
    # the same session, refitted offline from its recording, gives the same calibration
    out2 = tmp_path / "from_log.yaml"
    rc, _, _ = cli(capsys, "calibrate", "--from-log", str(log), "--out", str(out2))
    assert rc == 0
    assert np.allclose(cal_mod.load(out2).matrix, cal.matrix, rtol=0, atol=1e-9)


def test_quality_bar_refuses_to_write_unless_forced(capsys, tmp_path):
    out = tmp_path / "w.yaml"
    rc, _, err = cli(capsys, "calibrate", "--no-record", "--out", str(out), "--threshold", "0.001")
    assert rc == 3 and not out.exists()
    assert "not written (use --force" in err and err.count("\n") == 1
    rc, _, _ = cli(capsys, "calibrate", "--no-record", "--out", str(out), "--threshold", "0.001", "--force")
    assert rc == 0 and out.exists()


def test_tare_remeasures_only_the_bias(capsys, tmp_path):
    a, b = tmp_path / "a.yaml", tmp_path / "b.yaml"
    assert cli(capsys, "calibrate", "--no-record", "--out", str(a))[0] == 0
    rc, text, _ = cli(capsys, "calibrate", "--tare", "--calibration", str(a), "--out", str(b), "--samples", "40")
    assert rc == 0 and "bias re-measured from 40 samples" in text
    ca, cb = cal_mod.load(a), cal_mod.load(b)
    assert np.array_equal(np.asarray(ca.matrix), np.asarray(cb.matrix))
    # the hand rests on the surface at no load: the tared bias is within noise of the fitted one
    assert np.max(np.abs(np.asarray(ca.bias) - np.asarray(cb.bias))) < 3.0
    rc, _, err = cli(capsys, "calibrate", "--tare", "--out", str(b))
    assert rc == 2 and "needs --calibration" in err


class FakeRig(threading.Thread):
    """A bare wrist on a bus: answers each SYNC with gauge frames for the load a person has applied."""

    def __init__(self, channel):
        super().__init__(daemon=True)
        self.bus = InProcessBus(channel)
        self.wrist = WristSensor(WristParams(seed=5))
        self.load = np.zeros(6)
        self.stop = threading.Event()
        c = load_contract()
        self.sync, self.ga, self.gb = c["Sync"], c["GaugesA"], c["GaugesB"]
        self.enc = c["JointEncoders"]
        self.counters = [AliveCounter() for _ in range(3)]

    def run(self):
        import can
        while not self.stop.is_set():
            msg = self.bus.recv(0.01)
            if msg is None or msg.arbitration_id != self.sync.frame_id:
                continue
            (tick,) = self.sync.unpack(bytes(msg.data))
            g = self.wrist.counts(self.load)
            for codec, payload, counter in ((self.enc, (tick & 1023, 0.2, 0.7), self.counters[0]),
                                            (self.ga, (tick & 15, *g[:4]), self.counters[1]),
                                            (self.gb, (tick & 15, *g[4:]), self.counters[2])):
                self.bus.send(can.Message(arbitration_id=codec.frame_id, data=codec.pack(counter.next(), *payload),
                                          is_extended_id=False))


def test_interactive_calibration_against_a_rig(capsys, tmp_path, monkeypatch):
    loads = default_load_set(n_fit=24, n_validation=6, seed=2)
    lines = ["loads:"] + [f"  - {{wrench: {list(map(float, w))}}}" for w in loads.fit]
    lines += ["validation:"] + [f"  - {{wrench: {list(map(float, w))}}}" for w in loads.validation]
    loadset = tmp_path / "loads.yaml"
    loadset.write_text("\n".join(lines) + "\n")
    channel = f"rig-{uuid.uuid4().hex[:8]}"
    rig = FakeRig(channel)
    rig.start()
    applied = iter(list(loads.fit) + list(loads.validation))

    class Person(io.StringIO):
        def readline(self):   # the person applies the next load, then presses Enter
            rig.load = np.asarray(next(applied), float)
            return "\n"

    monkeypatch.setattr("sys.stdin", Person())
    out = tmp_path / "rig.yaml"
    try:
        rc, _, err = cli(capsys, "calibrate", "--interactive", "--load-set", str(loadset), "--out", str(out),
                         "--no-record", "-i", "hil_inproc", "-c", channel, "--samples", "20")
    finally:
        rig.stop.set()
        rig.join(2)
        rig.bus.shutdown()
    assert rc == 0, err
    assert "load 1/30: apply F = (" in err
    cal = cal_mod.load(out)
    rel = np.linalg.norm(np.asarray(cal.matrix) - rig.wrist.true_calibration()) / np.linalg.norm(rig.wrist.true_calibration())
    assert rel < 0.01


def test_interactive_needs_a_load_set_and_a_bus(capsys):
    rc, _, err = cli(capsys, "calibrate", "--interactive", "--no-record")
    assert rc == 2 and "needs --load-set" in err


def test_sigterm_during_hil_calibrate_ends_cleanly(tmp_path):
    """A signal during the fixture session: the recording closes with its footer, nothing is written, exit 3."""
    import os
    import signal
    import subprocess
    import sys
    import time

    from hybrid_hil.logs.reader import LogReader

    rec, out = tmp_path / "cal.mcap", tmp_path / "cal.yaml"
    proc = subprocess.Popen([sys.executable, "-m", "hybrid_hil.hil.cli", "calibrate", "--sim", "--record", str(rec),
                             "--out", str(out), "--set", "sim.fixture.hold_ticks=400"],
                            stdout=subprocess.PIPE, stderr=subprocess.PIPE, text=True)
    end = time.monotonic() + 120
    while time.monotonic() < end and not (rec.exists() and rec.stat().st_size > 4096):
        time.sleep(0.05)                       # the fixture programme has begun (chunks are written)
    assert proc.poll() is None, proc.communicate()
    os.kill(proc.pid, signal.SIGTERM)
    stdout, stderr = proc.communicate(timeout=120)
    assert proc.returncode == 3, stderr
    assert stderr.strip() == "hil: calibration interrupted (SIGTERM received); nothing written", stderr
    assert not out.exists()
    reader = LogReader(str(rec))
    list(reader)
    r = reader.report
    assert r.footer and r.clean_close and not r.skipped and r.corrupt_chunks == 0 and r.messages > 0
