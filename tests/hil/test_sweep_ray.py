"""hil sweep --ray: the tests' study as Ray tasks on a local Ray instance gives the local pool's table.

Skipped where Ray is not installed (it is the optional extra .[ray]; the test extra pulls it in).
Ray's start-up is heavy: one instance of 2 CPUs for this one test.
"""
import pytest

from hybrid_hil.hil.sweep import read_rows, run_study

from .conftest import parse_hil_args

ray = pytest.importorskip("ray", reason="Ray is not installed (pip install -e '.[ray]')")

# pytest-xdist (-n auto --dist loadgroup): the sweep tests on one worker, so the session's local_sweep
# fixture (8 runs on 2 worker processes) is run once, not once per xdist worker
pytestmark = pytest.mark.xdist_group("sweep")

SAME = ("point", "status", "reason", "cycles", "exit", "rise_s", "overshoot_pct", "ss_max_err_N", "contact_lost_s",
        "sim.plant.Kr", "friction", "seed", "overrides", "within_bounds")


def test_ray_gives_the_same_table_as_the_local_pool(local_sweep, tmp_path):
    study, local = local_sweep
    run_study(study, tmp_path / "ray", parse_hil_args, ray_address="local", workers=2, quiet=True)
    assert not ray.is_initialized()          # the instance we started is shut down
    on_ray, here = read_rows(tmp_path / "ray"), read_rows(local)
    assert len(on_ray) == len(here) == 8
    for a, b in zip(on_ray, here):
        assert {k: a.get(k) for k in SAME} == {k: b.get(k) for k in SAME}
        assert set(a) == set(b)              # the same columns (timing differs: it is wall time)
