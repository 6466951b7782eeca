"""hil replay: summary, CSV, plots, exports and bus replay of a synthetic fig7 recording; cut files."""
from __future__ import annotations

import json
import math

import numpy as np
import pytest

from hybrid_hil.logs import metrics, replay, ros2
from hybrid_hil.logs.recorder import Recorder

can = pytest.importorskip("can")
pytest.importorskip("hybrid_hil.hil.experiment")
from hybrid_hil.drivers.contract import load_contract  # noqa: E402
from hybrid_hil.hil.experiment import experiment_text  # noqa: E402
from hybrid_hil.hil.replay import hooks  # noqa: E402

HOOKS = hooks()

T0 = 1_700_000_000_000_000_000
RATE = 1000
SETTLE = 500
CYCLES = 2500
TAU = 0.010
LOST = (1200, 1230)  # ticks out of contact (sim truth)


def f_of(t_exp: float) -> float:
    return 0.0 if t_exp < 0.2 else 5.0 * (1.0 - math.exp(-(t_exp - 0.2) / TAU))


@pytest.fixture(scope="module")
def log(tmp_path_factory):
    path = tmp_path_factory.mktemp("rp") / "fig7.mcap"
    text, _ = experiment_text("fig7")
    sync = load_contract()["Sync"]
    with Recorder(path, {"experiment": "fig7", "overrides": "", "version": "0.0.test"},
                  {"config.yaml": text}, threaded=False) as rec:
        rec.log_event(T0, ros2.INFO, "loop", "run started")
        for k in range(CYCLES):
            t = T0 + k * 1_000_000
            te = (k - SETTLE) / RATE
            fd = 5.0 if te >= 0.2 else 0.0
            f = f_of(te)
            y = 0.30 + 1e-4 * math.sin(7 * te)
            data = sync.pack(k, k)   # the counter is taken modulo 15 (E2E Profile 1)
            if k == 1500:
                data = bytes([data[0] ^ 0xFF]) + data[1:]  # a corrupt CRC
            rec.put("can_tx", t, (sync.frame_id, False, False, False, len(data), data))
            rec.put("controller", t, (k, (1.0, 0.0), (0.0, 0.30), (fd, 0.0), (0.7, y), (f, 0.0), (0.0, 0.30 - y),
                                      (fd - f, 0.0), (0.0, 0.0), (0.0, 0.0), (0.0, 0.0)))
            rec.put("timing", t, (k, 1_000_000, 1000 * (k % 10), 50_000, 100_000, 0, 0))
            rec.put("sim_truth", t, ((f, 0.0, 0.0, 0.0, 0.0, 0.0), (0.2, 0.7), (0.0, 0.0), (0.0, 0.0), 0.70,
                                     not (LOST[0] <= k < LOST[1])))
            rec.put("joint_states", t, (("q1", "q2"), (0.2, 0.7), (0.0, 0.0), ()))
        rec.log_event(T0 + 1_000_000_000, ros2.WARN, "e2e", "Sync: CRC mismatch")
        rec.put("diagnostics", T0 + 2_000_000_000, ((0, "hil/bus", "ok", "controller", (("frames_sent", "2500"),)),))
    return path


def test_load_builds_arrays_in_experiment_time(log):
    rep = replay.load(log, hooks=HOOKS)
    assert rep.experiment is not None and rep.experiment.name == "fig7"
    c = rep.arrays["controller"]
    assert c["f"].shape == (CYCLES, 2) and c["t_exp"][0] == -0.5 and c["t_exp"][SETTLE] == 0.0
    assert c["f_d"][SETTLE + 200, 0] == 5.0 and c["f_d"][SETTLE + 199, 0] == 0.0


def test_summary(log):
    s = replay.summarize(replay.load(log, hooks=HOOKS))
    json.dumps(s)  # JSON-able as it is
    assert s["run"]["version"] == "0.0.test" and s["experiment"]["name"] == "fig7"
    assert s["duration_s"] == pytest.approx((CYCLES - 1) / RATE)
    topics = s["topics"]
    assert topics["/controller/state"]["count"] == CYCLES
    assert abs(topics["/controller/state"]["rate_hz"] - 1000.0) < 1e-6
    assert topics["/can/tx"]["type"] == "can_msgs/msg/Frame"
    assert [e["level"] for e in s["events"]] == ["INFO", "WARN"] and s["faults"] == 1
    assert s["events"][1]["t_s"] == pytest.approx(1.0)
    e2e = s["e2e"]["from_frames"]["tx"]["Sync"]
    assert e2e["corrupt"] == 1 and e2e["ok"] == CYCLES - 1
    assert s["e2e"]["runtime"]["hil/bus"]["frames_sent"] == "2500"
    tm = s["timing"]
    assert tm["cycles"] == CYCLES and tm["lateness_us"]["p50"] == pytest.approx(4.5, abs=0.6)
    assert tm["lateness_us"]["max"] == 9.0 and tm["period_us"]["p50"] == 1000.0 and tm["tick_gaps"] == 0
    assert s["read"]["complete"] and s["recorder"]["dropped"] == "0"


def test_metrics_are_logs_metrics_on_the_recorded_arrays(log):
    m = replay.summarize(replay.load(log, hooks=HOOKS))["metrics"]
    assert m["family"] == "fig7"
    t = (np.arange(CYCLES) - SETTLE) / RATE
    f = np.array([f_of(x) for x in t])
    fd = np.where(t >= 0.2, 5.0, 0.0)
    y = 0.30 + 1e-4 * np.sin(7 * t)
    contact = ~((np.arange(CYCLES) >= LOST[0]) & (np.arange(CYCLES) < LOST[1]))
    want = metrics.summarize("fig7", metrics.RunArrays(t=t, force_x=f, force_x_d=fd, pos_y=y,
                                                       pos_y_d=np.full(CYCLES, 0.30), contact=contact),
                             step_at=0.2, amplitude=5.0)
    for k, v in want.items():
        assert m[k] == pytest.approx(v, rel=1e-9, abs=1e-12), k
    assert m["contact_lost_s"] == pytest.approx(0.030, abs=1e-6)
    assert 0.02 < m["rise_s"] < 0.08


def test_text_summary_and_cli_json(log, capsys):
    text = replay.format_summary(replay.summarize(replay.load(log, hooks=HOOKS)))
    assert "/controller/state" in text and "fig7" in text and "Sync: CRC mismatch" in text
    assert replay.main([str(log), "--json"], hooks=HOOKS) == 0
    out = json.loads(capsys.readouterr().out)
    assert out["topics"]["/loop/timing"]["count"] == CYCLES


def test_hil_cli_namespace_is_accepted(log, capsys):
    from hybrid_hil.hil.cli import build_parser
    args = build_parser().parse_args(["replay", str(log), "--json"])
    assert replay.main(args, hooks=HOOKS) == 0
    assert json.loads(capsys.readouterr().out)["metrics"]["family"] == "fig7"


def test_csv(log, tmp_path):
    rep = replay.load(log, hooks=HOOKS)
    paths = replay.write_csv(rep, tmp_path)
    names = sorted(p.rsplit("/", 1)[-1] for p in paths)
    assert names == sorted(["can_tx.csv", "controller.csv", "timing.csv", "sim_truth.csv", "joint_states.csv",
                            "events.csv", "diagnostics.csv"])
    import csv
    with open(tmp_path / "controller.csv") as f:
        rows = list(csv.reader(f))
    head = rows[0]
    assert head[:3] == ["t [s]", "t_exp [s]", "tick"] and "f_X [N]" in head and "x_Y [m]" in head
    assert "tau_q1 [N*m]" in head and "tau_q2 [N]" in head
    assert len(rows) == CYCLES + 1
    k = SETTLE + 300
    row = dict(zip(head, rows[k + 1]))
    assert float(row["t [s]"]) == pytest.approx(k / RATE) and float(row["t_exp [s]"]) == pytest.approx(0.3)
    assert float(row["f_X [N]"]) == pytest.approx(f_of(0.3))
    with open(tmp_path / "joint_states.csv") as f:
        head = next(csv.reader(f))
    assert head == ["t [s]", "position_q1 [rad]", "position_q2 [m]", "velocity_q1 [rad/s]", "velocity_q2 [m/s]"]
    with open(tmp_path / "can_tx.csv") as f:
        rows = list(csv.reader(f))
    assert rows[0][-1] == "data [hex]" and rows[1][1] == "0x80" and float(rows[1][0]) == 0.0


def test_plots(log, tmp_path):
    paths = replay.write_plots(replay.load(log, hooks=HOOKS), tmp_path)
    assert sorted(p.rsplit("/", 1)[-1] for p in paths) == ["force.png", "position.png", "timing.png"]
    for p in paths:
        with open(p, "rb") as f:
            assert f.read(8) == b"\x89PNG\r\n\x1a\n"


@pytest.mark.parametrize("suffix", [".asc", ".blf", ".log"])
def test_export(log, tmp_path, suffix):
    out = tmp_path / f"frames{suffix}"
    assert replay.main([str(log), "--export", str(out)]) == 0
    back = list(can.LogReader(out))
    assert len(back) == CYCLES and back[7].arbitration_id == 0x80


def test_bus_replay_keeps_the_recorded_spacing(log):
    now = [0.0]
    waits = []

    def clock():
        return now[0]

    def sleep(s):
        waits.append(s)
        now[0] += s

    with can.Bus(interface="virtual", channel="replay-test", receive_own_messages=False) as tx, \
            can.Bus(interface="virtual", channel="replay-test") as rx:
        n = replay.replay_to_bus(log, tx, direction="tx", clock=clock, sleep=sleep)
        got = 0
        while rx.recv(timeout=0) is not None:
            got += 1
    assert n == CYCLES and got == CYCLES
    assert sum(waits) == pytest.approx((CYCLES - 1) * 1e-3, rel=1e-6)
    assert max(waits) == pytest.approx(1e-3, rel=1e-6)
    with pytest.raises(replay.ReplayError, match="speed"):
        replay.replay_to_bus(log, None, speed=0)


def test_cut_file_replays_what_is_readable(log, tmp_path, capsys):
    data = log.read_bytes()
    cut = tmp_path / "cut.mcap"
    cut.write_bytes(data[:int(len(data) * 0.6)])
    assert replay.main([str(cut), "--json"]) == 0
    captured = capsys.readouterr()
    s = json.loads(captured.out)
    assert not s["read"]["complete"] and not s["read"]["footer"] and s["read"]["lost_bytes"] > 0
    assert 0 < s["topics"]["/controller/state"]["count"] < CYCLES
    assert "no footer" in captured.err
    assert s["recorder"] is None


def test_nothing_readable_exits_non_zero(tmp_path, capsys):
    bad = tmp_path / "bad.mcap"
    bad.write_bytes(b"not an mcap file")
    assert replay.main([str(bad)]) == 2          # bad input: the house's exit 2
    assert "nothing readable" in capsys.readouterr().err
    assert replay.main([str(tmp_path / "missing.mcap")]) == 2


def _slow_log(path, rate=10, clock="lockstep"):
    text, _ = experiment_text("fig7")
    settle = round(0.5 * rate)
    with Recorder(path, {"experiment": "fig7", "overrides": f"rate_hz={rate}", "clock": clock},
                  {"config.yaml": text}, threaded=False) as rec:
        for k in range(settle + 3 * rate):
            t = T0 + k * round(1e9 / rate)
            te = (k - settle) / rate
            fd = 5.0 if te >= 0.2 else 0.0
            rec.put("controller", t, (k, (1.0, 0.0), (0.0, 0.30), (fd, 0.0), (0.7, 0.3), (0.9 * fd, 0.0),
                                      (0.0, 0.0), (0.1 * fd, 0.0), (0.0, 0.0), (0.0, 0.0), (0.0, 0.0)))
            rec.put("timing", t, (k, round(1e9 / rate), 0 if clock == "lockstep" else 1000 + k, 40_000 + k,
                                  90_000, 0, 0))
    return path


@pytest.mark.parametrize("rate", [10, 1000])
def test_plots_draw_samples_as_steps_with_the_12_hz_line(tmp_path, rate):
    rep = replay.load(_slow_log(tmp_path / "slow.mcap", rate=rate), hooks=HOOKS)
    assert rep.experiment.rate_hz == rate
    figs: list = []
    replay.write_plots(rep, tmp_path / "plots", figures=figs)
    force = figs[0].axes[0]
    lines = {ln.get_label(): ln for ln in force.get_lines()}
    assert lines["setpoint F_d"].get_drawstyle() == "steps-post"
    twelve = [lb for lb in lines if "12 Hz" in lb]
    assert len(twelve) == 1 and (("no low-pass" in twelve[0]) == (rate <= 24))
    import matplotlib.pyplot as plt
    for f in figs:
        plt.close(f)


@pytest.mark.parametrize("clock", ["lockstep", "wall"])
def test_timing_plot_lateness_panel_and_count_labels(tmp_path, clock):
    rep = replay.load(_slow_log(tmp_path / "t.mcap", rate=1000, clock=clock), hooks=HOOKS)
    figs: list = []
    replay.write_plots(rep, tmp_path / "plots", figures=figs)
    timing = figs[-1]
    lateness = timing.axes[1]
    if clock == "lockstep":
        assert "lockstep" in lateness.get_title() and lateness.get_lines()[0].get_ydata().size == 3500
    else:
        assert lateness.get_yscale() == "log" and lateness.get_xlabel().startswith("wake-up lateness")
    period = timing.axes[0]
    fmt = period.yaxis.get_major_formatter()
    assert [fmt(v, 0) for v in (1, 2, 10, 100)] == ["1", "2", "10", "100"]
    import matplotlib.pyplot as plt
    for f in figs:
        plt.close(f)
