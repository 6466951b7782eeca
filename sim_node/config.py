"""The simulated rig's configuration: the plant, the surface, the sensors, the node.

Each part's defaults live beside its model (PlantParams in plant.py, ...);
this module only composes them into the ``sim`` section of an experiment.
"""
from __future__ import annotations

import dataclasses
from dataclasses import dataclass, field
from typing import Annotated, Literal

from hybrid_hil.drivers.config import FINITE, NON_NEGATIVE, POSITIVE, PROBABILITY, Range, check_fields
from hybrid_hil.drivers.wrist_design import DESIGN

from hybrid_hil.sim_node.encoders import EncoderParams
from hybrid_hil.sim_node.plant import PlantParams
from hybrid_hil.sim_node.surface import SurfaceScenario
from hybrid_hil.sim_node.wrist import WristParams


@dataclass(frozen=True)
class StartPose:
    """Where the hand starts: at rest, touching the surface at C-Y = c_y."""

    c_y: Annotated[float | None, FINITE] = None
    """m; None: the experiment's initial C-Y setpoint (0.30 for a bare node)."""
    frame_origin: Annotated[tuple[float, float], Range(n=2)] = (0.0, -0.30)
    preload: Annotated[float, NON_NEGATIVE] = 0.0
    """N: start in static contact pushing with this force (0: just touching)."""

    def __post_init__(self) -> None:
        check_fields(self)


@dataclass(frozen=True)
class FaultKnobs:
    """Fault injection on the node's outgoing frames (for tests); all off by default.  Seeded."""

    seed: int = 1
    drop_rate: Annotated[float, PROBABILITY] = 0.0
    """Probability that a sensor frame is not sent."""
    drop_burst: Annotated[int, Range(ge=1)] = 1
    """Frames dropped in a row once a drop starts."""
    delay_ticks: Annotated[int, NON_NEGATIVE] = 0
    """Sensor frames are sent this many SYNCs late."""
    duplicate_rate: Annotated[float, PROBABILITY] = 0.0
    corrupt_crc_rate: Annotated[float, PROBABILITY] = 0.0
    freeze_counter: bool = False
    stuck_gauge: Annotated[int, Range(ge=-1, le=7)] = -1
    """Index 0..7 of a gauge frozen at stuck_value; -1: none."""
    stuck_value: Annotated[int, Range(ge=0, le=DESIGN.counts_max)] = 2048
    """Counts, within the ADC's range (0..4095 for the 12-bit bus frame; checked against sim.wrist too)."""
    error_frame_rate: Annotated[float, PROBABILITY] = 0.0
    """Probability per SYNC of an error frame on the bus (where the interface can send one)."""
    silent_after_s: Annotated[float, Range(ge=-1.0)] = -1.0
    """Simulated time after which the node stops answering (a crash); -1: never."""

    def __post_init__(self) -> None:
        check_fields(self)


@dataclass(frozen=True)
class FixtureParams:
    """The calibration fixture: holds the arm and applies a programmed sequence of known wrenches."""

    loads: Annotated[int, Range(ge=12)] = 24
    """Loads for the fit (>= 12), from drivers.loadsets.default_load_set."""
    validation_loads: Annotated[int, NON_NEGATIVE] = 8
    settle_ticks: Annotated[int, NON_NEGATIVE] = 20
    """SYNCs after a load change before it counts as held (Phase = settling)."""
    hold_ticks: Annotated[int, Range(ge=1)] = 30
    """SYNCs each load is held (Phase = holding): the calibrator averages these."""
    seed: int = 3

    def __post_init__(self) -> None:
        check_fields(self)


@dataclass(frozen=True)
class NodeParams:
    """The device node's behaviour on the bus."""

    clock: Literal["lockstep", "wall"] = "lockstep"
    rate_hz: Annotated[float, Range(ge=1.0, le=48000.0)] = 1000.0
    """Lockstep: each SYNC advances the physics by 1/rate_hz (set from the experiment's rate)."""
    watchdog_ms: Annotated[float, POSITIVE] = 20.0
    """Wall clock: no valid command for this long while enabled -> zero torque, latched fault."""
    watchdog_ticks: Annotated[int, Range(ge=1)] = 20
    """Lockstep: the same, counted in SYNCs."""
    status_period_ms: Annotated[float, POSITIVE] = 10.0
    max_e2e_errors: Annotated[int, NON_NEGATIVE] = 50
    """Rejected command frames tolerated in a row before the node faults."""
    joint_limits_q1: tuple[float, float] = (-2.5, 2.5)
    joint_limits_q2: tuple[float, float] = (0.2, 1.5)
    force_limit: Annotated[float, POSITIVE] = 150.0
    """N: the node faults (and sends an emergency stop) above this sensed force."""
    auto_enable: bool = False
    """Enable at start without waiting for the controller's request (for bare peers)."""

    def __post_init__(self) -> None:
        check_fields(self)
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
        if not 0 <= self.faults.stuck_value <= self.wrist.counts_max:
            raise ValueError(f"faults.stuck_value: {self.faults.stuck_value} outside the wrist's ADC range "
                             f"0..{self.wrist.counts_max} (wrist.adc_bits = {self.wrist.adc_bits})")
