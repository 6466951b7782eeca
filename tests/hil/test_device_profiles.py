"""The same experiment over the native contract and over CiA 402: the loop cannot tell them apart."""
import json

from hybrid_hil.hil import cli
from hybrid_hil.logs.reader import LogReader


def _run(capsys, *extra):
    rc = cli.main(["run", "fig7", "--json", "--set", "settle_s=0.2", "--duration", "0.8", *extra])
    return rc, json.loads(capsys.readouterr().out)


def test_fig7_over_cia402_gives_the_native_contracts_metrics(capsys, tmp_path):
    rc_native, native = _run(capsys, "--no-record")
    rc, cia = _run(capsys, "--device", "cia402", "--out", str(tmp_path / "cia402.mcap"))
    assert rc == rc_native == 0 and cia["status"] == native["status"] == "completed"
    assert cia["cycles"] == native["cycles"]
    # positions in the drives' increments are the contract's resolution, torques per mille of a 1 N*m
    # rated torque are its 1 mN*m: the runs are the same run
    assert cia["metrics"] == native["metrics"]
    ids = {}
    for m in LogReader(str(tmp_path / "cia402.mcap"), topics=("/can/rx", "/can/tx")):
        frame_id = m.data[0] if isinstance(m.data, tuple) else m.data.id
        ids[frame_id] = ids.get(frame_id, 0) + 1
    assert ids[0x080] >= cia["cycles"]                          # SYNC
    assert ids[0x000] >= 2 and ids[0x601] and ids[0x581]         # NMT, SDO request/response
    assert ids[0x181] >= cia["cycles"] and ids[0x183] >= cia["cycles"] and ids[0x201] >= cia["cycles"]
    assert ids[0x701] and ids[0x703] and ids[0x77F]              # heartbeats: drives, wrist, host
