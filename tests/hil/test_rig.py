"""Issue 11: the simulated rig as the paper writes it, through the whole stack.

The paper preset's Fig 7 per wrist seed (bench/fig7_seeds.py prints the full table), eq (18)'s
hand mode in the sensed force at 1 kHz, the recorded overrides and tare, the metric windows.
"""
from __future__ import annotations

import json
import math

import numpy as np
import pytest

from hybrid_hil.hil.cli import main
from hybrid_hil.hil.experiment import load_experiment
from hybrid_hil.sim_node.plant import ArmPlant, PlantParams
from hybrid_hil.sim_node.wrist import WristParams, WristSensor


def hil_run(capsys, name, *extra):
    rc = main(["run", name, "--json", "--no-record", *extra])
    return rc, json.loads(capsys.readouterr().out)


# -- the task frame ------------------------------------------------------------------------------
@pytest.mark.parametrize("name", ["fig7", "fig7-1n", "fig7-10n", "fig8", "fig10"])
def test_no_axis_of_C_is_one_joints_action_at_the_start(name):
    exp = load_experiment(name)
    sim = exp.sim_config()
    plant = ArmPlant(sim.plant, sim.surface)
    plant.place_touching(sim.start.c_y, sim.start.frame_origin)
    from hybrid_hil.drivers.arm import jacobian
    s = plant.state
    assert math.degrees(s.q1) == pytest.approx(30.0, abs=0.05) and s.q2 == pytest.approx(0.60, abs=1e-3)
    j = jacobian(s.q1, s.q2, sim.plant.geometry.link_offset)
    # every entry well away from 0: each task axis needs both joints
    assert np.min(np.abs(j)) > 0.15


# -- Fig 7, paper preset, 60 Hz, per wrist seed ------------------------------------------------------
PAPER_FIG7 = ("fig7", "--preset", "paper", "--rate", "60")


def _fig7_bounds(m):
    assert 0.12 <= m["rise_s"] <= 0.22, m
    assert m["overshoot_pct"] <= 15.0, m
    assert m["ss_max_err_N"] < 1.0, m


def test_paper_fig7_5n_with_the_wrist_noise_off(capsys):
    rc, s = hil_run(capsys, *PAPER_FIG7, "--set", "sim.wrist.noise_rms=0")
    assert rc == 0 and s["status"] == "completed" and s["tare"] is True
    _fig7_bounds(s["metrics"])
    assert s["metrics"]["contact_lost_s"] == 0.0


# Measured on the corrected rig (docs/rig.md, bench/fig7_seeds.py): seeds 0, 2, 3 and 4 miss a
# bound (rise < 0.03 s and overshoot > 20 %); seeds 1 and 5 meet them since the tare averages only
# fresh samples of its own SYNCs (they missed by overshoot 15.5 / 15.4 % before).
# Reason: with the joints stuck before the step, the paper's force PI integrates the gauge
# noise (0.2 N per sample, clipped at tau_max = 0.1 N) at Kfi = 220/s: a random walk of up to
# 0.37 N per 60 Hz tick on joint 2's torque, ~2 N after the 0.7 s before the step.  Where it
# walks up, the first tick of the step breaks joint 2 loose far beyond its stick; noise-free the
# same run rises in 0.171 s with 8.9 % overshoot.  Strict xfails: a fix shows up.
PAPER_FIG7_MISSES = {0, 2, 3, 4}


@pytest.mark.parametrize("seed", [pytest.param(s, marks=pytest.mark.xfail(
    strict=True, reason="pre-step noise random walk of the paper's force integral (test comment)"))
    if s in PAPER_FIG7_MISSES else s for s in range(6)])
def test_paper_fig7_5n_on_every_wrist_seed(capsys, seed):
    rc, s = hil_run(capsys, *PAPER_FIG7, "--set", f"sim.wrist.seed={seed}")
    assert rc == 0 and s["status"] == "completed"
    _fig7_bounds(s["metrics"])


# -- eq (18) in the sensed force at 1 kHz ------------------------------------------------------------
def _peak_hz(x: np.ndarray, fs: float) -> float:
    x = (x - x.mean()) * np.hanning(len(x))
    nfft = 16 * len(x)
    mag = np.abs(np.fft.rfft(x, nfft))
    i = int(np.argmax(mag[1:])) + 1
    a, b, c = np.log(mag[i - 1:i + 2])
    return (i + 0.5 * (a - c) / (a - 2 * b + c)) * fs / nfft


@pytest.mark.parametrize("kr", [9e5, 1e6])
def test_eq18_hand_mode_in_the_sensed_force_at_1khz(kr):
    # The hand between wrist and surface rings at sqrt((Kr + Kw) / M3) / 2 pi (272.5 / 280.4 Hz):
    # below the 500 Hz Nyquist limit of a 1 kHz servo, so it shows in the gauge counts the
    # controller reads (through the wrist's calibration, noise and quantization included).
    params = PlantParams(Kr=kr)
    plant = ArmPlant(params)
    tau = plant.place_touching(0.45, preload=5.0)
    plant.advance(tau, 0.01)
    plant.tap((2e-3, 0.0))
    wrist = WristSensor(WristParams(seed=0, hand_mass=params.M3))
    cal = wrist.true_calibration()
    base = wrist.true_no_load_counts()
    fs, n = 1000, 1000
    sensed = np.empty(n)
    truth = np.empty(n)
    for i in range(n):
        out = plant.outputs()
        g = np.asarray(wrist.counts_from_planar(out.wrist_force_Hx, out.wrist_force_Hy), float)
        sensed[i] = (cal @ (g - base))[0]
        truth[i] = out.wrist_force_Hx
        plant.advance(tau, 1.0 / fs)
    assert plant.outputs().stuck1 and plant.outputs().stuck2
    fn = math.sqrt((kr + params.Kw) / params.M3) / (2 * math.pi)
    assert _peak_hz(truth, fs) == pytest.approx(fn, rel=0.01)
    assert _peak_hz(sensed, fs) == pytest.approx(fn, rel=0.01)
    assert np.std(sensed - sensed.mean()) > 3 * 0.17     # well above the gauge noise


# -- recording: overrides as a list, the tare, the metric windows -----------------------------------
def test_overrides_with_spaces_replay_whole_and_the_tare_is_recorded(capsys, tmp_path):
    from hybrid_hil.hil.replay import load_run   # logs.replay with the experiment loader of hil (issue 18)
    from hybrid_hil.logs.reader import LogReader
    from hybrid_hil.hil.rerun import rerun
    out = tmp_path / "run.mcap"
    surface = "sim.surface={kind: fixed, offset: 0.5962, normal_angle: 3.141592653589793}"
    rc = main(["run", "fig7", "--duration", "0.3", "--quiet", "--json", "--set", surface,
               "--set", "frame.origin=[0.0, -0.1325]", "--out", str(out)])
    s = json.loads(capsys.readouterr().out)
    assert rc == 0 and s["tare"] is True
    assert set(s["windows"]) == set(s["metrics"]) and s["windows"]["ss_max_err_N"][1] == pytest.approx(0.3, abs=2e-3)
    reader = LogReader(out, topics=[])
    list(reader)
    meta = reader.metadata["hil"]
    assert json.loads(meta["overrides"]) == [surface, "frame.origin=[0.0, -0.1325]", "duration_s=0.3"]
    assert meta["tare"].startswith("on (200 samples")
    rep = load_run(out)
    assert rep.experiment is not None, rep.experiment_error
    assert rep.experiment.sim.surface.offset == 0.5962 and rep.experiment.duration_s == 0.3
    r = rerun(str(out))
    assert r["commands_compared"] > 0 and r["identical"] == r["commands_compared"]


# -- review: a node that fails to start leaves no bus open -------------------------------------------
def test_a_node_that_fails_to_start_shuts_the_rigs_buses(monkeypatch):
    from hybrid_hil.drivers.inproc import InProcessBus
    from hybrid_hil.hil import rig as rig_mod
    from hybrid_hil.sim_node.config import SimConfig

    made = []
    real_init = InProcessBus.__init__

    def init(self, *a, **k):
        real_init(self, *a, **k)
        made.append(self)
    monkeypatch.setattr(InProcessBus, "__init__", init)
    shut = []
    real_shutdown = InProcessBus.shutdown
    monkeypatch.setattr(InProcessBus, "shutdown", lambda self: (shut.append(self), real_shutdown(self)))

    def broken_node(*a, **k):
        raise ValueError("the node's plant refused its parameters")
    with pytest.raises(ValueError, match="refused"):
        rig_mod.EmbeddedRig(SimConfig(), node_factory=broken_node)
    assert len(made) == 2 and set(map(id, shut)) == set(map(id, made))
