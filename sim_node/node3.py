"""The simulated device node of the 3-joint rig (Fig 11): plant3 and the peg behind the bus contract.

``SimNode`` (sim_node/node.py) with another rig behind it: the 3-joint arm, its wrist and
the peg against the holed block (sim_node/plant3.py, sim_node/peg.py).  Everything that
makes it a device is SimNode's: the state machine, the command watchdog, the heartbeat,
the emergency stop, the fault knobs and the calibration fixture.  What differs:

- the frames: CAN FD only (drivers/contract.py ``CYCLE3_FD``): each SYNC is answered with
  one ``SensorsFD3`` (q1, q2, q3 and the eight gauge counts), the torques come in
  ``ActuatorCommand3``;
- the sensors: the encoders quantize each joint at ``Rig3.encoder_resolution`` (the frame
  carries 1e-6 rad / m); the wrist's gauges see the whole sensed wrench (Fx, Fy and the
  moment Mz about the plane's normal, ``WristSensor.counts``), so the calibration's six
  axes are all exercised;
- the limits: q3 within ``Rig3.joint_limits_q3`` besides q1, q2; the planar force as before;
- the truth hook is called with the plant's ``Arm3Outputs``; ``last_stats`` holds the
  plant's per-tick peaks (wall penetration, net and single-contact force) of the last SYNC.
"""
from __future__ import annotations

import math
from dataclasses import dataclass, field

import can

from hybrid_hil.drivers.ports import TICK_MASK_ENCODER, DeviceState, EStopReason, EStopSource, FaultCode
from hybrid_hil.sim_node.config import SimConfig
from hybrid_hil.sim_node.node import Fixture, SimNode
from hybrid_hil.sim_node.plant3 import Arm3Outputs, Arm3Plant, Arm3PlantParams


@dataclass(frozen=True)
class Rig3:
    """What the 3-joint rig adds to a ``SimConfig`` (whose node, wrist, faults and fixture it uses)."""

    plant: Arm3PlantParams = field(default_factory=Arm3PlantParams)
    start_tip: tuple[float, float, float] = (0.796, -0.153, 0.0)
    """The peg's tip (x, y in {B}, m) and angle (rad) at rest where the run starts."""
    encoder_resolution: tuple[float, float, float] = (1e-5, 1e-6, 1e-5)
    """Quantum of (q1 rad, q2 m, q3 rad) of the simulated encoders."""
    joint_limits_q3: tuple[float, float] = (-1.5, 1.5)

    def __post_init__(self) -> None:
        if len(self.start_tip) != 3 or not all(math.isfinite(v) for v in self.start_tip):
            raise ValueError(f"start_tip: needs 3 finite values, got {self.start_tip!r}")
        if len(self.encoder_resolution) != 3 or not all(math.isfinite(r) and r > 0 for r in self.encoder_resolution):
            raise ValueError(f"encoder_resolution: needs 3 values > 0, got {self.encoder_resolution!r}")
        lo, hi = self.joint_limits_q3
        if not lo < hi:
            raise ValueError(f"joint_limits_q3: lower limit {lo} is not below upper limit {hi}")


class SimNode3(SimNode):
    """The 3-joint rig as a device on `bus` (module docstring)."""

    command_frame = "ActuatorCommand3"
    zero_tau = (0.0, 0.0, 0.0)

    def __init__(self, bus: can.BusABC, config: SimConfig = SimConfig(), rig: Rig3 = Rig3(), **kwargs) -> None:
        self.rig = rig
        self.last_stats = (0.0, 0.0, 0.0)
        kwargs["fd"] = True
        super().__init__(bus, config, **kwargs)
        self._sfd3 = self.port.contract["SensorsFD3"]

    def _make_plant(self, config: SimConfig) -> Arm3Plant:
        plant = Arm3Plant(self.rig.plant, tick_hz=self.params.rate_hz)
        plant.reset_tip(*self.rig.start_tip)   # (its kernel loads from numba's cache at the first SYNC)
        return plant

    def _sense(self, tick: int, out: Arm3Outputs, fixture: Fixture | None):
        q, w = out.q, out.wrench_H
        if not (math.isfinite(q[0]) and math.isfinite(q[1]) and math.isfinite(q[2]) and math.isfinite(w[0])
                and math.isfinite(w[1]) and math.isfinite(w[2])):
            raise FloatingPointError(f"plant state not finite at t = {self.plant.time:.6f} s: q = {q}, wrench = {w}")
        self.last_outputs = out
        stats = self.plant.stats
        self.last_stats = (float(stats[0]), float(stats[1]), float(stats[2]))
        stats[:] = 0.0
        self._check_limits(out)
        r1, r2, r3 = self.rig.encoder_resolution
        q1, q2, q3 = round(q[0] / r1) * r1, round(q[1] / r2) * r2, round(q[2] / r3) * r3
        ref, phase = None, 0
        if fixture is not None:
            ref, phase = fixture.current()
            gauges = self.wrist.counts(ref)
        else:
            gauges = self.wrist.counts((w[0], w[1], 0.0, 0.0, 0.0, w[2]))
        frame = (self._sfd3.frame_id, self._sfd3.pack(self._next_counter(0), tick & TICK_MASK_ENCODER, q1, q2, q3,
                                                     *(int(g) for g in gauges)))
        if self._faults_active:
            self._send_with_faults((frame,))
        else:
            self.port.send_raw(*frame)
        return ref, phase

    def _check_limits(self, out: Arm3Outputs) -> None:
        if self.state != DeviceState.ENABLED:
            return
        p = self.params
        q = out.q
        lo3, hi3 = self.rig.joint_limits_q3
        if not (p.joint_limits_q1[0] <= q[0] <= p.joint_limits_q1[1] and p.joint_limits_q2[0] <= q[1] <= p.joint_limits_q2[1]
                and lo3 <= q[2] <= hi3):
            self._enter_fault(FaultCode.JOINT_LIMIT)
        elif math.hypot(out.wrench_H[0], out.wrench_H[1]) > p.force_limit:
            self._enter_fault(FaultCode.OVERFORCE)
            self.port.send("EStop", int(EStopSource.DEVICE), int(EStopReason.SAFETY_MONITOR), 1)
