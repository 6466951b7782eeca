"""Bad input: a corpus of malformed experiment and calibration files, and fuzzing of configs and raw frames.

Every corpus file (tests/data/bad_configs, tests/data/bad_calibrations) says
on its first line what the error must name: ``# expect: <key.path>: <reason>``
(the text that must follow the file's name on the error line) or
``# expect-anywhere: <text>`` for errors with no key path (not YAML, not a
mapping).  ``hil run`` must exit 2 with exactly one stderr line,
``hil: error: <file>: <key.path>: <reason>``, and no traceback.

The fuzzers: random YAML-ish configs through the experiment loader (and
what ``hil run`` builds from a loaded experiment) raise nothing but
ConfigError; random frames (random IDs, flags, payloads, with a wrong or a
right CRC) through the controller's and the node's ports raise nothing.
"""
from __future__ import annotations

import copy
import math
import subprocess
import sys
from pathlib import Path

import can
import pytest
import yaml
from hypothesis import HealthCheck, given, settings, strategies as st

from hybrid_hil.drivers.contract import load_contract
from hybrid_hil.drivers.e2e import crc8_continue, crc8_prefix
from hybrid_hil.drivers.ports import ControllerPort, Port
from hybrid_hil.hil.cli import main
from hybrid_hil.drivers.config import ConfigError, YAML_MAX_NODES, parse_yaml
from hybrid_hil.hil.experiment import experiment_from_text, experiment_text

ROOT = Path(__file__).resolve().parents[2]
DATA = ROOT / "tests" / "data"
BAD_CONFIGS = sorted((DATA / "bad_configs").glob("*.yaml"))
BAD_CALIBRATIONS = sorted((DATA / "bad_calibrations").glob("*.yaml"))
C = load_contract()

KNOWN_BROKEN: dict[str, str] = {}   # corpus files whose one-line error is known not to come (none)


def _expectation(path: Path) -> tuple[str, bool]:
    first = path.read_text().splitlines()[0]
    for tag, anywhere in (("# expect-anywhere:", True), ("# expect:", False)):
        if first.startswith(tag):
            return first[len(tag):].strip(), anywhere
    raise AssertionError(f"{path.name}: first line must be '# expect: ...' or '# expect-anywhere: ...'")


def _check_one_line_error(capsys, argv: list[str], source: str, expect: str, anywhere: bool) -> None:
    rc = main(argv)
    err = capsys.readouterr().err
    lines = [line for line in err.splitlines() if line.strip()]
    assert rc == 2, f"exit {rc}, stderr {err!r}"
    assert len(lines) == 1, lines
    line = lines[0]
    assert line.startswith(f"hil: error: {source}: "), line
    assert "Traceback" not in err
    if anywhere:
        assert expect in line, line
    else:
        assert line.startswith(f"hil: error: {source}: {expect}"), line


def _params(paths):
    out = []
    for p in paths:
        marks = [pytest.mark.xfail(strict=True, reason=KNOWN_BROKEN[p.name])] if p.name in KNOWN_BROKEN else []
        out.append(pytest.param(p, id=p.stem, marks=marks))
    return out


def test_the_corpus_covers_the_issue():
    names = {p.stem for p in BAD_CONFIGS}
    for kind in ("wrong_type", "missing", "unknown_key", "nan", "non_binary_s", "rate_above_bus", "singular_frame",
                 "negative_stiffness",
                 # issue 10: every documented value works or is refused
                 "duration_shorter_than_a_period", "duration_overflow", "huge_integer", "alias_bomb_rate",
                 "alias_bomb_description", "deep_nesting", "duplicate_key", "selection_in_controller", "unsafe_name",
                 "start_pose_outside_encoder_range", "stuck_value_outside_adc"):
        assert any(n.startswith(kind) for n in names), kind
    cal_names = {p.stem for p in BAD_CALIBRATIONS}
    for kind in ("wrong_type", "missing", "unknown_key", "nan", "alias_bomb_units", "duplicate_key"):
        assert any(n.startswith(kind) for n in cal_names), kind


@pytest.mark.parametrize("path", _params(BAD_CONFIGS))
def test_bad_experiment_file_one_line_error_naming_the_key(path, capsys, tmp_path):
    expect, anywhere = _expectation(path)
    try:
        _check_one_line_error(capsys, ["run", str(path), "--no-record", "--quiet"], path.name, expect, anywhere)
    except Exception as exc:   # a traceback out of main() is this test's failure, not pytest's error
        if isinstance(exc, AssertionError):
            raise
        raise AssertionError(f"hil run {path.name} raised {type(exc).__name__}: {exc}") from None


@pytest.mark.parametrize("path", _params(BAD_CALIBRATIONS))
def test_bad_calibration_file_one_line_error_naming_the_key(path, capsys):
    expect, anywhere = _expectation(path)
    _check_one_line_error(capsys, ["run", "fig7", "--calibration", str(path), "--no-record", "--quiet"],
                          str(path), expect, anywhere)


@pytest.mark.parametrize("path", [BAD_CONFIGS[0], BAD_CALIBRATIONS[0]], ids=["config", "calibration"])
def test_bad_input_in_a_real_process(path):
    """The same through the installed command: exit status 2, one stderr line, nothing on stdout."""
    argv = ["run", str(path), "--no-record"] if "bad_configs" in str(path) else \
        ["run", "fig7", "--calibration", str(path), "--no-record"]
    res = subprocess.run([sys.executable, "-m", "hybrid_hil.hil.cli"] + argv, cwd=ROOT, capture_output=True, text=True,
                         timeout=120)
    assert res.returncode == 2, res.stderr
    assert len(res.stderr.strip().splitlines()) == 1 and res.stderr.startswith("hil: error: "), res.stderr
    assert res.stdout == ""


# ------------------------------------------------------------------------------------------
# issue 10: every documented value works or is refused (command-line values, files)
# ------------------------------------------------------------------------------------------
def _one_line(capsys, argv: list[str]) -> str:
    rc = main(argv)
    err = capsys.readouterr().err
    lines = [line for line in err.splitlines() if line.strip()]
    assert rc == 2 and len(lines) == 1 and lines[0].startswith("hil: error: "), (rc, err)
    return lines[0]


@pytest.mark.parametrize("argv, expect", [
    (["--duration", "0"], "duration_s: must be finite and in (0, 1e+07], got 0.0"),
    (["--rate", "0"], "rate_hz: must be finite and in [10, 5000], got 0.0"),
    (["--duration", "1e-9"], "duration_s: 1e-09 s is shorter than one control period"),
    (["--duration", "1e306"], "duration_s: must be finite and in (0, 1e+07]"),
    (["--set", "name=../../x"], "name: '../../x' is not a safe file name"),
    (["--set", "name=.hidden"], "name: '.hidden' is not a safe file name"),
    (["--set", "controller.selection=[1, 0.5]"], "controller.selection: set by the experiment's top-level selection"),
    (["--set", "controller.rate_hz=500"], "controller.rate_hz: set by the experiment's top-level rate_hz"),
    (["--set", "sim.surface.offset=100"], "sim.surface.offset: the hand's start pose"),
    (["--set", "sim.faults.stuck_value=99999999"], "sim.faults.stuck_value: must be an integer in [0, 4095]"),
    (["--set", "sim.faults.seed=" + "9" * 400], "sim.faults.seed: integer out of range"),
    (["--out", ""], "--out: empty path"),
    (["--set", "sim.wrist.seed=-1"], "sim.wrist.seed: must be >= 0, got -1"),   # was a start-up exception
])
def test_refused_run_values_are_one_line(capsys, argv, expect):
    line = _one_line(capsys, ["run", "fig7", "--quiet"] + argv)
    assert expect in line, line


def test_a_short_wrist_adc_bounds_the_stuck_value(capsys):
    line = _one_line(capsys, ["run", "fig7", "--quiet", "--no-record", "--set", "sim.wrist.adc_bits=10",
                              "--set", "sim.wrist.bias_range=10", "--set", "sim.faults.stuck_value=2000"])
    assert "faults.stuck_value: 2000 outside the wrist's ADC range 0..1023" in line, line


@pytest.mark.parametrize("argv", [["sim", "-i", "virtual", "-c", "x", "--out", ""],
                                  ["calibrate", "--record", ""], ["run", "fig7", "--calibration", ""]])
def test_empty_paths_are_refused_not_defaulted(capsys, argv):
    assert "empty path" in _one_line(capsys, argv)


@pytest.mark.parametrize("argv, expect", [
    (["--rate", "0"], "--rate: rate_hz: must be finite and in [1, 48000], got 0.0"),
    (["--duration", "0"], "--duration: must be a positive number of seconds, got 0"),
    (["--set", "faults.stuck_value=99999999"], "faults.stuck_value: must be an integer in [0, 4095]"),
])
def test_refused_sim_values_are_one_line(capsys, argv, expect):
    line = _one_line(capsys, ["sim", "-i", "virtual", "-c", "sim-bad-input", "--quiet"] + argv)
    assert expect in line, line


@pytest.mark.parametrize("argv, expect", [
    (["--samples", "0"], "--samples: must be >= 1, got 0"),
    (["--threshold", "nan"], "--threshold: must be a positive % of full scale, got nan"),
    (["--threshold", "0"], "--threshold: must be a positive % of full scale, got 0"),
])
def test_refused_calibrate_values_are_one_line(capsys, argv, expect):
    assert expect in _one_line(capsys, ["calibrate", "--no-record"] + argv)


def test_a_run_is_named_by_a_safe_stem_of_its_file():
    text = experiment_text("fig7")[0]
    assert experiment_from_text(text, "my exp (v2).yaml").name == "my_exp__v2_"
    assert experiment_from_text(text, "..yaml").name == "custom"


def test_the_default_recording_lies_under_runs():
    from hybrid_hil.hil.experiment import load_experiment
    from hybrid_hil.hil.run import _default_out
    out = Path(_default_out(load_experiment("fig7", ["name=a.b-c_1"])))
    assert out.parent == Path("runs") and out.name.startswith("a.b-c_1-")


def _no_utf8(tmp_path: Path, name: str, good: str) -> Path:
    p = tmp_path / name
    p.write_bytes(good.encode()[:40] + b"\xff\xfe caf\xe9\n")
    return p


def test_non_utf8_files_are_one_line(capsys, tmp_path):
    exp = _no_utf8(tmp_path, "exp.yaml", experiment_text("fig7")[0])
    assert "not UTF-8 text" in _one_line(capsys, ["run", str(exp), "--no-record", "--quiet"])
    cal = _no_utf8(tmp_path, "cal.yaml", BAD_CALIBRATIONS[0].read_text())
    line = _one_line(capsys, ["run", "fig7", "--calibration", str(cal), "--no-record", "--quiet"])
    assert line.startswith(f"hil: error: {cal}: not UTF-8 text"), line


def test_a_long_wrong_value_is_not_printed_whole(capsys, tmp_path):
    text = (DATA / "bad_calibrations" / "wrong_units.yaml").read_text()
    cal = tmp_path / "cal.yaml"
    cal.write_text(text.replace("units: {force: lbf, moment: N*m}", "units: [" + ", ".join(["1"] * 20000) + "]"))
    line = _one_line(capsys, ["run", "fig7", "--calibration", str(cal), "--no-record", "--quiet"])
    assert "units: expected {force: N, moment: N*m}, got [1, 1, 1, 1, ...]" in line and len(line) < 300, line


LOAD_SET = """loads:
  - {mass: 2.0, gravity_dir: [0, 0, -1], lever_arm: [0.0, 0.0, 0.05]}
  - {wrench: [0, 0, 0, 0, 0, 1.5], wrench: [0, 0, 0, 0, 0, 2.5]}
"""


def test_duplicate_key_in_a_load_set_is_refused(capsys, tmp_path):
    from hybrid_hil.drivers.loadsets import LoadSetError, load_load_set
    p = tmp_path / "loads.yaml"
    p.write_text(LOAD_SET)
    with pytest.raises(LoadSetError, match=r"loads.yaml: line 3: invalid YAML: duplicate key 'wrench'"):
        load_load_set(p)
    line = _one_line(capsys, ["calibrate", "--interactive", "--load-set", str(p), "-i", "virtual", "-c", "ls-dup"])
    assert "duplicate key 'wrench'" in line, line
    p.write_bytes(b"loads: [\xff]\n")
    with pytest.raises(LoadSetError, match="not UTF-8 text"):
        load_load_set(p)


def test_merge_keys_may_still_be_overridden():
    assert parse_yaml("base: &b {a: 1, b: 2}\nm:\n  <<: *b\n  a: 3\n", "x.yaml")["m"] == {"a": 3, "b": 2}


def test_an_alias_bomb_costs_one_pass_in_a_real_process(tmp_path):
    """The bomb of the corpus through the installed command: it must end (a hang guard, not a speed test)."""
    bomb = DATA / "bad_configs" / "alias_bomb_description.yaml"
    res = subprocess.run([sys.executable, "-m", "hybrid_hil.hil.cli", "run", str(bomb), "--no-record"], cwd=ROOT,
                         capture_output=True, text=True, timeout=120)
    assert res.returncode == 2 and f"more than {YAML_MAX_NODES} values" in res.stderr, res.stderr
    assert len(res.stderr) < 300   # the expanded value is never printed


# ------------------------------------------------------------------------------------------
# fuzzing the configs
# ------------------------------------------------------------------------------------------
FIG7 = yaml.safe_load(experiment_text("fig7")[0])

scalars = st.one_of(
    st.none(), st.booleans(), st.integers(-10**6, 10**6),
    st.floats(allow_nan=True, allow_infinity=True), st.sampled_from(["", "x", "step", "ramp", "1e3", ".nan", "fast"]))
values = st.recursive(scalars, lambda inner: st.one_of(st.lists(inner, max_size=4),
                                                       st.dictionaries(st.sampled_from(["kind", "value", "at", "kp",
                                                                                        "x"]), inner, max_size=3)),
                      max_leaves=8)


def _paths(node, prefix=()):
    """Every key path of a nested mapping/list (lists by index)."""
    yield prefix
    if isinstance(node, dict):
        for k, v in node.items():
            yield from _paths(v, prefix + (k,))
    elif isinstance(node, list):
        for i, v in enumerate(node):
            yield from _paths(v, prefix + (i,))


FIG7_PATHS = [p for p in _paths(FIG7) if p]
EXTRA_KEYS = ["controller.force.kp", "controller.model.surface_stiffness", "controller.stages.damping.gain", "limits.force_max", "limits.workspace_x",
              "sim.node.rate_hz", "sim.faults.drop_rate", "sim.start.preload", "sim.wrist.adc_bits", "clock",
              "preset", "sim.plant.Kw", "sim.surface.ramp_velocity", "frame.angle", "bus.interface", "calibration"]


@st.composite
def mutated_configs(draw):
    data = copy.deepcopy(FIG7)
    for _ in range(draw(st.integers(1, 3))):
        if draw(st.booleans()):
            path = draw(st.sampled_from(FIG7_PATHS))
        else:
            path = tuple(draw(st.sampled_from(EXTRA_KEYS)).split("."))
        node = data
        ok = True
        for part in path[:-1]:
            try:
                node = node[part]
            except (KeyError, IndexError, TypeError):
                ok = False
                break
            if not isinstance(node, (dict, list)):
                ok = False
                break
        if not ok:
            continue
        last = path[-1]
        action = draw(st.sampled_from(["set", "set", "delete"]))
        try:
            if action == "delete":
                del node[last]
            else:
                node[last] = draw(values)
        except (KeyError, IndexError, TypeError):
            pass
    return data


def _build_everything(exp) -> None:
    """What hil run builds from a loaded experiment before the first cycle (not the bus)."""
    from hybrid_hil.hil.controller import HybridController
    from hybrid_hil.sim_node.node import SimNode
    from hybrid_hil.drivers.inproc import InProcessBus
    HybridController(exp.controller_params())
    sim = exp.sim_config()
    bus = InProcessBus("fuzz-config")
    try:
        SimNode(bus, sim)
    finally:
        bus.shutdown()


@settings(max_examples=150, deadline=None, suppress_health_check=[HealthCheck.too_slow])
@given(mutated_configs())
def test_fuzzed_configs_raise_only_config_errors(data):
    text = yaml.safe_dump(data, sort_keys=False)
    try:
        exp = experiment_from_text(text, "fuzz.yaml")
    except ConfigError as exc:
        msg = str(exc)
        assert msg.startswith("fuzz.yaml") and "\n" not in msg, msg
        return
    _build_everything_checked(exp)


def _build_everything_checked(exp) -> None:
    """A config that loaded must build: anything raised here would be a traceback from hil run."""
    _build_everything(exp)


@settings(max_examples=200, deadline=None)
@given(st.text(max_size=200))
def test_fuzzed_text_raises_only_config_errors(text):
    try:
        experiment_from_text(text, "fuzz.yaml")
    except ConfigError as exc:
        assert "\n" not in str(exc)


@settings(max_examples=100, deadline=None)
@given(st.lists(st.tuples(st.sampled_from(EXTRA_KEYS + [".".join(map(str, p)) for p in FIG7_PATHS
                                                         if all(isinstance(x, str) for x in p)]),
                          st.sampled_from(["1", "-1", "nan", "inf", "[1, 2]", "{a: 1}", "x", "", "true", "null",
                                           "1e9", "0"])), max_size=3))
def test_fuzzed_set_overrides_raise_only_config_errors(sets):
    from hybrid_hil.hil.experiment import load_experiment
    try:
        exp = load_experiment("fig7", [f"{k}={v}" for k, v in sets])
    except ConfigError as exc:
        assert "\n" not in str(exc)
        return
    _build_everything_checked(exp)


# ------------------------------------------------------------------------------------------
# fuzzing the frames
# ------------------------------------------------------------------------------------------
ALL_IDS = sorted(C.by_id)


@st.composite
def frames(draw):
    kind = draw(st.sampled_from(["random", "ours_random", "ours_crc_ok", "flags"]))
    if kind == "random":
        ext = draw(st.booleans())
        arb = draw(st.integers(0, 0x1FFFFFFF if ext else 0x7FF))
        data = draw(st.binary(max_size=8))
        return can.Message(arbitration_id=arb, is_extended_id=ext, data=data)
    fid = draw(st.sampled_from(ALL_IDS))
    codec = C.by_id[fid]
    if kind == "ours_random":
        data = draw(st.binary(min_size=0, max_size=8))
    else:
        # a sound frame (right length, right CRC) with an arbitrary payload: the handlers see any values
        body = bytearray(draw(st.binary(min_size=codec.length, max_size=codec.length)))
        body[0] = crc8_continue(crc8_prefix(codec.data_id), bytes(body), 1)
        data = bytes(body)
        assert codec.crc_ok(data)
        if kind == "flags":
            return can.Message(arbitration_id=fid, data=data, is_remote_frame=draw(st.booleans()),
                               is_error_frame=draw(st.booleans()), is_extended_id=draw(st.booleans()))
    return can.Message(arbitration_id=fid, data=data)


def _node():
    from hybrid_hil.drivers.inproc import InProcessBus
    from hybrid_hil.hil.experiment import load_experiment
    from hybrid_hil.sim_node.node import SimNode
    bus = InProcessBus("fuzz-frames")
    return SimNode(bus, load_experiment("fig7").sim_config()), bus


_NODE = {}


@settings(max_examples=300, deadline=None)
@given(st.lists(frames(), min_size=1, max_size=20))
def test_fuzzed_frames_never_raise_in_the_controller_port(msgs):
    from hybrid_hil.drivers import calibration as cal_mod
    from hybrid_hil.drivers.inproc import InProcessBus
    bus = InProcessBus("fuzz-ctl")
    try:
        port = ControllerPort(bus, calibration=cal_mod.nominal_calibration())
        for m in msgs:
            port.dispatch(m)
        f = port.wrist.planar_force()
        assert len(f) == 2
        assert port.frames_received == len(msgs)
    finally:
        bus.shutdown()


@settings(max_examples=300, deadline=None)
@given(st.lists(frames(), min_size=1, max_size=20))
def test_fuzzed_frames_never_raise_in_the_node(msgs):
    if "node" not in _NODE:
        _NODE["node"], _NODE["bus"] = _node()
    node = _NODE["node"]
    for m in msgs:
        node.port.dispatch(m)
    assert all(math.isfinite(v) for v in node.tau)   # only sound commands are applied, and they are finite
    assert node.port.frames_received > 0


def test_port_dispatch_counts_what_is_not_ours():
    from hybrid_hil.drivers.inproc import InProcessBus
    bus = InProcessBus("fuzz-count")
    try:
        port = Port(bus)
        port.dispatch(can.Message(arbitration_id=0x7FF, data=b"\x00"))
        port.dispatch(can.Message(arbitration_id=0x1234567, is_extended_id=True, data=b""))
        assert port.unknown_frames == 2 and port.frames_received == 2
    finally:
        bus.shutdown()


# ------------------------------------------------------------------------------------------
# review: the 3-joint pair (sim_node/node3.py, drivers/arm3_port.py) on the in-process bus's lean
# path (FD frames up to 64 bytes, sound CRCs on the new frames): counted and skipped, never raised
# ------------------------------------------------------------------------------------------
FD_IDS = sorted(fid for fid, codec in C.by_id.items() if codec.length > 8) or ALL_IDS


@st.composite
def frames3(draw):
    kind = draw(st.sampled_from(["lean", "lean_fd", "message_fd", "ours_crc_ok"]))
    fid = draw(st.sampled_from(ALL_IDS + FD_IDS)) if draw(st.booleans()) else draw(st.integers(0, 0x7FF))
    if kind == "ours_crc_ok" and fid in C.by_id:
        codec = C.by_id[fid]
        body = bytearray(draw(st.binary(min_size=codec.length, max_size=codec.length)))
        body[0] = crc8_continue(crc8_prefix(codec.data_id), bytes(body), 1)
        return "fd" if codec.length > 8 else "lean", fid, bytes(body)
    data = draw(st.binary(max_size=8 if kind == "lean" else 64))
    return kind, fid, data


def _send(bus, kind, fid, data):
    if kind == "lean":
        bus.send_frame(fid, data[:8])
    elif kind in ("lean_fd", "fd"):
        bus.send_fd_frame(fid, data)
    else:
        bus.send(can.Message(arbitration_id=fid, data=data, is_fd=True, is_extended_id=False))


_PAIR3 = {}


def _pair3():
    if not _PAIR3:
        from hybrid_hil.drivers.arm3_port import ControllerPort3
        from hybrid_hil.drivers.inproc import InProcessBus
        from hybrid_hil.sim_node.config import NodeParams, SimConfig
        from hybrid_hil.sim_node.node3 import SimNode3
        node_bus, host_bus, fuzz_bus = (InProcessBus("fuzz-3") for _ in range(3))
        sim = SimConfig(node=NodeParams(clock="lockstep", rate_hz=1000.0))
        from hybrid_hil.drivers import calibration as cal_mod
        _PAIR3.update(node=SimNode3(node_bus, sim, heartbeat="sim", fd=True), fuzz=fuzz_bus,
                      host=ControllerPort3(host_bus, calibration=cal_mod.nominal_calibration()))
    return _PAIR3["node"], _PAIR3["host"], _PAIR3["fuzz"]


@settings(max_examples=200, deadline=None)
@given(st.lists(frames3(), min_size=1, max_size=20))
def test_fuzzed_frames_never_raise_in_the_3_joint_node_or_port(msgs):
    node, host, fuzz = _pair3()
    got_node, got_host = node.port.frames_received, host.frames_received
    for m in msgs:
        _send(fuzz, *m)
    node.pump()      # the node's lean per-SYNC path and its dispatch
    host.drain()     # the host's 3-joint decoders
    assert node.port.frames_received - got_node >= len(msgs)
    assert host.frames_received - got_host >= len(msgs)
    assert len(node.tau) == 3 and all(math.isfinite(v) for v in node.tau)
    q, w = host.joints(), host.task_wrench()
    assert len(q) == 3 and len(w) == 3


# ------------------------------------------------------------------------------------------
# review: `hil run fig11 --set ...` fuzzed: a ConfigError of one line, or a task that builds
# ------------------------------------------------------------------------------------------
def _task_paths():
    from importlib import resources
    data = yaml.safe_load(resources.files("hybrid_hil.hil.tasks").joinpath("fig11.yaml").read_text())
    data["strategy"]["phases"] = {p["name"]: p for p in data["strategy"]["phases"]}   # as --set names them
    return [".".join(map(str, p)) for p in _paths(data) if p and all(isinstance(x, str) for x in p)]


TASK_PATHS = _task_paths() + ["strategy.phases.nosuch.timeout_s", "controller.stages.stiffness.memory_s",
                              "controller.stages.damping.kind", "sim.peg.hole_depth", "wrist.adc_bits",
                              "strategy.phases.touch.exits.0.value", "controller.rate_hz"]


@settings(max_examples=120, deadline=None, suppress_health_check=[HealthCheck.too_slow])
@given(st.lists(st.tuples(st.sampled_from(TASK_PATHS),
                          st.sampled_from(["1", "-1", "0", "nan", "inf", "[1, 2]", "[1, 0, 0]", "{a: 1}", "x", "",
                                           "true", "null", "1e9", "1e-9", "[]"])), min_size=1, max_size=3))
def test_fuzzed_task_overrides_raise_only_config_errors(sets):
    from hybrid_hil.drivers.inproc import InProcessBus
    from hybrid_hil.hil.fig11 import load_task
    from hybrid_hil.hil.taskloop import StrategyTask, rig_for
    from hybrid_hil.sim_node.node3 import SimNode3
    try:
        task = load_task("fig11", [f"{k}={v}" for k, v in sets])
    except ConfigError as exc:
        msg = str(exc)
        assert msg.startswith(("fig11.yaml: ", "--set ")) and "\n" not in msg, msg
        return
    # what `hil run fig11` builds before its first cycle: the strategy's controllers, the rig and its node
    StrategyTask(task, 1.0 / task.rate_hz)
    sim, rig3, _ = rig_for(task)
    bus = InProcessBus("fuzz-task")
    try:
        SimNode3(bus, sim, rig=rig3, heartbeat="sim", fd=True)
    finally:
        bus.shutdown()
