"""A task-level strategy as a sequence of artificial constraints (Mason 1979; Inoue 1974): Fig 11.

Raibert & Craig (1981): "Using a high-level strategy first developed by Inoue [3] the
hybrid controller ... (augmented to 3 degrees of freedom) was used successfully to
perform a peg in hole insertion."  Each *phase* of the strategy is one elemental
component of the task in Mason's sense: a compliance selection S (eq 13), artificial
constraints (position targets along the position-controlled DOFs of {C}, force setpoints
along the force-controlled ones) and *exit conditions* that recognise the change of
natural constraints that ends it (a force threshold, a position reached, a time).  A
phase that runs past its ``timeout_s`` ends the run in a safe stop, named after it.

Pure: ``StrategyRunner.step(t, x_C, f_C)`` is called once per servo cycle with the
measured pose and wrench in {C}; it returns the phase in force and the setpoints
(x_d, xdot_d, f_d) of eq (12) for this cycle.  No clock, no I/O.

Position targets move at the phase's ``speed`` per DOF (a straight line in {C}, each DOF
arriving on its own); ``target`` entries left out (None) hold the value measured when
the phase began, and ``relative`` targets are offsets from it.  Exit conditions see the
force through a first-order low-pass at ``force_filter_hz`` (the wrist's gauge noise).
"""
from __future__ import annotations

import math
from dataclasses import dataclass, field
from typing import Any, Literal

EXIT_KINDS = ("force_above", "force_below", "position_above", "position_below", "arrived", "after")


@dataclass(frozen=True)
class ExitCondition:
    """One way out of a phase: when it has held for ``for_s``, go to ``goto``."""

    kind: Literal["force_above", "force_below", "position_above", "position_below", "arrived", "after"] = "after"
    dof: int = 0
    """Task DOF of {C} the condition looks at (0 X, 1 Y, 2 theta)."""
    value: float = 0.0
    """Threshold: N or N m (force kinds), m or rad (position kinds), s (``after``)."""
    relative: bool = False
    """Position kinds: the threshold is relative to the pose when the phase began."""
    for_s: float = 0.0
    """The condition must hold this long (debounce), s."""
    goto: str = ""
    """The next phase's name; "" the next in order; "done" ends the task successfully."""

    def __post_init__(self) -> None:
        if self.kind not in EXIT_KINDS:
            raise ValueError(f"kind: {self.kind!r} is not one of {', '.join(EXIT_KINDS)}")
        if isinstance(self.dof, bool) or not isinstance(self.dof, int) or not 0 <= self.dof < 6:
            raise ValueError(f"dof: must be a task DOF index 0..5, got {self.dof!r}")
        for name in ("value", "for_s"):
            if not math.isfinite(getattr(self, name)):
                raise ValueError(f"{name}: must be finite, got {getattr(self, name)!r}")
        if self.for_s < 0.0:
            raise ValueError(f"for_s: must be >= 0, got {self.for_s!r}")


@dataclass(frozen=True)
class Phase:
    """One elemental move: S, its artificial constraints, its exits and its time limit."""

    name: str = "phase"
    selection: tuple[int, ...] = (0, 0, 0)
    """S of eq (13) for this phase (1: force-controlled task DOF)."""
    force: tuple[float, ...] = (0.0, 0.0, 0.0)
    """^C F_d along the force-controlled DOFs, N and N m."""
    target: tuple[float | None, ...] = (None, None, None)
    """Position targets in {C} (None: hold the value at phase entry)."""
    relative: bool = False
    """Targets are offsets from the pose at phase entry."""
    speed: tuple[float, ...] = (0.01, 0.01, 0.05)
    """How fast each position target is approached, m/s and rad/s."""
    accommodation: tuple[float, ...] = (0.0, 0.0, 0.0)
    """B of an accommodation (Whitney 1977): along force-controlled DOFs the setpoint is
    F_d = force - B xdot (measured task velocity), N s/m and N m s/rad; 0: a plain force setpoint.
    The block is fixed, so B damps the peg's motion itself (a drop into the hole, the touch)."""
    controller: dict[str, Any] = field(default_factory=dict)
    """Overrides of the task's controller parameters for this phase (e.g. model.friction)."""
    exits: tuple[ExitCondition, ...] = ()
    timeout_s: float = 5.0
    """Longer than this in the phase: safe stop, recorded with the phase's name."""

    def __post_init__(self) -> None:
        n = len(self.selection)
        if not 1 <= n <= 6 or any(isinstance(s, bool) or s not in (0, 1) for s in self.selection):
            raise ValueError(f"selection: entries must be 0 or 1, 1 to 6 of them, got {list(self.selection)}")
        for name in ("force", "target", "speed", "accommodation"):
            if len(getattr(self, name)) != n:
                raise ValueError(f"{name}: needs {n} values (one per task DOF), got {len(getattr(self, name))}")
        for v in self.force:
            if not math.isfinite(v):
                raise ValueError(f"force: values must be finite, got {self.force!r}")
        for v in self.target:
            if v is not None and not math.isfinite(v):
                raise ValueError(f"target: values must be finite or null, got {self.target!r}")
        if any(not (math.isfinite(v) and v >= 0.0) for v in self.accommodation):
            raise ValueError(f"accommodation: values must be finite and >= 0, got {self.accommodation!r}")
        if any(not (math.isfinite(v) and v > 0.0) for v in self.speed):
            raise ValueError(f"speed: values must be finite and > 0, got {self.speed!r}")
        if not (math.isfinite(self.timeout_s) and self.timeout_s > 0.0):
            raise ValueError(f"timeout_s: must be finite and > 0, got {self.timeout_s!r}")
        for e in self.exits:
            if e.dof >= n:
                raise ValueError(f"exits: dof {e.dof} beyond the {n} task DOFs")


@dataclass(frozen=True)
class Strategy:
    """The phases in order; the first one starts the task."""

    phases: tuple[Phase, ...] = ()
    force_filter_hz: float = 20.0
    """Low-pass of the force seen by the exit conditions, Hz."""

    def __post_init__(self) -> None:
        if not self.phases:
            raise ValueError("phases: needs at least one phase")
        names = [p.name for p in self.phases]
        if len(set(names)) != len(names):
            raise ValueError(f"phases: names must be unique, got {names}")
        if "done" in names:
            raise ValueError("phases: 'done' is reserved (the end of the task)")
        n = len(self.phases[0].selection)
        for p in self.phases:
            if len(p.selection) != n:
                raise ValueError(f"phases: {p.name}: every phase needs {n} task DOFs")
            for e in p.exits:
                if e.goto and e.goto != "done" and e.goto not in names:
                    raise ValueError(f"phases: {p.name}: exit goto {e.goto!r} names no phase")
        if not (math.isfinite(self.force_filter_hz) and self.force_filter_hz > 0.0):
            raise ValueError(f"force_filter_hz: must be finite and > 0, got {self.force_filter_hz!r}")

    @property
    def n(self) -> int:
        return len(self.phases[0].selection)

    def index(self, name: str) -> int:
        for i, p in enumerate(self.phases):
            if p.name == name:
                return i
        raise KeyError(name)


class Command:
    """One cycle's output of the runner (plain attributes, reused)."""

    __slots__ = ("phase", "changed", "x_d", "xd_d", "f_d", "done", "timed_out")

    def __init__(self) -> None:
        self.phase = 0
        self.changed = False
        self.x_d: tuple[float, ...] = ()
        self.xd_d: tuple[float, ...] = ()
        self.f_d: tuple[float, ...] = ()
        self.done = False
        self.timed_out = False


class StrategyRunner:
    """Steps a Strategy: phase bookkeeping, setpoint ramps, exit conditions (pure)."""

    def __init__(self, strategy: Strategy, dt: float) -> None:
        if not (math.isfinite(dt) and dt > 0.0):
            raise ValueError(f"dt: must be finite and > 0, got {dt!r}")
        self.strategy = strategy
        self.dt = dt
        self._alpha = 1.0 - math.exp(-2.0 * math.pi * strategy.force_filter_hz * dt)
        self.cmd = Command()
        self.phase = -1
        self.entered_at = 0.0
        self.transitions: list[tuple[float, str]] = []
        """(time, phase name) of every phase entry; ``done`` or ``timeout:<name>`` last."""
        self._f = [0.0] * strategy.n
        self._v = [0.0] * strategy.n
        self._xprev: list[float] | None = None
        self._held = []
        self._x_entry: list[float] = []
        self._x_ref: list[float] = []
        self._goal: list[float] = []

    @property
    def phase_name(self) -> str:
        return self.strategy.phases[self.phase].name if self.phase >= 0 else ""

    def _enter(self, i: int, t: float, x_c) -> None:
        p = self.strategy.phases[i]
        self.phase = i
        self.entered_at = t
        self._x_entry = [float(v) for v in x_c]
        self._x_ref = list(self._x_entry)
        self._goal = [(e if tg is None else (e + tg if p.relative else tg))
                      for e, tg in zip(self._x_entry, p.target)]
        self._held = [0.0] * len(p.exits)
        self.transitions.append((t, p.name))

    def step(self, t: float, x_c, f_c) -> Command:
        """Setpoints for this cycle from the measured ^C X and ^C F (see the module docstring)."""
        cmd = self.cmd
        cmd.changed = False
        a = self._alpha
        f = self._f
        vel = self._v
        if self.phase < 0:
            self._f = f = [float(v) for v in f_c]
            self._xprev = [float(v) for v in x_c]
            self._enter(0, t, x_c)
            cmd.changed = True
        else:
            xp = self._xprev
            inv = 1.0 / self.dt
            for i, v in enumerate(f_c):
                f[i] += a * (v - f[i])
                vel[i] += a * ((x_c[i] - xp[i]) * inv - vel[i])
                xp[i] = x_c[i]
        if cmd.done or cmd.timed_out:
            return cmd
        strat = self.strategy
        p = strat.phases[self.phase]
        # exits, checked against this cycle's measurement
        nxt = None
        for k, e in enumerate(p.exits):
            if e.kind == "after":
                ok = t - self.entered_at >= e.value
            elif e.kind in ("force_above", "force_below"):
                ok = f[e.dof] > e.value if e.kind == "force_above" else f[e.dof] < e.value
            elif e.kind == "arrived":
                ok = all(abs(r - g) < 1e-12 for r, g, s in zip(self._x_ref, self._goal, p.selection) if not s)
            else:
                ref = self._x_entry[e.dof] if e.relative else 0.0
                x = x_c[e.dof] - ref
                ok = x > e.value if e.kind == "position_above" else x < e.value
            self._held[k] = self._held[k] + self.dt if ok else 0.0
            if ok and self._held[k] >= e.for_s - 1e-12:
                nxt = e.goto or (strat.phases[self.phase + 1].name if self.phase + 1 < len(strat.phases) else "done")
                break
        if nxt is not None:
            if nxt == "done":
                cmd.done = True
                self.transitions.append((t, "done"))
            else:
                self._enter(strat.index(nxt), t, x_c)
                cmd.changed = True
                p = strat.phases[self.phase]
        elif t - self.entered_at > p.timeout_s:
            cmd.timed_out = True
            self.transitions.append((t, f"timeout:{p.name}"))
        # ramps of the position targets
        ref, goal, dt = self._x_ref, self._goal, self.dt
        rate = [0.0] * len(ref)
        for i, (r, g, v) in enumerate(zip(ref, goal, p.speed)):
            d = g - r
            step = v * dt
            if abs(d) <= step:
                ref[i] = g
            else:
                ref[i] = r + (step if d > 0.0 else -step)
                rate[i] = v if d > 0.0 else -v
        cmd.phase = self.phase
        cmd.x_d = tuple(ref)
        cmd.xd_d = tuple(rate)
        acc = p.accommodation
        cmd.f_d = tuple(fd - b * v if s else fd for fd, b, v, s in zip(p.force, acc, vel, p.selection))
        return cmd

    @property
    def velocity(self) -> tuple[float, ...]:
        """The low-passed task velocity the accommodation uses, m/s and rad/s."""
        return tuple(self._v)
