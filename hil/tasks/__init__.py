"""Task files beyond the single-constraint experiments: fig11.yaml, the peg-in-hole strategy (hil/fig11.py).

``is_task`` / ``is_task_file`` live here rather than in hil/fig11.py so that ``hil run fig7`` can tell an
experiment from a task without importing the 3-joint rig (its arm, plant, peg and strategy modules).
"""
from __future__ import annotations

from importlib import resources
from pathlib import Path

TASKS_PACKAGE = "hybrid_hil.hil.tasks"


def is_task(name: str | None) -> bool:
    """Whether ``hil run NAME`` names a task rather than an experiment: a shipped one (hil/tasks/NAME.yaml),
    or a task file (``is_task_file``: e.g. a copy of fig11.yaml to edit)."""
    if not name:
        return False
    if "/" in name or name.endswith((".yaml", ".yml")):
        return is_task_file(name)
    return resources.files(TASKS_PACKAGE).joinpath(f"{name}.yaml").is_file()


def is_task_file(path: str | Path) -> bool:
    """Whether ``path`` is a YAML file whose top level names a ``strategy`` (a task's phases; an experiment
    has none).  A file that cannot be read or parsed is not a task (the experiment loader names its error)."""
    from hybrid_hil.drivers.config import ConfigError, parse_yaml
    p = Path(path)
    try:
        if not p.is_file():
            return False
        data = parse_yaml(p.read_text(encoding="utf-8"), p.name)
    except (ConfigError, OSError, UnicodeDecodeError):
        return False
    return isinstance(data, dict) and "strategy" in data
