"""The controller's drivers for the 3-joint rig (Fig 11): q1, q2 and the wrist rotation q3 over CAN FD.

The same ``ControllerPort`` (SYNC master, status, E2E, calibration fixture), with the 3-joint
cycle of the contract (drivers/contract.py ``CYCLE3_FD``): each SYNC is answered by one
``SensorsFD3`` frame (the three joints at 1e-6 rad / m and the eight gauge counts) and the
command goes out as one ``ActuatorCommand3`` (three torques).  ``send_command`` keeps the
2-joint signature, with tau3 as a trailing argument (0 when left out, and on the wire whenever
the command is disabled), so the loop's zero-and-disable path stops the wrist joint too.

The wrist's wrench for the controller: all eight counts through the calibration (6 axes),
of which the plane's (Fx, Fy, Mz) are used (eq 3b at N = 3, drivers/arm3.py).
"""
from __future__ import annotations

import can

from hybrid_hil.drivers.contract import Contract
from hybrid_hil.drivers.ports import TICK_MASK_ENCODER, ControllerPort, Tap

JOINTS = 3


class ControllerPort3(ControllerPort):
    """The controller's side of the 3-joint rig (CAN FD only, module docstring)."""

    def __init__(self, bus: can.BusABC, contract: Contract | None = None, calibration=None,
                 tap: Tap | None = None) -> None:
        super().__init__(bus, contract, calibration, tap, fd=True)
        self.q3 = float("nan")
        """The wrist joint's latest position, rad (sampled with encoders.q1, q2 at encoders.tick)."""
        self._unpack3 = self.contract["SensorsFD3"].unpack
        self.listen("SensorsFD3", self._on_sensors3)

    def _on_sensors3(self, data: bytes, t: float) -> None:
        tick, q1, q2, self.q3, *counts = self._unpack3(data)
        self.encoders.set_sample(tick, q1, q2, t)
        self.wrist.set_sample(tick, tuple(counts), t)

    def joints(self) -> tuple[float, float, float]:
        enc = self.encoders
        return (enc.q1, enc.q2, self.q3)

    def task_wrench(self) -> tuple[float, float, float]:
        """(Fx, Fy, Mz) in {H}, N and N m: the 6-axis wrench through the calibration, the plane's axes."""
        w = self.wrist.wrench()
        return (float(w[0]), float(w[1]), float(w[5]))

    def send_command(self, tick: int, tau1: float, tau2: float, enable: bool, tau3: float = 0.0) -> bool:
        """The three torques answering `tick`; disabled means zero torque on every joint."""
        if not enable:
            tau1 = tau2 = tau3 = 0.0
        return self.send("ActuatorCommand3", 1 if enable else 0, tick & TICK_MASK_ENCODER, tau1, tau2, tau3)
