"""The bus contract: the DBC, the derived codecs against cantools, the CRC and the bus budget."""
import math
import subprocess
import sys

import pytest
from hypothesis import given, strategies as st

from hybrid_hil.drivers.contract import EncodeError, dbc_path, frame_bits_worst_case, load_contract

CONTRACT = load_contract()
NAMES = sorted(CONTRACT.messages)


def raw_strategy(spec):
    """Every raw integer the signal can carry, inside the DBC's [min, max]."""
    lo = -(1 << (spec.length - 1)) if spec.signed else 0
    hi = (1 << (spec.length - 1)) - 1 if spec.signed else (1 << spec.length) - 1
    lo = max(lo, math.ceil(round((spec.minimum - spec.offset) / spec.scale, 6)))
    hi = min(hi, math.floor(round((spec.maximum - spec.offset) / spec.scale, 6)))
    return st.integers(lo, hi)


@st.composite
def message_values(draw, name):
    codec = CONTRACT[name]
    raws = [draw(raw_strategy(s)) for s in codec.payload]
    return [r * s.scale + s.offset for r, s in zip(raws, codec.payload)], draw(st.integers(0, 14))


@pytest.mark.parametrize("name", NAMES)
@given(data=st.data())
def test_round_trip_matches_cantools(name, data):
    codec = CONTRACT[name]
    values, counter = data.draw(message_values(name))
    frame = codec.pack(counter, *values)
    assert len(frame) == codec.length
    decoded = codec.unpack(frame)
    for v, d, s in zip(values, decoded, codec.payload):
        assert d == pytest.approx(v, abs=s.scale * 1e-6), s.name
    # cantools, reading the same DBC, agrees on every signal, header included
    ref = CONTRACT.database.decode_message(codec.frame_id, frame, decode_choices=False)
    assert ref["Counter"] == counter
    assert ref["CRC"] == frame[0]
    for d, s in zip(decoded, codec.payload):
        assert ref[s.name] == pytest.approx(d, abs=s.scale * 1e-6), s.name
    assert codec.crc_ok(frame)
    # and cantools' encoding of the same values gives the same bits
    ref_frame = CONTRACT.database.encode_message(
        codec.frame_id, {"CRC": frame[0], "Counter": counter, **dict(zip(codec.payload_names, values))})
    assert ref_frame == frame


@pytest.mark.parametrize("name", NAMES)
@given(data=st.data())
def test_crc_detects_every_single_bit_flip(name, data):
    codec = CONTRACT[name]
    values, counter = data.draw(message_values(name))
    frame = codec.pack(counter, *values)
    for bit in range(8 * len(frame)):
        flipped = bytearray(frame)
        flipped[bit // 8] ^= 1 << (bit % 8)
        assert not codec.crc_ok(bytes(flipped)), f"flip of bit {bit} not detected"


def test_data_id_separates_messages():
    """The same bytes are not a valid frame of another message: the data ID is in the CRC."""
    a, b = CONTRACT["GaugesA"], CONTRACT["GaugesB"]
    frame = a.pack(1, 3, 100, 200, 300, 400)
    assert a.crc_ok(frame) and not b.crc_ok(frame)


def test_scaling_and_units_come_from_the_dbc():
    enc = CONTRACT["JointEncoders"]
    q1 = next(s for s in enc.payload if s.name == "Q1")
    q2 = next(s for s in enc.payload if s.name == "Q2")
    assert q1.unit == "rad" and q1.scale <= 1e-5
    assert q2.unit == "m" and q2.scale <= 1e-6
    cmd = CONTRACT["ActuatorCommand"]
    tau = {s.name: s for s in cmd.payload}
    assert tau["Tau1"].scale <= 1e-3 and tau["Tau2"].scale <= 1e-3
    assert tau["Tau1"].maximum >= 200 and tau["Tau1"].minimum <= -200
    gauges = [s for n in ("GaugesA", "GaugesB") for s in CONTRACT[n].payload if s.name.startswith("G")]
    assert len(gauges) == 8 and all(s.length >= 12 for s in gauges)


@pytest.mark.parametrize("value", [float("nan"), float("inf"), 600.0, -600.0])
def test_encode_refuses_what_the_contract_cannot_carry(value):
    with pytest.raises(EncodeError, match="Tau1"):
        CONTRACT["ActuatorCommand"].pack(0, 1, 5, value, 0.0)


@pytest.mark.parametrize("name", NAMES)
@pytest.mark.parametrize("bad", [float("nan"), float("inf"), float("-inf")])
def test_a_value_that_is_not_finite_is_named_in_every_scaled_signal(name, bad):
    """The compiled pack leaves the finiteness check to round() on the happy path; a NaN or infinity
    is still refused as an EncodeError that names the signal, whichever signal it is in."""
    codec = CONTRACT[name]
    ok = [max(s.minimum, min(s.maximum, 0.0)) if s.scale != 1.0 else int(max(s.minimum, 0)) for s in codec.payload]
    codec.pack(0, *ok)
    for i, s in enumerate(codec.payload):
        if s.scale == 1.0 and s.offset == 0.0:
            continue
        values = list(ok)
        values[i] = bad
        with pytest.raises(EncodeError, match=rf"{name}\.{s.name}: .* is not finite"):
            codec.pack(0, *values)


def test_quantisation_rounds_to_nearest():
    enc = CONTRACT["JointEncoders"]
    _, q1, q2 = enc.unpack(enc.pack(0, 1, 0.123456789, -0.98765432))
    assert abs(q1 - 0.123456789) <= 0.5e-5 + 1e-12
    assert abs(q2 + 0.98765432) <= 0.5e-6 + 1e-12


def test_bus_budget():
    # 8-byte frame: 111 bits + 24 stuff bits worst case
    assert frame_bits_worst_case(8) == 135
    assert frame_bits_worst_case(0) == 55
    bits = CONTRACT.bits_per_cycle()
    assert bits == sum(CONTRACT[n].bits_worst_case() for n in CONTRACT.CYCLE)
    rate = CONTRACT.max_rate_hz(1_000_000, 0.70)
    assert rate * bits + CONTRACT.background_bits_per_second() == pytest.approx(700_000)
    assert rate >= 1000.0, "the contract must carry a 1 kHz cycle on classic CAN at 70 % load"


def test_cantools_dump_succeeds():
    out = subprocess.run([sys.executable, "-m", "cantools", "dump", dbc_path()],
                         capture_output=True, text=True, timeout=120)
    assert out.returncode == 0, out.stderr
    for name in NAMES:
        assert name in out.stdout
