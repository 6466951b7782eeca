"""The force-sensing wrist's nominal design (Fig 4's Maltese cross): facts of the device, shared.

Both sides of the bus use these numbers: the calibration (drivers/calibration.py)
starts from the design's nominal sensitivity before a fit, and the simulated
wrist (sim_node/wrist.py) builds its true sensor around it.  The geometry and
the load share of the webs are described in sim_node/wrist.py's docstring;
the one formula is here:

    tangential load on web i   f_t,i = (t_i . F_xy) / 2 + Mz / (4 R)
    z load on web i            f_z,i = Fz / 4 + (u_i,y Mx - u_i,x My) / (2 R)

S_nominal = diag(gain per bending plane) A, with the gains chosen so that the
worst full-scale corner plus the largest bias uses ``range_use`` of the ADC's
half range.  Pure: no I/O.
"""
from __future__ import annotations

import math
from dataclasses import dataclass

import numpy as np

N_GAUGES = 8
AXES = ("Fx", "Fy", "Fz", "Mx", "My", "Mz")

# Craig's pattern of the calibration matrix (rows Fx..Mz, columns gauges 1..8).
SPARSITY = np.array([
    [0, 0, 1, 0, 0, 0, 1, 0],   # Fx: 3, 7
    [1, 0, 0, 0, 1, 0, 0, 0],   # Fy: 1, 5
    [0, 1, 0, 1, 0, 1, 0, 1],   # Fz: 2, 4, 6, 8
    [0, 0, 0, 1, 0, 0, 0, 1],   # Mx: 4, 8
    [0, 1, 0, 0, 0, 1, 0, 0],   # My: 2, 6
    [1, 0, 1, 0, 1, 0, 1, 0],   # Mz: 1, 3, 5, 7
], dtype=bool)


@dataclass(frozen=True)
class WristDesign:
    """The wrist as designed (the defaults of the simulated wrist's parameters)."""

    adc_bits: int = 12
    """ADC width; the bus frame carries 12-bit counts."""
    full_scale: tuple[float, ...] = (100.0, 100.0, 100.0, 10.0, 10.0, 10.0)
    """Full scale per axis (Fx, Fy, Fz in N; Mx, My, Mz in N*m)."""
    range_use: float = 0.7
    """Fraction of the half range used by the worst full-scale corner plus the largest bias."""
    hub_radius: float = 0.04
    """R, the radius at which the webs carry the hub's load, m."""
    bias_range: float = 50.0
    """Largest gauge bias the gains leave room for, counts."""
    hand_com: tuple[float, ...] = (0.004, -0.003, 0.06)
    """Hand's centre of mass in the sensor frame, m (placeholder until measured)."""

    @property
    def midscale(self) -> int:
        return 2 ** (self.adc_bits - 1)

    @property
    def counts_max(self) -> int:
        return 2 ** self.adc_bits - 1


DESIGN = WristDesign()


def load_share(hub_radius: float) -> np.ndarray:
    """A (8x6): web loads (N) per unit wrench; rows gauges 0..7, columns Fx..Mz."""
    r = hub_radius
    a = np.zeros((N_GAUGES, 6))
    for i in range(4):
        ang = 0.5 * math.pi * i
        ux, uy = round(math.cos(ang)), round(math.sin(ang))
        tx, ty = -uy, ux                                  # t = z x u
        a[2 * i] = (tx / 2, ty / 2, 0, 0, 0, 1 / (4 * r))   # in-plane bending
        a[2 * i + 1] = (0, 0, 0.25, uy / (2 * r), -ux / (2 * r), 0)   # out-of-plane bending
    return a


def nominal_sensitivity(design=DESIGN) -> np.ndarray:
    """S_nominal (8x6, counts per N or N*m): load share times one gain per bending plane.

    ``design``: a WristDesign, or anything with its fields (the simulator's WristParams).
    """
    a = load_share(design.hub_radius)
    fs = np.asarray(design.full_scale)
    corner = np.abs(a) @ fs                    # worst full-scale corner per gauge, N of web load
    budget = design.range_use * design.midscale - design.bias_range
    # one gain per bending plane (in-plane: even indices, out-of-plane: odd): the pinv stays sparse
    k_in, k_out = budget / corner[0::2].max(), budget / corner[1::2].max()
    gains = np.array([k_in, k_out] * 4)
    return gains[:, None] * a
