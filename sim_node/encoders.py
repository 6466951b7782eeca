"""Joint encoder model: the positions the node reports are quantized (a pure model).

The DBC carries q1 in steps of 1e-5 rad and q2 in steps of 1e-6 m, so the
simulated encoders round to that resolution by default.
"""
from __future__ import annotations

import math
from dataclasses import dataclass


@dataclass(frozen=True)
class EncoderParams:
    resolution: tuple[float, ...] = (1e-5, 1e-6)
    """Quantum of (q1 rad, q2 m)."""

    def __post_init__(self) -> None:
        if len(self.resolution) != 2:
            raise ValueError(f"resolution: needs 2 values (q1, q2), got {len(self.resolution)}")
        for r in self.resolution:
            if not (math.isfinite(r) and r > 0.0):
                raise ValueError(f"resolution: each value must be finite and > 0, got {r!r}")


def quantize(q1: float, q2: float, params: EncoderParams = EncoderParams()) -> tuple[float, float]:
    """(q1, q2) rounded to the nearest multiple of the encoder resolution."""
    r1, r2 = params.resolution
    return (round(q1 / r1) * r1, round(q2 / r2) * r2)
