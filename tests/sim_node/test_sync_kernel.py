"""The compiled SYNC answer's frame packer (sim_node/sync_kernel.py) against the contract's codecs.

The kernel packs JointEncoders, GaugesA and GaugesB from the layouts the contract read from the DBC;
for any payload it must give the codec's bytes (CRC and counter included), and refuse exactly what
the codec refuses.  Run with and without NUMBA_DISABLE_JIT (the CI's VM runs it without the JIT)."""
import math

import numpy as np
import pytest
from hypothesis import given, settings, strategies as st

from hybrid_hil.drivers import e2e
from hybrid_hil.drivers.contract import EncodeError, load_contract
from hybrid_hil.sim_node import sync_kernel as sk

C = load_contract()
FRAMES = ("JointEncoders", "GaugesA", "GaugesB")


def _tables():
    from hybrid_hil.sim_node.plant import ArmPlant
    from hybrid_hil.sim_node.wrist import WristSensor
    return sk.build_tables(ArmPlant(), WristSensor(), (1e-5, 1e-6), tuple(C[n] for n in FRAMES))


F, I = _tables()


def _kernel_pack(frame: int, counter: int, values) -> bytes | None:
    out = np.zeros(3 * sk.FRAME_BYTES, dtype=np.uint8)
    v = np.zeros(sk.MAX_SIGNALS)
    v[:len(values)] = values
    if not sk._pack(F, I, frame, v, counter, out):
        return None
    n = C[FRAMES[frame]].length
    return out[frame * sk.FRAME_BYTES:frame * sk.FRAME_BYTES + n].tobytes()


def _codec_pack(name: str, counter: int, values) -> bytes | None:
    try:
        return C[name].pack(counter, *values)
    except EncodeError:
        return None


def test_the_tables_are_the_contracts_layouts():
    for i, name in enumerate(FRAMES):
        codec = C[name]
        assert I[sk.I_LENGTH + i] == codec.length and I[sk.I_NSIG + i] == len(codec.payload)
        assert I[sk.I_PREFIX + i] == e2e.crc8_prefix(codec.data_id)
        rows = F[sk.F_LAYOUT + i * sk.MAX_SIGNALS * sk.SIG_FIELDS:][:len(codec.payload) * sk.SIG_FIELDS]
        for s, (lo, hi), row in zip(codec.payload, codec.raw_bounds, rows.reshape(-1, sk.SIG_FIELDS)):
            assert tuple(row) == (s.start, s.length, s.scale, s.offset, lo, hi)
    assert tuple(I[:256]) == e2e.CRC_TABLE


@settings(max_examples=300, deadline=None)
@given(counter=st.integers(0, 14), tick=st.integers(0, 1023),
       q1=st.floats(-5.3, 5.3), q2=st.floats(-2.2, 2.2))
def test_encoders_pack_as_the_codec(counter, tick, q1, q2):
    q1, q2 = round(q1 / 1e-5) * 1e-5, round(q2 / 1e-6) * 1e-6      # quantized, as the node sends them
    assert _kernel_pack(0, counter, (tick, q1, q2)) == _codec_pack("JointEncoders", counter, (tick, q1, q2))


@settings(max_examples=300, deadline=None)
@given(counter=st.integers(0, 14), tick=st.integers(0, 15), half=st.integers(1, 2),
       g=st.lists(st.integers(-5, 4100), min_size=4, max_size=4))
def test_gauges_pack_as_the_codec(counter, tick, half, g):
    name = FRAMES[half]
    assert _kernel_pack(half, counter, (tick, *g)) == _codec_pack(name, counter, (tick, *g))


@pytest.mark.parametrize("bad", [math.nan, math.inf, -math.inf, 1e300, 5.25])
def test_a_value_the_codec_refuses_is_refused(bad):
    assert _codec_pack("JointEncoders", 1, (3, bad, 0.5)) is None
    assert _kernel_pack(0, 1, (3, bad, 0.5)) is None
