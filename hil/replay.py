"""``hil replay``: the recording layer's replay (logs/replay.py) with what only the application knows passed in.

logs/ reads recordings but knows nothing of experiments; here the
application hands it the experiment loader (to rebuild the run from the
attached config and the recorded overrides: experiment time, the paper's
setpoints) and the metric family of the paper's figure (hil/summary.py), and
dispatches ``--rerun`` (hil/rerun.py: the recorded frames through the controller).
"""
from __future__ import annotations

from hybrid_hil.logs.replay import ReplayHooks, load
from hybrid_hil.logs.replay import main as _logs_main


def hooks() -> ReplayHooks:
    from hybrid_hil.hil.experiment import experiment_from_text, overrides_from_metadata
    from hybrid_hil.hil.summary import metric_family
    return ReplayHooks(experiment=_experiment_or_task(experiment_from_text), metric_family=_family(metric_family),
                       overrides=overrides_from_metadata)


def _experiment_or_task(experiment_from_text):
    """An experiment's config, or a task's (hil/tasks: a ``strategy``; hil/taskloop.py recorded it)."""
    def load(text: str, source: str, overrides):
        from hybrid_hil.drivers.config import parse_yaml
        if isinstance(parse_yaml(text, source).get("strategy"), dict):
            from hybrid_hil.hil.fig11 import task_from_text
            return task_from_text(text, source, overrides)
        return experiment_from_text(text, source, overrides)
    return load


def _family(metric_family):
    def family(exp):
        from hybrid_hil.hil.fig11 import PegTask
        return (None, {}) if isinstance(exp, PegTask) else metric_family(exp)
    return family


def load_run(path, topics=None):
    """``logs.replay.load`` with the experiment rebuilt (experiment time, metrics of its family)."""
    return load(path, topics=topics, hooks=hooks())


def main(args) -> int:
    if getattr(args, "rerun", False):
        from hybrid_hil.hil.rerun import main as rerun_main
        return rerun_main(args)
    return _logs_main(args, hooks=hooks())
