"""The typed YAML loader: names, types, ranges, overrides; errors name the key path in one line."""
from dataclasses import dataclass, field
from typing import Literal

import pytest
from hypothesis import given, strategies as st

from hybrid_hil.drivers.config import ConfigError, apply_override, build, parse_yaml, to_plain


@dataclass(frozen=True)
class Inner:
    gain: float = 1.0
    mode: Literal["a", "b"] = "a"
    values: tuple[float, ...] = (1.0, 2.0)

    def __post_init__(self):
        if self.gain < 0:
            raise ValueError(f"gain: must be >= 0, got {self.gain}")


@dataclass(frozen=True)
class Outer:
    inner: Inner = field(default_factory=Inner)
    count: int = 3
    flag: bool = False
    name: str | None = None


def test_builds_with_defaults_and_values():
    cfg = build(Outer, {"inner": {"gain": "9e5", "values": [1, 2, 3]}, "count": 4})
    assert cfg.inner.gain == 9e5 and cfg.inner.values == (1.0, 2.0, 3.0) and cfg.count == 4
    assert build(Outer, None) == Outer()
    assert build(Outer, to_plain(cfg)) == cfg


@pytest.mark.parametrize("data, message", [
    ({"inner": {"gain": -1}}, "inner.gain: must be >= 0"),
    ({"inner": {"gian": 1}}, "inner.gian: unknown key"),
    ({"inner": {"mode": "c"}}, "inner.mode: 'c' is not one of"),
    ({"count": 1.5}, "count: expected an integer"),
    ({"count": True}, "count: expected an integer"),
    ({"flag": "yes"}, "flag: expected true or false"),
    ({"inner": {"gain": float("nan")}}, "inner.gain: nan is not a finite number"),
    ({"inner": {"values": "abc"}}, "inner.values: expected a list"),
    ({"inner": {"values": [1, "x"]}}, "inner.values[1]: expected a number"),
    ({"inner": 5}, "inner: expected a mapping"),
])
def test_errors_name_the_key_path(data, message):
    with pytest.raises(ConfigError) as exc:
        build(Outer, data)
    assert message in str(exc.value)
    assert "\n" not in str(exc.value)


def test_overrides_reach_nested_keys_and_parse_values():
    data = {"inner": {"gain": 2.0}}
    apply_override(data, "inner.gain=3e6")
    apply_override(data, "inner.values=[4, 5]")
    apply_override(data, "name=run-1")
    cfg = build(Outer, data)
    assert cfg.inner.gain == 3e6 and cfg.inner.values == (4.0, 5.0) and cfg.name == "run-1"
    with pytest.raises(ConfigError, match="expected KEY.PATH=VALUE"):
        apply_override(data, "inner.gain")
    with pytest.raises(ConfigError, match="is not a mapping"):
        apply_override({"count": 3}, "count.x=1")


def test_yaml_errors_are_one_line():
    with pytest.raises(ConfigError, match=r"exp.yaml: line 3: invalid YAML: expected"):
        parse_yaml("a: 1\nb: [1, 2\n", "exp.yaml")
    with pytest.raises(ConfigError, match="expected a mapping at the top level"):
        parse_yaml("- 1\n- 2\n", "exp.yaml")


json_like = st.recursive(st.none() | st.booleans() | st.integers() | st.floats() | st.text(max_size=5),
                         lambda inner: st.lists(inner, max_size=3) | st.dictionaries(st.text(max_size=6), inner, max_size=3),
                         max_leaves=12)


@given(st.dictionaries(st.sampled_from(["inner", "count", "flag", "name", "other"]), json_like, max_size=4))
def test_any_input_is_a_config_or_a_config_error(data):
    try:
        build(Outer, data)
    except ConfigError as exc:
        assert "\n" not in str(exc)
