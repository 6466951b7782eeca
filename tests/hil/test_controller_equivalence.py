"""The fast controller against a slow reference, side by side, bit for bit.

``HybridController.step`` runs the 2-DOF arm through ``_step2`` (straight-line scalars) and any
other N through ``_step_n`` (lists and loops); the stages' hot hooks are written for speed too
(docs/controller.md, "Cost of a step").  Neither may change a single output bit.  The reference
here is the controller as it was before that work (tests/hil/reference_controller.py: the general
step, its linear algebra and the stages' hooks verbatim), run over the same synthetic input
sequence: a moving trajectory, force steps, a ringing noisy force, a saturating force demand, a
NaN input and a singular pose (both latch a fault, then a reset).  Every field of every output,
the latched fault and the signed zeros included, must match (float.hex).
"""
from __future__ import annotations

import math
import random

import pytest
from hypothesis import given, settings, strategies as st

from hybrid_hil.drivers.arm import inverse_kinematics
from hybrid_hil.drivers.config import apply_override, build, to_plain
from hybrid_hil.hil.control import ControllerParams, HybridController, PlanarArm, presets
from hybrid_hil.hil.control import configuration
from tests.hil.reference_controller import ReferenceController, reference_kinds
from tests.hil.reference_stages import reference_stage_kinds

# -- the reference: the stages' hooks as they were written first ------------------------------

REFERENCE_STAGES = {**reference_kinds(), **reference_stage_kinds()}
"""kind -> a stage class whose state and hooks are the original (list-comprehension) code."""


def reference_controller(params: ControllerParams, rate: float, kinematics=None) -> HybridController:
    """The original general step with the original stages."""
    saved = dict(configuration.STAGE_KINDS)
    try:
        configuration.STAGE_KINDS.update(REFERENCE_STAGES)
        ctl = ReferenceController(params, rate_hz=rate, kinematics=kinematics)
    finally:
        configuration.STAGE_KINDS.clear()
        configuration.STAGE_KINDS.update(saved)
    ctl._step = ctl._step_n
    return ctl


# -- input sequences ----------------------------------------------------------------------------

ORIGIN = (0.0, -0.30)


def sequence_2dof(rate: float, steps: int, seed: int = 1, origin=ORIGIN) -> list[tuple]:
    """("step", q, wrench_H, x_d, xd_d, f_d) and ("reset", q, wrench_H) events, deterministic."""
    rng = random.Random(seed)
    dt = 1.0 / rate
    out = []
    k_nan, k_sing = steps // 3, (2 * steps) // 3
    for k in range(steps):
        t = k * dt
        w = 2.0 * math.pi * 0.7
        cy, vy = 0.3 + 0.01 * math.sin(w * t), 0.01 * w * math.cos(w * t)
        f_d = 2.0 if k < steps // 6 else (8.0 if k < steps // 2 else 5.0)
        if steps // 2 <= k < steps // 2 + 25:
            f_d = 2.0e4                                  # the actuators clip (tau_limit)
        cx = 0.7 + 2e-4 * math.sin(2.0 * math.pi * 3.0 * t) + rng.gauss(0.0, 1e-6)
        q = inverse_kinematics(origin[0] + cx, origin[1] + cy - 2e-4 + rng.gauss(0.0, 1e-6), 0.153)
        fc = 0.9 * min(f_d, 12.0) + 0.6 * math.sin(2.0 * math.pi * 310.0 * t) + rng.gauss(0.0, 0.2)
        fy = rng.gauss(0.0, 0.1)
        c, s = math.cos(q[0]), math.sin(q[0])
        wrench = (c * fc + s * fy, -s * fc + c * fy)      # ^H F = R(q1)^T ^B F
        x_d, xd_d = (0.0, cy), (0.0, vy)
        if k == k_nan:
            q = (float("nan"), q[1])
        if k == k_sing:
            q = (q[0], 0.0)                               # q2 = 0: det J = -q2 = 0
        out.append(("step", q, wrench, x_d, xd_d, (f_d, 0.0)))
        if k in (k_nan, k_sing):
            out.append(("reset", inverse_kinematics(origin[0] + cx, origin[1] + cy, 0.153), wrench))
    return out


def sequence_3dof(task, rate: float, steps: int, seed: int = 2) -> list[tuple]:
    """Fig 11's arm near the hole's mouth: the peg sliding, a force and a moment."""
    from hybrid_hil.drivers.arm3 import inverse_kinematics as ik3
    rng = random.Random(seed)
    o = task.frame.origin
    out = []
    for k in range(steps):
        t = k / rate
        cx, cy, th = -0.002 + 0.001 * math.sin(5.0 * t), 0.002 * math.sin(3.0 * t), 0.02 * math.cos(4.0 * t)
        q = ik3(o[0] + cx, o[1] + cy, o[2] + th + rng.gauss(0.0, 1e-6), task.model_geometry)
        wrench = (5.0 + rng.gauss(0.0, 0.3), rng.gauss(0.0, 0.3), rng.gauss(0.0, 0.01))
        f_d = (5.0 if k < steps // 2 else 9.0, 0.0, 0.0)
        out.append(("step", q, wrench, (0.0, 0.001, 0.0), (0.0, 0.002 * 3.0 * math.cos(3.0 * t), 0.0), f_d))
    return out


# -- the comparison -----------------------------------------------------------------------------

def bits(out) -> tuple:
    """Every float of a ControlOutput as float.hex (so -0.0 != 0.0 and NaN == NaN)."""
    def one(v):
        if isinstance(v, tuple):
            return tuple(one(x) for x in v)
        return float(v).hex() if isinstance(v, float) else v
    return tuple(one(v) for v in out)


def run_side_by_side(new: HybridController, ref: HybridController, events: list[tuple], watch=None) -> dict:
    """Both controllers over ``events``; asserts every output equal; returns what the run exercised
    (``watch(new)``, if given, is called after every step)."""
    seen = {"saturated": 0, "faults": set(), "steps": 0}
    q0, w0 = events[0][1], events[0][2]
    new.reset(q0, w0)
    ref.reset(q0, w0)
    for i, ev in enumerate(events):
        if ev[0] == "reset":
            new.reset(ev[1], ev[2])
            ref.reset(ev[1], ev[2])
            continue
        a, b = new.step(*ev[1:]), ref.step(*ev[1:])
        assert bits(a) == bits(b), f"event {i}: {a} != {b}"
        if watch is not None:
            watch(new)
        assert new.fault == ref.fault
        seen["steps"] += 1
        seen["saturated"] += a.saturated
        if a.fault:
            seen["faults"].add(a.fault)
    return seen


def with_overrides(params: ControllerParams, *assignments: str) -> ControllerParams:
    data = to_plain(params)
    for a in assignments:
        apply_override(data, a)
    return build(ControllerParams, data)


EVERY_STAGE = {
    "prefilter": {"cutoff_hz": 8.0},
    "force_filter": {"cutoff_hz": 45.0},
    "velocity_filter": {"cutoff_hz": 40.0},
    "governor": {"band_hz": 50.0, "level": 0.05, "min_scale": 0.33, "recover_s": 0.05, "reference_gate": 0.5,
                 "gate_hold_s": 0.02},
    "hold": {"kp": [1.0, 1.0], "ki": [40.0, 40.0], "cutoff_hz": 15.0, "error_band": 3.0, "velocity_band": 0.5,
             "release_s": 0.02},
    "damping": {"gain": [3000.0, 0.0], "crossover_hz": 10.0},
    "washout": {"gain": [300.0, 0.0], "washout_hz": 2.0},
    "washout_pos": {"kind": "washout", "signal": "position", "order": 2, "gain": [-2000.0, 0.0], "washout_hz": 4.0},
    "inertia_ff": {},
    "friction_ff": {"band": [0.01, 0.005], "breakaway": 0.5},
    "anti_windup": {"integral_limit": [2.0, 5.0], "position_integral_limit": [2.0, 5.0]},
}
"""Every stage kind but the observer and gain_set, each acting on the sequence."""


def _every(extra=None, drop=()) -> ControllerParams:
    stages = {k: v for k, v in EVERY_STAGE.items() if k not in drop}
    stages.update(extra or {})
    p = presets()["default"]
    return ControllerParams(rate_hz=1000.0, position=p.position, force=p.force, stages=stages)


CASES_2DOF = {
    "paper": lambda: presets()["paper"],
    "default": lambda: presets()["default"],
    "every-stage": lambda: _every(),
    "observer": lambda: _every({"observer": {"weight_input": 10.0}}, drop=("force_filter", "hold", "damping")),
    "observer-no-decouple": lambda: _every({"observer": {"decouple": False}}, drop=("damping",)),
    "gain-set": lambda: _every({"gain_set": {"position": {"kp": [4400.0, 4400.0], "ki": [200.0, 200.0],
                                                          "kd": [170.0, 170.0]},
                                             "force": {"kp": [0.0, 0.0], "ki": [50.0, 50.0],
                                                       "tau_max": [0.004, 0.1]}}}),
    "no-anti-windup": lambda: _every(drop=("anti_windup",)),
}


@pytest.mark.parametrize("rate", [1000.0, 250.0, 120.0])
@pytest.mark.parametrize("case", list(CASES_2DOF))
def test_2dof_step_matches_the_reference_bit_for_bit(case, rate):
    params = CASES_2DOF[case]()
    new, ref = HybridController(params, rate_hz=rate), reference_controller(params, rate)
    assert new._step == new._step2
    seen = run_side_by_side(new, ref, sequence_2dof(rate, 400))
    # the sequence reached what it is there for
    assert seen["faults"] == {1, 2}
    assert seen["saturated"] > 0


@pytest.mark.parametrize("selection", [(0, 0), (1, 1), (0, 1)])
def test_2dof_other_selections_match_the_reference(selection):
    base = _every()
    # the default preset's stages too: with two force DOFs (or none) the adaptive stages run their
    # general loops (stages_adaptive.py), not the one-force-DOF hooks
    for stages in ({}, base.stages, presets()["default"].stages):
        p = ControllerParams(rate_hz=1000.0, selection=selection, position=base.position, force=base.force,
                             stages=stages)
        seen = run_side_by_side(HybridController(p), reference_controller(p, 1000.0), sequence_2dof(1000.0, 300))
        assert 2 in seen["faults"]


def test_2dof_rotated_frame_and_other_kinematics_match_the_reference():
    from hybrid_hil.hil.control import ConstraintFrame

    class Kin(PlanarArm):
        """Not the PlanarArm itself: _step2 asks the protocol's methods."""

    base = _every()
    for frame in (ConstraintFrame(origin=ORIGIN, angle=0.3), ConstraintFrame(origin=ORIGIN, angle=-1.2)):
        p = ControllerParams(rate_hz=1000.0, frame=frame, position=base.position, force=base.force,
                             stages=base.stages, cond_max=1e4)
        for kin in (None, Kin()):
            new = HybridController(p, kinematics=kin)
            ref = reference_controller(p, 1000.0, kin)
            seen = run_side_by_side(new, ref, sequence_2dof(1000.0, 400))
            assert 2 in seen["faults"]


def test_every_stage_kind_of_stages_py_has_a_reference():
    from hybrid_hil.hil.control import stages
    kinds = {k for k, cls in configuration.STAGE_KINDS.items() if cls.__module__ == stages.__name__}
    assert kinds and kinds <= set(REFERENCE_STAGES)


def test_the_adaptive_and_motion_stages_have_references_and_act_in_the_sequence():
    """The default preset's stiffness, motion_gains and damping_adaptive stages run against their
    verbatim copies (tests/hil/reference_stages.py), and the sequence drives each of them: the
    estimate leaves its prior and schedules Kfp, the motion weight rises and the damping is scaled."""
    from hybrid_hil.hil.control import stages_adaptive, stages_motion
    for mod in (stages_adaptive, stages_motion):
        kinds = {k for k, cls in configuration.STAGE_KINDS.items() if cls.__module__ == mod.__name__}
        assert kinds and kinds <= set(REFERENCE_STAGES)
    # a softer model surface: the sequence's force / position ratio is then above the prior, which
    # schedules Kfp down (the motion scale's stiffness exponent acts too)
    p = with_overrides(presets()["default"], "stages.stiffness.min_motion=1e-7", "model.surface_stiffness=1e5")
    for params in (presets()["default"], p):
        new, ref = HybridController(params, rate_hz=1000.0), reference_controller(params, 1000.0)
        assert {type(st).__module__ for st in ref.stages.values()} >= {"tests.hil.reference_stages"}
        seen = {"moving": 0, "excited": 0, "scaled": 0}

        def watch(ctl):
            seen["moving"] += ctl.stages["motion_gains"].weight > 0.0
            seen["excited"] += any(ctl.stages["stiffness"].excited)
            seen["scaled"] += ctl.stages["stiffness"].scale < 1.0

        run_side_by_side(new, ref, sequence_2dof(1000.0, 1200), watch)
        assert seen["moving"] > 0
    assert seen["excited"] > 0 and seen["scaled"] > 0


def test_an_ablated_stage_changes_the_output():
    """The comparison can fail: one stage fewer on one side gives other numbers."""
    p = presets()["default"]
    new = HybridController(with_overrides(p, "stages.damping.enabled=false"))
    ref = reference_controller(p, 1000.0)
    with pytest.raises(AssertionError):
        run_side_by_side(new, ref, sequence_2dof(1000.0, 200))


def test_3dof_fig11_controllers_match_the_reference():
    from hybrid_hil.drivers.arm3 import Arm3Kinematics
    from hybrid_hil.hil.fig11 import load_task
    task = load_task("fig11")
    selections = sorted({tuple(ph.selection) for ph in task.strategy.phases})
    assert len(selections) >= 2
    for sel in selections:
        p = task.controller_params(sel)
        kin = Arm3Kinematics(task.model_geometry)
        new = HybridController(p, kinematics=kin)
        assert new._step == new._step_n
        seen = run_side_by_side(new, reference_controller(p, p.rate_hz, kin), sequence_3dof(task, p.rate_hz, 300))
        assert seen["steps"] == 300 and not seen["faults"]


EVERY_STAGE_3DOF = {
    "prefilter": {"cutoff_hz": 8.0},
    "force_filter": {"cutoff_hz": 45.0},
    "velocity_filter": {"cutoff_hz": 40.0},
    "governor": {"band_hz": 50.0, "level": 0.05, "recover_s": 0.05, "gate_hold_s": 0.02},
    "hold": {"kp": [1.0, 1.0, 1.0], "ki": [40.0, 40.0, 40.0], "error_band": 3.0, "velocity_band": 0.5},
    "damping": {"gain": [3000.0, 3000.0, 10.0]},
    "washout": {"gain": [300.0, 300.0, 1.0]},
    "washout_pos": {"kind": "washout", "signal": "position", "order": 2, "gain": [-2000.0, -2000.0, -5.0]},
    "inertia_ff": {},
    "friction_ff": {"band": [0.01, 0.005, 0.01], "breakaway": 0.5},
    "anti_windup": {"integral_limit": [2.0, 5.0, 0.5], "position_integral_limit": [2.0, 5.0, 0.5]},
}
"""Every stage kind of stages.py on the 3-DOF arm (the general-N code of each)."""


@pytest.mark.parametrize("rate", [1000.0, 120.0])
def test_3dof_every_stage_matches_the_reference(rate):
    from hybrid_hil.drivers.arm3 import Arm3Kinematics
    from hybrid_hil.hil.fig11 import load_task
    task = load_task("fig11")
    data = to_plain(task.controller_params((1, 1, 0)))
    data["stages"] = EVERY_STAGE_3DOF
    p = build(ControllerParams, data)
    kin = Arm3Kinematics(task.model_geometry)
    new = HybridController(p, rate_hz=rate, kinematics=kin)
    assert len(new.stages) == len(EVERY_STAGE_3DOF)
    seen = run_side_by_side(new, reference_controller(p, rate, kin), sequence_3dof(task, rate, 300))
    assert seen["steps"] == 300


# -- the Cycle record: what a stage that names its reads gets, and one that does not -------------

class _Probe:
    """A stage kind that records the x_c it sees at task_force (registered for one test)."""

    @staticmethod
    def make(reads):
        from hybrid_hil.hil.control.stages import Stage

        class Probe(Stage):
            seen = []

            def task_force(self, c):
                Probe.seen.append(c.x_c)

        Probe.reads = reads
        return Probe


@pytest.mark.parametrize("reads, filled", [(None, True), (("x_c",), True), (("f",), False)])
def test_the_record_skips_only_fields_no_stage_reads(monkeypatch, reads, filled):
    probe = _Probe.make(reads)
    monkeypatch.setitem(configuration.STAGE_KINDS, "probe", probe)
    # shipped stages only, each naming its reads, none of them x_c (the position washout reads it)
    params = _every({"probe": {"kind": "probe"}}, drop=("washout_pos",))
    ctl = HybridController(params)
    events = sequence_2dof(1000.0, 20)
    ctl.reset(events[0][1], events[0][2])
    out = ctl.step(*events[0][1:])
    # an old-style stage (reads None) or one that names x_c sees this cycle's ^C X; one that does
    # not name it sees None (a loud TypeError on use, never a stale value)
    assert probe.seen == [list(out.x_C) if filled else None]


# -- the pieces the fast hooks are made of ----------------------------------------------------------

def test_clip_is_max_min_bit_for_bit():
    from hybrid_hil.hil.control.linalg import clip
    values = (0.0, -0.0, 1e-300, -1e-300, 0.5, -0.5, 1.0, -1.0, 2.0, -2.0, math.inf, -math.inf, math.nan)
    for b in (0.0, -0.0, 1.0, 1e-300, math.inf, math.nan):
        for x in values:
            want = max(-b, min(b, x))
            assert float(clip(x, b)).hex() == float(want).hex(), (x, b)


@pytest.mark.parametrize("n", [1, 2, 3])
def test_a_biquad_bank_is_n_biquads(n):
    from hybrid_hil.hil.control.stages import Biquad, Biquads
    rng = random.Random(n)
    bank, single = Biquads(1000.0, 45.0, n), [Biquad(1000.0, 45.0) for _ in range(n)]
    start = [rng.gauss(0.0, 1.0) for _ in range(n)]
    bank.seed(start)
    for flt, x in zip(single, start):
        flt.seed(x)
    for _ in range(200):
        xs = [rng.gauss(0.0, 1.0) for _ in range(n)]
        assert [y.hex() for y in bank.step(xs)] == [flt(x).hex() for flt, x in zip(single, xs)]


_small = st.one_of(st.sampled_from([0.0, -0.0, 1.0, -1.0]), st.floats(-50.0, 50.0, allow_nan=False))


@settings(max_examples=150, deadline=None)
@given(q1=st.floats(-3.0, 3.0), q2=st.one_of(st.just(0.0), st.floats(0.05, 1.2)), w=st.tuples(_small, _small),
       x_d=st.tuples(_small, _small), xd_d=st.tuples(_small, _small), f_d=st.tuples(_small, _small),
       sel=st.sampled_from([(1, 0), (0, 1), (0, 0), (1, 1)]), angle=st.sampled_from([0.0, -0.0, 0.4]),
       dq=st.tuples(st.floats(-1e-3, 1e-3), st.floats(-1e-3, 1e-3)))
def test_2dof_law_matches_the_general_path_on_random_inputs(q1, q2, w, x_d, xd_d, f_d, sel, angle, dq):
    """Two steps of the law alone (both integrators and the velocity in play), signed zeros included."""
    from hybrid_hil.hil.control import ConstraintFrame, ForceGains, PositionGains
    p = ControllerParams(rate_hz=1000.0, selection=sel, frame=ConstraintFrame(origin=ORIGIN, angle=angle),
                         position=PositionGains(kp=(460.0, 1650.0), ki=(1.3, 1200.0), kd=(30.0, 250.0)),
                         force=ForceGains(kp=(0.4, 0.3), ki=(240.0, 220.0), tau_max=(0.004, 0.1)),
                         tau_limit=(100.0, 200.0))
    new, ref = HybridController(p), reference_controller(p, 1000.0)
    q = (q1, q2)
    events = [("step", q, w, x_d, xd_d, f_d), ("step", (q1 + dq[0], q2 + dq[1]), w, x_d, xd_d, f_d)]
    run_side_by_side(new, ref, events)


@pytest.mark.parametrize("n", [1, 2, 3, 4, 6])
def test_linear_algebra_matches_the_original(n):
    """invert, matvec, tmatvec, frobenius2 against ec224a8's, bit for bit (pivot swaps, zeros, singular)."""
    from hybrid_hil.hil.control import linalg
    from tests.hil import reference_controller as old
    rng = random.Random(n)
    pick = (0.0, -0.0, 1.0, -1.0, 2.5)
    for trial in range(300):
        a = [[rng.choice(pick) if rng.random() < 0.3 else rng.gauss(0.0, 1.0) for _ in range(n)] for _ in range(n)]
        if trial % 50 == 0 and n > 1:
            a[1] = list(a[0])                               # singular
        x = [rng.choice(pick) if rng.random() < 0.3 else rng.gauss(0.0, 1.0) for _ in range(n)]
        new_inv, old_inv = linalg.invert([list(r) for r in a]), old.invert([list(r) for r in a])
        assert (new_inv is None) == (old_inv is None)
        if new_inv is not None:
            assert [[v.hex() for v in r] for r in new_inv] == [[v.hex() for v in r] for r in old_inv]
        assert [v.hex() for v in linalg.matvec(a, x)] == [v.hex() for v in old.matvec(a, x)]
        assert [v.hex() for v in linalg.tmatvec(a, x)] == [v.hex() for v in old.tmatvec(a, x)]
        assert float(linalg.frobenius2(a)).hex() == float(old.frobenius2(a)).hex()
