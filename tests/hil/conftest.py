"""Shared fixtures of tests/hil: the sweep tests' study, run once per session on the local pool."""
from pathlib import Path

import pytest

SWEEP_STUDY = Path(__file__).parents[1] / "data" / "sweep_study.yaml"


def parse_hil_args(argv):
    """The hil command's parser, as hil/cli.py hands it to the sweep."""
    from hybrid_hil.hil.cli import build_parser
    return build_parser().parse_args(argv)


@pytest.fixture(scope="session")
def local_sweep(tmp_path_factory):
    """(study, results folder) of tests/hil/sweep_study.yaml run on 2 local workers."""
    from hybrid_hil.hil.sweep import load_study, run_study
    study = load_study(str(SWEEP_STUDY))
    out = tmp_path_factory.mktemp("sweep-local")
    run_study(study, out, parse_hil_args, workers=2, quiet=True)
    return study, out
