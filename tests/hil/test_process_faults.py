"""Process-level faults (the scenarios: hil/process_scenarios.py): ``hil run`` killed with SIGKILL, interrupted with SIGINT, and the node killed.

Two settings:

- the embedded rig: ``hil run`` as a subprocess with its in-process node
  (host, no network): SIGINT -> safe stop and a complete recording; SIGKILL
  -> the recording readable up to at most 0.1 s before the kill;
- the node as its own process: ``hil sim`` and ``hil run`` on python-can's
  ``udp_multicast`` inside ``../shared/netns/run-in-netns`` (a private
  loopback-only network namespace: nothing can leave the machine).  These
  tests re-run themselves in such a namespace; inside it (``HIL_IN_NETNS=1``
  and ``lo`` the only interface) they run for real.  udp_multicast is never
  opened outside that namespace.  The test process itself listens on the
  group as an observer and timestamps every frame.

Wall-clock runs on a loaded 2-core host stall now and then (tens of ms), so
the limits that are not under test are relaxed (``--set``), and each
scenario's own timeout is the one measured.
"""
from __future__ import annotations

import functools
import os
import signal
import subprocess
import sys
from pathlib import Path

import pytest

from hybrid_hil.drivers.ports import DeviceState
from hybrid_hil.hil.process_scenarios import (ASKED_NETNS, HAVE_MSGPACK, IN_NETNS, _interfaces,
                                              scenario_node_killed_process, scenario_sigint_embedded,
                                              scenario_sigint_with_node_process, scenario_sigkill_embedded,
                                              scenario_sigkill_with_node_process)

ROOT = Path(__file__).resolve().parents[2]
NETNS = ROOT.parent / "shared" / "netns" / "run-in-netns"


# ------------------------------------------------------------------------------------------
# the embedded rig: hil run as its own process, its node inside it
# ------------------------------------------------------------------------------------------
def test_sigint_embedded_safe_stop_and_complete_recording(tmp_path):
    r = scenario_sigint_embedded(tmp_path)
    assert r["rc"] == 3, r["stderr"][-2000:]
    assert "safe_stop: SIGINT received" in r["stdout"]
    log = r["log"]
    rep = log["report"]
    assert rep.complete and rep.clean_close and rep.footer, rep.text()
    assert any(e.startswith("safe stop: SIGINT received") for e in log["events"]), log["events"][-3:]
    # the last command on the bus: disabled, zero torque; then the disable request
    enable, _, tau1, tau2 = log["commands"][-1]
    assert (enable, tau1, tau2) == (0, 0.0, 0.0)
    assert log["controls"][-1][0] == 2   # Request.DISABLE
    assert len(log["controller"]) > 100   # it was stopped mid-run, not before it began


def test_sigkill_embedded_recording_readable_to_the_kill(tmp_path):
    r = scenario_sigkill_embedded(tmp_path)
    assert r["rc"] == -signal.SIGKILL, (r["rc"], r["stderr"][-2000:], r["log"]["events"][-3:])
    rep = r["log"]["report"]
    assert not rep.footer and not rep.corrupt_chunks and not rep.undecodable, rep.text()
    assert len(r["log"]["controller"]) > 100, rep.text()
    # readable up to at most 0.1 s before the kill
    assert r["gap_s"] is not None and r["gap_s"] <= 0.1, f"last message {r['gap_s']:.3f} s before the kill"


# ------------------------------------------------------------------------------------------
# the node as its own process (udp_multicast in a private network namespace)
# ------------------------------------------------------------------------------------------
def in_netns(fn):
    """Run the test inside run-in-netns (re-running this one test there), or for real when already inside."""
    @functools.wraps(fn)
    def wrapper(*args, **kwargs):
        if IN_NETNS:
            return fn(*args, **kwargs)
        if ASKED_NETNS:   # re-run here but the namespace is not loopback-only: never recurse, never go out
            pytest.fail(f"HIL_IN_NETNS=1 but this namespace has interfaces {sorted(_interfaces())}, not only lo")
        if not HAVE_MSGPACK:
            pytest.skip("python-can's udp_multicast needs msgpack, which the test extra does not install "
                        "(add msgpack to [project.optional-dependencies].test)")
        if not NETNS.exists():
            pytest.skip(f"no {NETNS} on this machine")
        node_id = f"{Path(__file__).relative_to(ROOT)}::{fn.__name__}"
        cmd = ["bash", str(NETNS), "--", sys.executable, "-m", "pytest", "-q", "-p", "no:cacheprovider",
               "-o", "addopts=", node_id]
        res = subprocess.run(cmd, cwd=ROOT, env={**os.environ, "HIL_IN_NETNS": "1"}, capture_output=True,
                             text=True, timeout=600)
        if res.returncode == 125:
            pytest.skip(f"no network namespace here: {res.stderr.strip()[-300:]}")
        assert res.returncode == 0, f"inside the namespace:\n{res.stdout[-6000:]}\n{res.stderr[-2000:]}"
    return wrapper


@in_netns
def test_sigkill_hil_run_node_zeroes_torque(tmp_path):
    r = scenario_sigkill_with_node_process(tmp_path)
    assert r["tripped"] and r["fault"] == "WATCHDOG", r
    # the node's own clock decides; the margins are for the observer's view (its arrival timestamps of the
    # last command and of the fault: 199.91 ms was seen in CI); never early on the node's own clock is
    # checked on a fake clock (tests/sim_node/test_node.py, "29 ms: not yet")
    assert r["watchdog_ms"] - 5.0 <= r["detection_ms"] <= r["watchdog_ms"] + 60.0, r["detection_ms"]
    assert r["latched"]
    rep = r["log"]["report"]
    assert not rep.footer and not rep.corrupt_chunks, rep.text()
    assert r["gap_s"] is not None and r["gap_s"] <= 0.1, f"last message {r['gap_s']:.3f} s before the kill"


@in_netns
def test_node_killed_controller_safe_stops(tmp_path):
    r = scenario_node_killed_process(tmp_path)
    assert r["rc"] == 3, r["stderr"][-2000:]
    events = r["log"]["events"]
    assert any(e.startswith("safe stop: sensor frames missing") for e in events), events[-3:]
    assert r["zero_command"] and r["detection_ms"] is not None
    assert r["log"]["report"].complete, r["log"]["report"].text()


@in_netns
def test_sigint_with_node_process(tmp_path):
    r = scenario_sigint_with_node_process(tmp_path)
    assert r["rc"] == 3, r["stderr"][-2000:]
    rep = r["log"]["report"]
    assert rep.complete and rep.clean_close, rep.text()
    assert any(e.startswith("safe stop: SIGINT received") for e in r["log"]["events"])
    assert r["stop_ms"] is not None
    assert DeviceState.READY in r["node_states"] and DeviceState.FAULT not in r["node_states"]
