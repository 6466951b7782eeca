"""The project's error tree: one base for "the user gave us something wrong".

As python-can's ``CanError`` roots its errors, ``HilError`` roots every error a
user can fix: a bad config or file, a bus that will not open, a calibration
that cannot be right, a recording that cannot be written.  Each layer derives
its own (``ConfigError``, ``CalibrationError``, ``BusOpenError``,
``RecorderError``, ...); the CLI catches the base once and prints
``hil: error: <where>: <what>``.  It lives in ``drivers/``, the lowest layer,
so every layer can derive from it without importing upwards.
"""
from __future__ import annotations


class HilError(Exception):
    """Base of every error the user can fix; printed by the CLI as one line."""
