"""Joint encoder model: the positions the node reports are quantized (a pure model).

The DBC carries q1 in steps of 1e-5 rad and q2 in steps of 1e-6 m, so the
simulated encoders round to that resolution by default.
"""
from __future__ import annotations

from dataclasses import dataclass
from typing import Annotated

from hybrid_hil.drivers.config import Range, check_fields


@dataclass(frozen=True)
class EncoderParams:
    resolution: Annotated[tuple[float, ...], Range(gt=0.0, n=2)] = (1e-5, 1e-6)
    """Quantum of (q1 rad, q2 m)."""

    def __post_init__(self) -> None:
        check_fields(self)


def quantize(q1: float, q2: float, params: EncoderParams = EncoderParams()) -> tuple[float, float]:
    """(q1, q2) rounded to the nearest multiple of the encoder resolution."""
    r1, r2 = params.resolution
    return (round(q1 / r1) * r1, round(q2 / r2) * r2)
