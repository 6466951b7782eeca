"""Shared fixtures of tests/hil: the sweep tests' study, run once per session on the local pool."""
from pathlib import Path

import pytest

SWEEP_STUDY = Path(__file__).parents[1] / "data" / "sweep_study.yaml"


@pytest.fixture(scope="session")
def local_sweep(tmp_path_factory):
    """(study, results folder) of tests/hil/sweep_study.yaml run on 2 local workers."""
    from hybrid_hil.hil.sweep import load_study, run_study
    study = load_study(str(SWEEP_STUDY))
    out = tmp_path_factory.mktemp("sweep-local")
    run_study(study, out, workers=2, quiet=True)
    return study, out
