"""Lockstep recordings are bit-identical run to run (issue 13's determinism constraint), and the embedded
rig's lean frame path (drivers/inproc.py) records exactly what the python-can Message path records."""
from hybrid_hil.drivers.inproc import InProcessBus
from hybrid_hil.drivers.ports import Port
from hybrid_hil.hil.cli import main
from hybrid_hil.logs.reader import LogReader

WALL = {"/loop/timing", "/diagnostics", "/rosout"}     # what the wall clock measures (and the events)


def _streams(path) -> dict:
    """Every message stream after the loop starts, log times relative to the first controller state."""
    msgs = list(LogReader(str(path)))
    t0 = min(m.log_time for m in msgs if m.topic == "/controller/state")
    out: dict = {}
    for m in msgs:
        if m.topic not in WALL and m.log_time >= t0:
            out.setdefault(m.topic, []).append((m.log_time - t0, m.data))
    return out


def _run(path, capsys) -> dict:
    rc = main(["run", "fig9", "--duration", "0.3", "--json", "--out", str(path)])
    capsys.readouterr()
    assert rc == 0
    return _streams(path)


def test_two_lockstep_runs_record_the_same_bits_and_the_lean_path_records_what_python_can_does(
        tmp_path, capsys, monkeypatch):
    first = _run(tmp_path / "a.mcap", capsys)
    assert len(first["/can/rx"]) > 1000 and len(first["/can/tx"]) > 500
    assert _run(tmp_path / "b.mcap", capsys) == first
    # without the lean path every frame is a can.Message through BusABC, as on an external bus
    monkeypatch.delattr(InProcessBus, "recv_frame")
    bus = InProcessBus("lean-off-check")
    try:
        assert Port(bus)._recv_frame is None
    finally:
        bus.shutdown()
    assert _run(tmp_path / "c.mcap", capsys) == first
