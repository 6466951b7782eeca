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
    return ReplayHooks(experiment=experiment_from_text, metric_family=metric_family,
                       overrides=overrides_from_metadata)


def load_run(path, topics=None):
    """``logs.replay.load`` with the experiment rebuilt (experiment time, metrics of its family)."""
    return load(path, topics=topics, hooks=hooks())


def main(args) -> int:
    if getattr(args, "rerun", False):
        from hybrid_hil.hil.rerun import main as rerun_main
        return rerun_main(args)
    return _logs_main(args, hooks=hooks())
