"""The task-level strategy (hil/strategy.py): each exit condition, ramps, accommodation, timeouts."""
import pytest

from hybrid_hil.hil.strategy import ExitCondition, Phase, Strategy, StrategyRunner

DT = 1e-3


def runner(*phases, hz=1e6):
    # a very fast exit filter so that the conditions see the force as given
    return StrategyRunner(Strategy(phases=tuple(phases), force_filter_hz=hz), DT)


def drive(r, n, x=(0.0, 0.0, 0.0), f=(0.0, 0.0, 0.0), t0=0.0):
    cmd = None
    for k in range(n):
        cmd = r.step(t0 + k * DT, x, f)
    return cmd


def test_force_above_with_debounce_then_next_phase():
    a = Phase(name="touch", selection=(1, 0, 0), force=(5.0, 0, 0),
              exits=(ExitCondition(kind="force_above", dof=0, value=3.0, for_s=0.01),))
    b = Phase(name="b")
    r = runner(a, b)
    drive(r, 5, f=(4.0, 0, 0))
    assert r.phase_name == "touch"              # 5 ms above: not yet (debounce 10 ms)
    drive(r, 3, f=(1.0, 0, 0), t0=0.005)        # a dip resets the debounce
    drive(r, 9, f=(4.0, 0, 0), t0=0.008)
    assert r.phase_name == "touch"
    drive(r, 3, f=(4.0, 0, 0), t0=0.017)
    assert r.phase_name == "b"
    assert [n for _, n in r.transitions] == ["touch", "b"]


def test_force_below_and_goto_done():
    a = Phase(name="a", exits=(ExitCondition(kind="force_below", dof=2, value=-0.5, goto="done"),))
    r = runner(a)
    cmd = drive(r, 3, f=(0, 0, 0.0))
    assert not cmd.done
    cmd = drive(r, 1, f=(0, 0, -1.0), t0=0.003)
    assert cmd.done and r.transitions[-1][1] == "done"


def test_position_above_relative_to_entry():
    a = Phase(name="search", selection=(1, 0, 0),
              exits=(ExitCondition(kind="position_above", dof=0, value=1e-4, relative=True),))
    r = runner(a, Phase(name="next"))
    drive(r, 2, x=(-3e-4, 0, 0))
    drive(r, 2, x=(-2.5e-4, 0, 0), t0=0.002)     # +50 um: not enough
    assert r.phase_name == "search"
    drive(r, 1, x=(-1.9e-4, 0, 0), t0=0.004)     # +110 um from the entry pose
    assert r.phase_name == "next"


def test_ramps_move_at_the_phase_speed_and_arrived_exit():
    a = Phase(name="approach", target=(0.001, None, 0.01), speed=(0.01, 0.01, 0.1),
              exits=(ExitCondition(kind="arrived", for_s=0.002),))
    r = runner(a, Phase(name="next"))
    cmd = drive(r, 1, x=(0.0, 0.5, 0.0))
    assert cmd.x_d == pytest.approx((1e-5, 0.5, 1e-4)) and cmd.xd_d == pytest.approx((0.01, 0.0, 0.1))
    cmd = drive(r, 99, x=(0.0, 0.5, 0.0), t0=DT)
    assert cmd.x_d == pytest.approx((0.001, 0.5, 0.01))
    assert r.phase_name == "approach"
    drive(r, 4, x=(0.0, 0.5, 0.0), t0=0.1)
    assert r.phase_name == "next"


def test_relative_targets_and_held_dofs():
    a = Phase(name="up", relative=True, target=(2e-4, None, -0.02), speed=(1.0, 1.0, 10.0))
    r = runner(a)
    cmd = drive(r, 2, x=(0.1, 0.2, 0.03))
    assert cmd.x_d == pytest.approx((0.1002, 0.2, 0.01))


def test_accommodation_subtracts_b_times_velocity_on_force_dofs_only():
    a = Phase(name="insert", selection=(1, 1, 0), force=(6.0, 0.0, 0.0), accommodation=(600.0, 300.0, 5.0))
    r = runner(a, hz=1e6)
    drive(r, 1, x=(0.0, 0.0, 0.0))
    cmd = r.step(DT, (1e-5, -1e-6, 1e-3), (0, 0, 0))      # 10 mm/s, -1 mm/s, 1 rad/s
    assert cmd.f_d[0] == pytest.approx(6.0 - 600.0 * 0.01, abs=1e-6)
    assert cmd.f_d[1] == pytest.approx(300.0 * 0.001, abs=1e-6)
    assert cmd.f_d[2] == 0.0                              # theta is position-controlled here


def test_timeout_is_reported_with_the_phase():
    a = Phase(name="touch", timeout_s=0.005, exits=(ExitCondition(kind="force_above", value=1.0),))
    r = runner(a)
    cmd = drive(r, 10)
    assert cmd.timed_out and r.transitions[-1][1] == "timeout:touch"


def test_after_exit_and_sequence():
    r = runner(Phase(name="a", exits=(ExitCondition(kind="after", value=0.003),)),
               Phase(name="b", exits=(ExitCondition(kind="after", value=0.002, goto="done"),)))
    cmd = drive(r, 10)
    assert cmd.done
    assert [n for _, n in r.transitions] == ["a", "b", "done"]


@pytest.mark.parametrize("kwargs, msg", [
    ({"selection": (1, 2, 0)}, "selection"),
    ({"force": (1.0, 2.0)}, "force: needs 3"),
    ({"speed": (0.0, 1.0, 1.0)}, "speed"),
    ({"accommodation": (-1.0, 0.0, 0.0)}, "accommodation"),
    ({"timeout_s": 0.0}, "timeout_s"),
])
def test_bad_phases(kwargs, msg):
    with pytest.raises(ValueError, match=msg):
        Phase(**kwargs)


def test_bad_strategies():
    with pytest.raises(ValueError, match="at least one"):
        Strategy(phases=())
    with pytest.raises(ValueError, match="names no phase"):
        Strategy(phases=(Phase(name="a", exits=(ExitCondition(goto="nowhere"),)),))
    with pytest.raises(ValueError, match="unique"):
        Strategy(phases=(Phase(name="a"), Phase(name="a")))
    with pytest.raises(ValueError, match="kind"):
        ExitCondition(kind="sometimes")
