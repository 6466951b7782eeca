"""hil run's side of recording health (issue 10): the live status line (exit 4: tests/logs/test_recording_safety.py)."""
from __future__ import annotations

from types import SimpleNamespace

from hybrid_hil.hil import run as run_mod


def test_status_line_shows_drops_and_a_stopped_recording():
    line = run_mod.StatusLine(SimpleNamespace(), SimpleNamespace(), None, quiet=True)
    assert line._recording() == ""
    line.recorder = SimpleNamespace(error=None, dropped=0)
    assert line._recording() == ""
    line.recorder = SimpleNamespace(error=None, dropped=17)
    assert line._recording().strip() == "rec dropped=17"
    line.recorder = SimpleNamespace(error="recording x failed: disk full", dropped=17)
    assert line._recording().strip() == "REC STOPPED"

