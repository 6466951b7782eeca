"""The project's error tree: one base for "the user gave us something wrong".

As python-can's ``CanError`` roots its errors, ``HilError`` roots every error a
user can fix: a bad config or file, a bus that will not open, a calibration
that cannot be right, a recording that cannot be written.  Each layer derives
its own (``ConfigError``, ``CalibrationError``, ``BusOpenError``,
``RecorderError``, ...); the CLI catches the base once and prints
``hil: error: <where>: <what>``.  It lives in ``drivers/``, the lowest layer,
so every layer can derive from it without importing upwards.

The tree (second bases kept where callers catch the builtin):

    HilError
    +-- UsageError                       a command line that cannot work (here)
    +-- ConfigError(ValueError)          drivers/config.py: a config file or --set value
    +-- CalibrationError(ValueError)     drivers/calibration.py: calibration, load set
    |   +-- LoadSetError                 drivers/loadsets.py
    +-- EncodeError(ValueError)          drivers/contract.py: a value outside its frame field
    +-- BusOpenError(RuntimeError)       drivers/bus.py
    +-- RecorderError(RuntimeError)      logs/recorder.py
    +-- ReplayError(ValueError)          logs/replay.py
    +-- MetricError(ValueError)          logs/metrics.py
    +-- DecodeError(ValueError)          logs/ros2.py: a corrupt message in a log
"""
from __future__ import annotations


class HilError(Exception):
    """Base of every error the user can fix; printed by the CLI as one line."""


class UsageError(HilError):
    """A command line that cannot work (a missing option, a contradiction); printed as one line."""
