"""Artificial constraints: the desired position or force along one task DOF of {C}.

Raibert & Craig (1981) specify every experiment by an artificial constraint per
degree of freedom of the constraint frame {C}: a position trajectory
^C X_d(t) along a position-controlled DOF, a force trajectory ^C F_d(t) along a
force-controlled one.  This module holds the shapes those constraints take,
as frozen config dataclasses with a tagged ``kind`` (the YAML loader in
hil/config.py picks the class by that key), and their pure functions of time:

- ``value(t)``: the setpoint at time t;
- ``rate(t)``: its time derivative, the velocity feed-forward ^C Xdot_d of
  eq (12b) (right-sided at a discontinuity; 0 across a step, whose jump is not
  a rate).

Time is the experiment's clock, absolute: a step ``at`` 1.0 s switches at
t = 1.0 s, and a sinusoid is ``a + b cos(w t + phi)`` in that same t (eq 17b:
a = 0.30, b = -0.30, w = 0.75 pi, phi = 0).  A ``Sequence`` hands over from one
segment to the next at each segment's ``start``; each segment is evaluated in
the same absolute t (so a sequence of a constant then a ramp is written with
the ramp's own t0/t1).  Before the first segment's start the first segment
applies.

Shapes:

- Constant(value)
- Step(before, after, at): ``before`` for t < at, ``after`` from at on (eq 17a: 10 + 10 U(t - 1.0))
- Ramp(start_value, end_value, t0, t1): holds start_value before t0, moves
  linearly to end_value at t1, holds it after (Fig 10: 2 -> 12 N over 0.5-2.5 s)
- Sinusoid(offset, amplitude, omega, phase): offset + amplitude cos(omega t + phase)
- Sequence(segments): Segment(start, shape) with shape one of the above
"""
from __future__ import annotations

import math
from dataclasses import dataclass, field
from typing import Annotated, Any, Literal, Mapping

from hybrid_hil.drivers.config import FINITE, NON_NEGATIVE, check_fields


def _check_kind(obj: Any, expected: str) -> None:
    if obj.kind != expected:
        raise ValueError(f"kind: must be {expected!r} for {type(obj).__name__}, got {obj.kind!r}")


@dataclass(frozen=True)
class Constant:
    """A constant setpoint."""

    kind: Literal["constant"] = "constant"
    value: Annotated[float, FINITE] = 0.0

    def __post_init__(self) -> None:
        _check_kind(self, "constant")
        check_fields(self)

    def value_at(self, t: float) -> float:
        return float(self.value)

    def rate(self, t: float) -> float:
        return 0.0


@dataclass(frozen=True)
class Step:
    """``before`` for t < at, ``after`` for t >= at (eq 17a's U(t - at))."""

    kind: Literal["step"] = "step"
    before: Annotated[float, FINITE] = 0.0
    after: Annotated[float, FINITE] = 0.0
    at: Annotated[float, FINITE] = 0.0
    """Switch time, s."""

    def __post_init__(self) -> None:
        _check_kind(self, "step")
        check_fields(self)

    def value_at(self, t: float) -> float:
        return float(self.after if t >= self.at else self.before)

    def rate(self, t: float) -> float:
        return 0.0


@dataclass(frozen=True)
class Ramp:
    """Linear from start_value at t0 to end_value at t1; held outside [t0, t1]."""

    kind: Literal["ramp"] = "ramp"
    start_value: Annotated[float, FINITE] = 0.0
    end_value: Annotated[float, FINITE] = 0.0
    t0: Annotated[float, FINITE] = 0.0
    """Ramp start, s."""
    t1: Annotated[float, FINITE] = 1.0
    """Ramp end, s (> t0)."""

    def __post_init__(self) -> None:
        _check_kind(self, "ramp")
        check_fields(self)
        if not self.t1 > self.t0:
            raise ValueError(f"t1: must be > t0 ({self.t0}), got {self.t1!r}")

    def value_at(self, t: float) -> float:
        if t <= self.t0:
            return float(self.start_value)
        if t >= self.t1:
            return float(self.end_value)
        return self.start_value + (self.end_value - self.start_value) * (t - self.t0) / (self.t1 - self.t0)

    def rate(self, t: float) -> float:
        if self.t0 <= t < self.t1:
            return (self.end_value - self.start_value) / (self.t1 - self.t0)
        return 0.0


@dataclass(frozen=True)
class Sinusoid:
    """offset + amplitude cos(omega t + phase), the general form of eq (17b)."""

    kind: Literal["sinusoid"] = "sinusoid"
    offset: Annotated[float, FINITE] = 0.0
    amplitude: Annotated[float, FINITE] = 0.0
    omega: Annotated[float, NON_NEGATIVE] = 0.0
    """Angular frequency, rad/s (>= 0)."""
    phase: Annotated[float, FINITE] = 0.0
    """rad."""

    def __post_init__(self) -> None:
        _check_kind(self, "sinusoid")
        check_fields(self)

    def value_at(self, t: float) -> float:
        return self.offset + self.amplitude * math.cos(self.omega * t + self.phase)

    def rate(self, t: float) -> float:
        return -self.amplitude * self.omega * math.sin(self.omega * t + self.phase)


Shape = Constant | Step | Ramp | Sinusoid


@dataclass(frozen=True)
class Segment:
    """One piece of a Sequence: ``shape`` takes over at ``start``."""

    start: Annotated[float, FINITE] = 0.0
    """s, absolute."""
    shape: Shape = field(default_factory=Constant)

    def __post_init__(self) -> None:
        check_fields(self)
        if not isinstance(self.shape, (Constant, Step, Ramp, Sinusoid)):
            raise ValueError(f"shape: must be a constant, step, ramp or sinusoid, got {type(self.shape).__name__}")


@dataclass(frozen=True)
class Sequence:
    """Segments in order of start time; each applies from its start to the next one's."""

    kind: Literal["sequence"] = "sequence"
    segments: tuple[Segment, ...] = field(default_factory=lambda: (Segment(),))

    def __post_init__(self) -> None:
        _check_kind(self, "sequence")
        if not isinstance(self.segments, tuple) or not self.segments:
            raise ValueError("segments: must be a non-empty tuple of Segment")
        if not all(isinstance(s, Segment) for s in self.segments):
            raise ValueError("segments: every entry must be a Segment")
        starts = [s.start for s in self.segments]
        if any(b <= a for a, b in zip(starts, starts[1:])):
            raise ValueError(f"segments: start times must increase strictly, got {starts}")

    def _active(self, t: float) -> Shape:
        segs = self.segments
        active = segs[0].shape
        for s in segs[1:]:
            if t >= s.start:
                active = s.shape
            else:
                break
        return active

    def value_at(self, t: float) -> float:
        return self._active(t).value_at(t)

    def rate(self, t: float) -> float:
        return self._active(t).rate(t)


Trajectory = Constant | Step | Ramp | Sinusoid | Sequence
"""The artificial constraint of one task DOF (a tagged union on ``kind``)."""

_KINDS: dict[str, type] = {"constant": Constant, "step": Step, "ramp": Ramp,
                           "sinusoid": Sinusoid, "sequence": Sequence}


def value(traj: Trajectory, t: float) -> float:
    """The setpoint of ``traj`` at time t."""
    return traj.value_at(t)


def rate(traj: Trajectory, t: float) -> float:
    """d value / dt at time t (right-sided; steps contribute no rate)."""
    return traj.rate(t)


def from_mapping(data: Mapping[str, Any]) -> Trajectory:
    """Build a trajectory from a plain mapping with a ``kind`` key (the YAML form)."""
    if not isinstance(data, Mapping):
        raise ValueError(f"trajectory: expected a mapping, got {type(data).__name__}")
    kind = data.get("kind")
    if kind not in _KINDS:
        raise ValueError(f"kind: {kind!r} is not one of {', '.join(map(repr, _KINDS))}")
    fields = {k: v for k, v in data.items()}
    if kind == "sequence":
        segs = []
        for i, seg in enumerate(fields.get("segments", ())):
            if not isinstance(seg, Mapping) or "shape" not in seg:
                raise ValueError(f"segments[{i}]: expected a mapping with start and shape")
            shape = from_mapping(seg["shape"])
            if isinstance(shape, Sequence):
                raise ValueError(f"segments[{i}].shape: a sequence cannot nest a sequence")
            segs.append(Segment(start=float(seg.get("start", 0.0)), shape=shape))
        fields["segments"] = tuple(segs)
    try:
        return _KINDS[kind](**fields)
    except TypeError as exc:
        raise ValueError(f"{kind}: {exc}") from None


@dataclass(frozen=True)
class TaskTrajectory:
    """The artificial constraints of all N task DOFs: one position and one force trajectory each.

    Along a position-controlled DOF (s_j = 0) only ``position[j]`` is used; along
    a force-controlled one (s_j = 1) only ``force[j]``.
    """

    position: tuple[Trajectory, ...] = field(default_factory=lambda: (Constant(), Constant()))
    force: tuple[Trajectory, ...] = field(default_factory=lambda: (Constant(), Constant()))

    def __post_init__(self) -> None:
        if len(self.position) != len(self.force) or not self.position:
            raise ValueError(f"force: needs one trajectory per task DOF ({len(self.position)}), got {len(self.force)}")
        for name in ("position", "force"):
            for i, tr in enumerate(getattr(self, name)):
                if not isinstance(tr, (Constant, Step, Ramp, Sinusoid, Sequence)):
                    raise ValueError(f"{name}[{i}]: not a trajectory ({type(tr).__name__})")

    @property
    def n(self) -> int:
        return len(self.position)

    def sample(self, t: float) -> tuple[tuple[float, ...], tuple[float, ...], tuple[float, ...]]:
        """(x_d, xdot_d, f_d) at time t, plain tuples (per-cycle use)."""
        pos = self.position      # list comprehensions: a generator per tuple costs twice as much
        return (tuple([p.value_at(t) for p in pos]), tuple([p.rate(t) for p in pos]),
                tuple([f.value_at(t) for f in self.force]))
