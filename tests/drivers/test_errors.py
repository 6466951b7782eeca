"""One error tree (issue 18): every error class of the project a user can meet derives from HilError.

The test imports every module of the four layers and finds each exception
class defined there; one that does not derive from HilError must be named
in INTERNAL with the reason it never reaches the user.
"""
from __future__ import annotations

import importlib
import inspect
from pathlib import Path

import pytest

from hybrid_hil.drivers.errors import HilError, UsageError

ROOT = Path(__file__).resolve().parents[2]
INTERNAL = {
    "hybrid_hil.logs.reader._Bad": "caught inside the reader; each damaged record is counted and reported",
    "hybrid_hil.logs.mcap_format.FormatError": "caught inside the reader: a record that runs past its bounds is "
                                               "counted and reported as damage, never raised to the user",
}


def _error_classes():
    for layer in ("drivers", "sim_node", "logs", "hil"):
        for path in sorted((ROOT / layer).rglob("*.py")):
            parts = ["hybrid_hil", *path.relative_to(ROOT).with_suffix("").parts]
            if parts[-1] == "__init__":
                parts.pop()
            module = importlib.import_module(".".join(parts))
            for name, obj in vars(module).items():
                if inspect.isclass(obj) and issubclass(obj, BaseException) and obj.__module__ == module.__name__:
                    yield f"{obj.__module__}.{name}", obj


ERRORS = dict(_error_classes())


def test_the_tree_holds_the_layers_errors():
    for name in ("drivers.config.ConfigError", "drivers.calibration.CalibrationError", "drivers.bus.BusOpenError",
                 "drivers.contract.EncodeError", "drivers.loadsets.LoadSetError", "logs.writer.RecorderError",
                 "logs.replay.ReplayError"):
        assert f"hybrid_hil.{name}" in ERRORS, name


@pytest.mark.parametrize("name", sorted(ERRORS))
def test_every_error_class_derives_from_hil_error(name):
    if name in INTERNAL:
        assert not issubclass(ERRORS[name], HilError)
        return
    assert issubclass(ERRORS[name], HilError), f"{name}: derive it from HilError (or an error of its layer)"


def test_builtin_second_bases_stay_for_existing_callers():
    from hybrid_hil.drivers.bus import BusOpenError
    from hybrid_hil.drivers.calibration import CalibrationError
    from hybrid_hil.drivers.config import ConfigError
    assert issubclass(ConfigError, ValueError) and issubclass(CalibrationError, ValueError)
    assert issubclass(BusOpenError, RuntimeError)


def test_the_cli_prints_any_hil_error_as_one_line(capsys, monkeypatch):
    import hybrid_hil.hil.calibrate as calibrate
    from hybrid_hil.hil.cli import main

    def boom(args):
        raise UsageError("calibrate: a usage problem\nwith a second line")
    monkeypatch.setattr(calibrate, "main", boom)
    assert main(["calibrate"]) == 2
    assert capsys.readouterr().err == "hil: error: calibrate: a usage problem\n"
