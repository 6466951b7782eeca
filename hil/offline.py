"""Offline harness: the simulated plant and the hybrid controller in one process, in lockstep.

The same order as the lockstep bus runtime: at each tick k,

    outputs = plant.outputs()                      (state at t_k)
    sensed  = encoder-quantized q, wrist force (+ optional Gaussian noise)
    out     = controller.step(sensed q, sensed ^H F, setpoints at t_k)
    plant.advance(out.tau, 1 / rate)               (zero-order hold to t_k+1)

Time: an experiment starts with a settle phase of ``settle`` s (the t = 0
setpoints held, zero rates); the experiment's clock t is the plant's time
minus ``settle``, so the surface scenario handed to the plant is shifted by
``settle`` (``Experiment.surface`` is written in experiment time).

The experiments: those of the shipped files (hil/experiments/*.yaml: {C}, surface, S,
trajectories); the hand starts at rest just touching at C-Y = the initial setpoint.  ``experiment(name, ...)`` builds fig7 / fig8 / fig9 / fig10.
"""
from __future__ import annotations

from dataclasses import dataclass, field, replace
from typing import Any

import numpy as np

from hybrid_hil.hil.controller import ConstraintFrame, ControllerParams, HybridController, presets
from hybrid_hil.hil.trajectory import TaskTrajectory
from hybrid_hil.logs.metrics import RunArrays, summarize
from hybrid_hil.sim_node.encoders import EncoderParams, quantize
from hybrid_hil.sim_node.plant import ArmPlant, PlantParams
from hybrid_hil.sim_node.surface import SurfaceScenario

STACK_FORCE_NOISE = 0.17
"""Sensed-force noise of the bus stack, N RMS per sample at 1 kHz (the wrist's 1.5-count gauge
noise through the live calibration); the default of the tuning CLIs.  ``run_offline`` keeps 0
(noise-free) unless asked: the stack's figures come from ``hil run``."""


@dataclass(frozen=True)
class Experiment:
    """One of the paper's runs as the harness needs it (times in experiment time, s)."""

    name: str
    duration: float
    trajectory: TaskTrajectory
    surface: SurfaceScenario = field(default_factory=SurfaceScenario)
    settle: float = 0.5
    metric_params: tuple[tuple[str, float], ...] = ()
    kind: str = ""
    """fig7 / fig8 / fig9 / fig10: which summary applies."""
    frame: ConstraintFrame | None = None
    """{C} of the experiment (its file's); None: the controller params' own."""


def experiment(name: str, amplitude: float = 5.0) -> Experiment:
    """fig7 (a force step of ``amplitude`` N), fig8, fig9 (eq 17), fig10, as shipped.

    Built from the shipped experiment files (hil/experiments/*.yaml, the one definition of
    the paper's runs), so the harness and ``hil run`` cannot drift apart.
    """
    from hybrid_hil.hil.experiment import load_experiment
    from hybrid_hil.hil.summary import metric_family
    if name not in ("fig7", "fig8", "fig9", "fig10"):
        raise ValueError(f"experiment: {name!r} is not one of 'fig7', 'fig8', 'fig9', 'fig10'")
    exp = load_experiment(name)
    traj = exp.trajectory
    label = name
    if name == "fig7":
        traj = replace(traj, force=(replace(traj.force[0], after=float(amplitude)),) + tuple(traj.force[1:]))
        exp = replace(exp, trajectory=traj)
        label = f"fig7_{amplitude:g}N"
    kind, params = metric_family(exp)
    return Experiment(label, exp.duration_s, traj, exp.sim.surface, exp.settle_s,
                      tuple(params.items()), kind, exp.frame)


@dataclass
class OfflineRun:
    """Arrays of one offline run, one row per servo tick (t: experiment time, s)."""

    t: np.ndarray
    q: np.ndarray
    x_C: np.ndarray
    """Hand position in {C} from the sensed joints (controller's kinematics), m."""
    f_C: np.ndarray
    """Sensed force in {C} as the controller saw it, N."""
    x_d: np.ndarray
    f_d: np.ndarray
    tau: np.ndarray
    tau_p: np.ndarray
    tau_f: np.ndarray
    contact: np.ndarray
    contact_force: np.ndarray
    surface_x: np.ndarray
    fault: np.ndarray
    saturated: np.ndarray
    experiment: Experiment
    rate_hz: float
    fine_t: np.ndarray | None = None
    """Plant truth wrist force ^H F_x at ``fine_hz`` (when asked for), N."""
    fine_force: np.ndarray | None = None

    def arrays(self) -> RunArrays:
        return RunArrays(t=self.t, force_x=self.f_C[:, 0], force_x_d=self.f_d[:, 0],
                         pos_y=self.x_C[:, 1], pos_y_d=self.x_d[:, 1], contact=self.contact,
                         surface_x=self.surface_x)

    def summary(self) -> dict[str, float]:
        return summarize(self.experiment.kind, self.arrays(), **dict(self.experiment.metric_params))


def preset_params(preset: str, overrides: list[str] | tuple[str, ...] = ()) -> ControllerParams:
    """A shipped preset with ``--set``-style controller overrides (``stages.damping.enabled=false``)."""
    from hybrid_hil.drivers.config import apply_override, build, to_plain
    data = to_plain(presets()[preset])
    for assignment in overrides:
        apply_override(data, assignment)
    return build(ControllerParams, data)


def run_offline(params: ControllerParams | str, exp: Experiment, rate_hz: float | None = None,
                plant_params: PlantParams = PlantParams(), encoder: EncoderParams = EncoderParams(),
                force_noise: float = 0.0, seed: int = 0, fine_hz: float | None = None) -> OfflineRun:
    """Run ``exp`` with the controller ``params`` (or a preset name) at ``rate_hz`` (the preset's when None)."""
    if isinstance(params, str):
        params = presets()[params]
    if exp.frame is not None:
        params = replace(params, frame=exp.frame)
    rate = params.rate_hz if rate_hz is None else float(rate_hz)
    ctrl = HybridController(params, rate_hz=rate)
    settle = exp.settle
    plant = ArmPlant(plant_params, exp.surface.delayed(settle))
    traj = exp.trajectory
    x0, _, f0 = traj.sample(0.0)
    plant.place_touching(x0[1], frame_origin=params.frame.origin)
    rng = np.random.default_rng(seed)
    dt = 1.0 / rate
    n_ticks = int(round((settle + exp.duration) * rate)) + 1
    nsub = 1
    if fine_hz:
        nsub = int(round(fine_hz / rate))
        if nsub < 1 or abs(nsub * rate - fine_hz) > 1e-6:
            raise ValueError(f"fine_hz: must be a whole multiple of the rate {rate:g} Hz, got {fine_hz!r}")
    n = params.n
    shape = (n_ticks, n)
    rec = {k: np.zeros(shape) for k in ("q", "x_C", "f_C", "x_d", "f_d", "tau", "tau_p", "tau_f")}
    t_arr = np.zeros(n_ticks)
    contact = np.zeros(n_ticks, dtype=bool)
    cforce = np.zeros(n_ticks)
    surf_x = np.zeros(n_ticks)
    fault = np.zeros(n_ticks, dtype=np.int64)
    sat = np.zeros(n_ticks, dtype=bool)
    fine_t = np.zeros(n_ticks * nsub) if fine_hz else None
    fine_f = np.zeros(n_ticks * nsub) if fine_hz else None
    out0 = plant.outputs()
    q0 = quantize(out0.q1, out0.q2, encoder)
    ctrl.reset(q0, (out0.wrist_force_Hx, out0.wrist_force_Hy))
    zero_rate = tuple(0.0 for _ in range(n))
    for k in range(n_ticks):
        t = k * dt - settle
        o = plant.outputs()
        q = quantize(o.q1, o.q2, encoder)
        fx, fy = o.wrist_force_Hx, o.wrist_force_Hy
        if force_noise > 0.0:
            fx += force_noise * rng.standard_normal()
            fy += force_noise * rng.standard_normal()
        if t < 0.0:
            x_d, f_d = x0, f0
            xd_d = zero_rate
        else:
            x_d, xd_d, f_d = traj.sample(t)
        out = ctrl.step(q, (fx, fy), x_d, xd_d, f_d)
        t_arr[k] = t
        rec["q"][k] = q
        rec["x_C"][k] = out.x_C
        rec["f_C"][k] = out.f_C
        rec["x_d"][k] = x_d
        rec["f_d"][k] = f_d
        rec["tau"][k] = out.tau
        rec["tau_p"][k] = out.tau_p
        rec["tau_f"][k] = out.tau_f
        contact[k] = o.in_contact
        cforce[k] = o.contact_force
        surf_x[k] = o.surface_x
        fault[k] = out.fault
        sat[k] = out.saturated
        if fine_hz:
            for j in range(nsub):
                oo = plant.outputs() if j else o
                fine_t[k * nsub + j] = t + j * dt / nsub
                fine_f[k * nsub + j] = oo.wrist_force_Hx
                plant.advance(out.tau, dt / nsub)
        else:
            plant.advance(out.tau, dt)
    return OfflineRun(t=t_arr, contact=contact, contact_force=cforce, surface_x=surf_x, fault=fault,
                      saturated=sat, experiment=exp, rate_hz=rate, fine_t=fine_t, fine_force=fine_f, **rec)


ACCEPTANCE_CASES: tuple[tuple[str, float], ...] = (("fig7", 1.0), ("fig7", 5.0), ("fig7", 10.0),
                                                   ("fig8", 0.0), ("fig9", 0.0), ("fig10", 0.0))


def run_all(params: ControllerParams | str, rate_hz: float | None = None, only: Any = None,
            **kw: Any) -> dict[str, dict[str, float]]:
    """Summaries of every acceptance experiment (or those named in ``only``) for one controller and rate."""
    out = {}
    for name, amp in ACCEPTANCE_CASES:
        exp = experiment(name, amp) if name == "fig7" else experiment(name)
        if only and exp.name not in only:
            continue
        out[exp.name] = run_offline(params, exp, rate_hz, **kw).summary()
    return out


def main(argv: list[str] | None = None) -> int:  # pragma: no cover - a tuning aid
    import argparse
    import json
    ap = argparse.ArgumentParser(description="offline plant + controller runs of the paper's experiments")
    ap.add_argument("--preset", default="default")
    ap.add_argument("--rate", type=float)
    ap.add_argument("--noise", type=float, default=STACK_FORCE_NOISE,
                    help="sensed-force noise, N RMS per sample (default: the stack's)")
    args = ap.parse_args(argv)
    res = run_all(args.preset, args.rate, force_noise=args.noise)
    print(json.dumps(res, indent=1))
    return 0


if __name__ == "__main__":  # pragma: no cover
    raise SystemExit(main())
