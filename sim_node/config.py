"""The simulated rig's configuration: the plant, the surface, the sensors, the node.

Each part's defaults live beside its model (PlantParams in plant.py, ...);
this module only composes them into the ``sim`` section of an experiment.
"""
from __future__ import annotations

import dataclasses
import math
from dataclasses import dataclass, field
from typing import Literal

from hybrid_hil.sim_node.encoders import EncoderParams
from hybrid_hil.sim_node.plant import PlantParams
from hybrid_hil.sim_node.surface import SurfaceScenario
from hybrid_hil.sim_node.wrist import WristParams


@dataclass(frozen=True)
class StartPose:
    """Where the hand starts: at rest, touching the surface at C-Y = c_y."""

    c_y: float | None = None
    """m; None: the experiment's initial C-Y setpoint (0.30 for a bare node)."""
    frame_origin: tuple[float, float] = (0.0, -0.30)
    preload: float = 0.0
    """N: start in static contact pushing with this force (0: just touching)."""

    def __post_init__(self) -> None:
        if not (math.isfinite(self.preload) and self.preload >= 0.0):
            raise ValueError(f"preload: must be finite and >= 0, got {self.preload!r}")
        if self.c_y is not None and not math.isfinite(self.c_y):
            raise ValueError(f"c_y: must be finite, got {self.c_y!r}")
        if not all(math.isfinite(v) for v in self.frame_origin):
            raise ValueError(f"frame_origin: must be finite, got {self.frame_origin!r}")


@dataclass(frozen=True)
class FaultKnobs:
    """Fault injection on the node's outgoing frames (for tests); all off by default.  Seeded."""

    seed: int = 1
    drop_rate: float = 0.0
    """Probability that a sensor frame is not sent."""
    drop_burst: int = 1
    """Frames dropped in a row once a drop starts."""
    delay_ticks: int = 0
    """Sensor frames are sent this many SYNCs late."""
    duplicate_rate: float = 0.0
    corrupt_crc_rate: float = 0.0
    freeze_counter: bool = False
    stuck_gauge: int = -1
    """Index 0..7 of a gauge frozen at stuck_value; -1: none."""
    stuck_value: int = 2048
    error_frame_rate: float = 0.0
    """Probability per SYNC of an error frame on the bus (where the interface can send one)."""
    silent_after_s: float = -1.0
    """Simulated time after which the node stops answering (a crash); -1: never."""

    def __post_init__(self) -> None:
        for name in ("drop_rate", "duplicate_rate", "corrupt_crc_rate", "error_frame_rate"):
            v = getattr(self, name)
            if not 0.0 <= v <= 1.0:
                raise ValueError(f"{name}: {v} is not a probability in [0, 1]")
        if self.drop_burst < 1:
            raise ValueError(f"drop_burst: must be >= 1, got {self.drop_burst}")
        if self.delay_ticks < 0:
            raise ValueError(f"delay_ticks: must be >= 0, got {self.delay_ticks}")
        if not -1 <= self.stuck_gauge <= 7:
            raise ValueError(f"stuck_gauge: must be -1 or 0..7, got {self.stuck_gauge}")


@dataclass(frozen=True)
class FixtureParams:
    """The calibration fixture: holds the arm and applies a programmed sequence of known wrenches."""

    loads: int = 24
    """Loads for the fit (>= 12), from drivers.loadsets.default_load_set."""
    validation_loads: int = 8
    settle_ticks: int = 20
    """SYNCs after a load change before it counts as held (Phase = settling)."""
    hold_ticks: int = 30
    """SYNCs each load is held (Phase = holding): the calibrator averages these."""
    seed: int = 3

    def __post_init__(self) -> None:
        if self.loads < 12:
            raise ValueError(f"loads: a fit needs >= 12 loads, got {self.loads}")
        if self.settle_ticks < 0 or self.hold_ticks < 1 or self.validation_loads < 0:
            raise ValueError("settle_ticks, hold_ticks, validation_loads: must be >= 0, >= 1, >= 0")


@dataclass(frozen=True)
class NodeParams:
    """The device node's behaviour on the bus."""

    clock: Literal["lockstep", "wall"] = "lockstep"
    rate_hz: float = 1000.0
    """Lockstep: each SYNC advances the physics by 1/rate_hz (set from the experiment's rate)."""
    watchdog_ms: float = 20.0
    """Wall clock: no valid command for this long while enabled -> zero torque, latched fault."""
    watchdog_ticks: int = 20
    """Lockstep: the same, counted in SYNCs."""
    status_period_ms: float = 10.0
    max_e2e_errors: int = 50
    """Rejected command frames tolerated in a row before the node faults."""
    joint_limits_q1: tuple[float, float] = (-2.5, 2.5)
    joint_limits_q2: tuple[float, float] = (0.2, 1.5)
    force_limit: float = 150.0
    """N: the node faults (and sends an emergency stop) above this sensed force."""
    auto_enable: bool = False
    """Enable at start without waiting for the controller's request (for bare peers)."""

    def __post_init__(self) -> None:
        if not (math.isfinite(self.rate_hz) and 1.0 <= self.rate_hz <= 48000.0):
            raise ValueError(f"rate_hz: {self.rate_hz} outside 1..48000")
        if self.watchdog_ms <= 0 or self.watchdog_ticks < 1 or self.status_period_ms <= 0:
            raise ValueError("watchdog_ms, watchdog_ticks, status_period_ms: must be > 0")
        for name in ("joint_limits_q1", "joint_limits_q2"):
            lo, hi = getattr(self, name)
            if not lo < hi:
                raise ValueError(f"{name}: lower limit {lo} is not below upper limit {hi}")


@dataclass(frozen=True)
class SimConfig:
    """The `sim` section: everything the simulated node emulates."""

    plant: PlantParams = field(default_factory=PlantParams)
    surface: SurfaceScenario = field(default_factory=SurfaceScenario)
    wrist: WristParams = field(default_factory=WristParams)
    encoders: EncoderParams = field(default_factory=EncoderParams)
    start: StartPose = field(default_factory=StartPose)
    node: NodeParams = field(default_factory=NodeParams)
    faults: FaultKnobs = field(default_factory=FaultKnobs)
    fixture: FixtureParams = field(default_factory=FixtureParams)

    def __post_init__(self) -> None:
        # One hand: the wrist weighs the plant's M3 unless a hand mass is given explicitly.
        if self.wrist.hand_mass is None:
            object.__setattr__(self, "wrist", dataclasses.replace(self.wrist, hand_mass=self.plant.M3))
