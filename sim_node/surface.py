"""The reaction surface of eq (9): where it is, and how it moves (a pure model).

The surface is a straight line in the base frame {B}.  ``normal_angle`` is the
angle of its OUTWARD normal n (pointing from the surface towards the free
space the hand comes from); the hand pushes along d = -n.  Its placement is one
number, ``position(t)``: the line is {p : p . d = position(t)}, so the hand
penetrates by  delta = p_hand . d - position(t)  and, while delta > 0, the
contact spring pushes it back with  K_r delta  along n (eq 9, unilateral).

Default (the project's experiments): n = -X (normal_angle = pi), d = +X, plane
at base x = 0.70 m; then ``position(t)`` is the plane's base X and ``delta`` is
C_x - C_xr of eq (9).  The stiffness K_r is PlantParams.Kr (sim_node/plant.py).

Motion: every scenario is ``offset`` (its t = 0 placement) plus a sum of displacement segments,
each active on its own window [start, end] and frozen at its end value after:

- ramp:      velocity * (clip(t, start, end) - start)
- sinusoid:  amplitude * (sin(2 pi frequency (tau) + phase) - sin(phase)),
             tau = clip(t, start, end) - start
             (the ``- sin(phase)`` makes every scenario start at ``offset``)

``kind`` picks which: "fixed" (none), "ramp" (ramp_start, ramp_end,
ramp_velocity; the defaults are Fig 8's 0.65 cm/s recession from 1 s to 3 s),
"sinusoid" (sin_amplitude, sin_frequency, sin_phase, from t = 0 on), or
"sequence" (``segments``, summed; they may overlap).
"""
from __future__ import annotations

import math
from dataclasses import dataclass, replace
from typing import Annotated, Literal

from hybrid_hil.drivers.config import FINITE, NON_NEGATIVE, check_fields

# Sinusoids are handed to the plant as chords (the integrator moves the surface
# linearly within one call); this many chords per period keeps the chord error
# below 1.3e-3 of the amplitude.
CHORDS_PER_PERIOD = 64


@dataclass(frozen=True)
class SurfaceSegment:
    """One displacement of the surface along the push direction d, m."""

    kind: Literal["ramp", "sinusoid"] = "ramp"
    start: Annotated[float, FINITE] = 0.0
    """Start of the window, s."""
    end: float = math.inf
    """End of the window, s (the displacement holds its value afterwards)."""
    velocity: Annotated[float, FINITE] = 0.0
    """Ramp speed along d, m/s (positive: the surface recedes from the hand)."""
    amplitude: Annotated[float, FINITE] = 0.0
    """Sinusoid amplitude, m."""
    frequency: Annotated[float, NON_NEGATIVE] = 0.0
    """Sinusoid frequency, Hz."""
    phase: Annotated[float, FINITE] = 0.0
    """Sinusoid phase at ``start``, rad."""
    accel_time: Annotated[float, NON_NEGATIVE] = 0.0
    """Ramp only: the speed builds up linearly over this long after ``start`` and dies down
    over this long before ``end`` (a trapezoidal speed profile, as a numerically controlled
    table moves); 0 is an instant velocity step."""

    def __post_init__(self) -> None:
        check_fields(self)
        if self.accel_time > 0.0 and 2.0 * self.accel_time > self.end - self.start:
            raise ValueError(f"accel_time: {self.accel_time} s leaves no room in the ramp window "
                             f"[{self.start}, {self.end}] s (at most half of it)")
        if self.kind not in ("ramp", "sinusoid"):
            raise ValueError(f"kind: must be 'ramp' or 'sinusoid', got {self.kind!r}")
        if math.isnan(self.end) or self.end < self.start:
            raise ValueError(f"end: must be >= start ({self.start}), got {self.end!r}")

    def displacement(self, t: float) -> float:
        tau = min(max(t, self.start), self.end) - self.start
        if self.kind == "ramp":
            a = self.accel_time
            if a <= 0.0:
                return self.velocity * tau
            span = self.end - self.start
            x = tau if tau < a else a
            d = 0.5 * x * x / a + (tau - a if tau > a else 0.0)
            if tau > span - a:   # the braking part: take back what the trapezoid cuts off
                u = tau - (span - a)
                d -= 0.5 * u * u / a
            return self.velocity * d
        return self.amplitude * (math.sin(2.0 * math.pi * self.frequency * tau + self.phase)
                                 - math.sin(self.phase))

    def rate(self, t: float) -> float:
        if not (self.start <= t < self.end):
            return 0.0
        if self.kind == "ramp":
            a = self.accel_time
            if a <= 0.0:
                return self.velocity
            tau = t - self.start
            return self.velocity * min(1.0, tau / a, (self.end - t) / a)
        w = 2.0 * math.pi * self.frequency
        return self.amplitude * w * math.cos(w * (t - self.start) + self.phase)


@dataclass(frozen=True)
class SurfaceScenario:
    """Where the reaction surface is and how it moves (module docstring)."""

    kind: Literal["fixed", "ramp", "sinusoid", "sequence"] = "fixed"
    offset: Annotated[float, FINITE] = 0.70
    """Plane offset along the push direction d at t = 0, m (default: base x = 0.70 m)."""
    normal_angle: Annotated[float, FINITE] = math.pi
    """Angle of the outward normal n in {B}, rad (pi: n = -X, the hand pushes in +X)."""
    ramp_start: Annotated[float, FINITE] = 1.0
    ramp_end: float = 3.0
    ramp_velocity: Annotated[float, FINITE] = 0.0065
    """m/s along d; Fig 8: the surface recedes at 0.65 cm/s."""
    ramp_accel_time: float = 0.0
    """s: the ramp's speed builds up / dies down linearly over this long at each end (0: a step)."""
    sin_amplitude: Annotated[float, FINITE] = 0.0
    sin_frequency: Annotated[float, NON_NEGATIVE] = 1.0
    sin_phase: Annotated[float, FINITE] = 0.0
    segments: tuple[SurfaceSegment, ...] = ()
    """Used when kind == "sequence"."""

    def __post_init__(self) -> None:
        if self.kind not in ("fixed", "ramp", "sinusoid", "sequence"):
            raise ValueError(f"kind: must be fixed, ramp, sinusoid or sequence, got {self.kind!r}")
        check_fields(self)
        if math.isnan(self.ramp_end) or self.ramp_end < self.ramp_start:
            raise ValueError(f"ramp_end: must be >= ramp_start ({self.ramp_start}), got {self.ramp_end!r}")
        if not isinstance(self.segments, tuple) or not all(isinstance(s, SurfaceSegment) for s in self.segments):
            raise ValueError("segments: must be a tuple of SurfaceSegment")
        if self.kind == "sequence" and not self.segments:
            raise ValueError("segments: kind 'sequence' needs at least one segment")
        # The effective segment list, built once (frozen: set through object.__setattr__).
        if self.kind == "ramp":
            eff = (SurfaceSegment("ramp", self.ramp_start, self.ramp_end, velocity=self.ramp_velocity,
                                  accel_time=self.ramp_accel_time),)
        elif self.kind == "sinusoid":
            eff = (SurfaceSegment("sinusoid", 0.0, math.inf, amplitude=self.sin_amplitude,
                                  frequency=self.sin_frequency, phase=self.sin_phase),)
        elif self.kind == "sequence":
            eff = self.segments
        else:
            eff = ()
        object.__setattr__(self, "_eff", eff)

    # -- pure functions of time --------------------------------------------------------
    def position(self, t: float) -> float:
        """The plane offset along d at time t, m (eq 9's C_xr for the default surface)."""
        x = self.offset
        for seg in self._eff:  # type: ignore[attr-defined]
            x += seg.displacement(t)
        return x

    def velocity(self, t: float) -> float:
        """d position / dt at time t, m/s (right-sided at the window edges)."""
        v = 0.0
        for seg in self._eff:  # type: ignore[attr-defined]
            v += seg.rate(t)
        return v

    def direction(self) -> tuple[float, float]:
        """The push direction d = -n in {B} (unit)."""
        return (-math.cos(self.normal_angle), -math.sin(self.normal_angle))

    def breakpoints(self) -> tuple[float, ...]:
        """Times where the velocity jumps (window edges), sorted."""
        out = set()
        for seg in self._eff:  # type: ignore[attr-defined]
            out.add(seg.start)
            if math.isfinite(seg.end):
                out.add(seg.end)
            if seg.kind == "ramp" and seg.accel_time > 0.0:
                out.add(seg.start + seg.accel_time)
                if math.isfinite(seg.end):
                    out.add(seg.end - seg.accel_time)
        return tuple(sorted(out))

    def max_linear_span(self) -> float:
        """Longest time over which a chord follows the motion well enough, s (inf: piecewise linear)."""
        span = math.inf
        for seg in self._eff:  # type: ignore[attr-defined]
            if seg.kind == "sinusoid" and seg.amplitude != 0.0 and seg.frequency > 0.0:
                span = min(span, 1.0 / (CHORDS_PER_PERIOD * seg.frequency))
            if seg.kind == "ramp" and seg.accel_time > 0.0 and seg.velocity != 0.0:
                span = min(span, seg.accel_time / 32.0)   # chords along the quadratic ends
        return span

    def is_fixed(self) -> bool:
        return not self._eff  # type: ignore[attr-defined]

    def delayed(self, dt: float) -> "SurfaceScenario":
        """The same motion dt seconds later: ``delayed(dt).position(t) == position(t - dt)`` for every t.

        The one place that shifts a scenario in time (an experiment's surface is written in
        experiment time, the plant runs in plant time = experiment time + settle + tare).
        Every kind: fixed stays fixed, a ramp keeps its kind (its window shifted), a sinusoid
        becomes a sequence of its one segment starting at dt, a sequence shifts every window.
        """
        if not math.isfinite(dt):
            raise ValueError(f"dt: must be finite, got {dt!r}")
        if dt == 0.0 or self.kind == "fixed":
            return self
        if self.kind == "ramp":
            return replace(self, ramp_start=self.ramp_start + dt, ramp_end=self.ramp_end + dt)
        segs = tuple(replace(seg, start=seg.start + dt, end=seg.end + dt)
                     for seg in self._eff)  # type: ignore[attr-defined]
        return replace(self, kind="sequence", segments=segs)

