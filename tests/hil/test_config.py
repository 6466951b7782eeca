"""The typed YAML loader: names, types, ranges, overrides; errors name the key path in one line."""
import math
import re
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


# ------------------------------------------------------------------------------------------
# constraints declared once (Range) and the JSON Schema built from them
# ------------------------------------------------------------------------------------------
from typing import Annotated  # noqa: E402

from hybrid_hil.drivers.config import NON_NEGATIVE, PROBABILITY, Range, check_fields, json_schema  # noqa: E402


@dataclass(frozen=True)
class Constrained:
    rate: Annotated[float, Range(gt=0, le=100)] = 1.0
    p: Annotated[float, PROBABILITY] = 0.0
    n: Annotated[int, Range(ge=1)] = 1
    pair: Annotated[tuple[float, ...], Range(ge=0, n=2)] = (0.0, 0.0)
    maybe: Annotated[float | None, NON_NEGATIVE] = None

    def __post_init__(self):
        check_fields(self)


@pytest.mark.parametrize("kwargs, message", [
    ({"rate": 0.0}, "rate: must be finite and in (0, 100], got 0.0"),
    ({"rate": float("inf")}, "rate: must be finite and in (0, 100]"),
    ({"p": 1.5}, "p: must be finite and in [0, 1], got 1.5"),
    ({"n": 0}, "n: must be >= 1, got 0"),
    ({"n": 1.0}, "n: must be >= 1, got 1.0"),
    ({"n": True}, "n: must be >= 1, got True"),
    ({"pair": (1.0,)}, "pair: needs 2 values, got 1"),
    ({"pair": (1.0, -1.0)}, "pair: values must be finite and >= 0"),
    ({"maybe": -1.0}, "maybe: must be finite and >= 0"),
])
def test_a_declared_range_is_checked_in_code_and_from_yaml(kwargs, message):
    with pytest.raises(ValueError, match=re.escape(message)):
        Constrained(**kwargs)
    data = {k: list(v) if isinstance(v, tuple) else v for k, v in kwargs.items()}
    if not any(isinstance(v, float) and not math.isfinite(v) for v in data.values()) and data != {"n": 1.0}:
        with pytest.raises(ConfigError, match=re.escape(f"sec.{message}")):
            build(Constrained, data, "sec")
    assert Constrained(maybe=None).maybe is None


def test_the_schema_carries_the_ranges_and_defaults():
    s = json_schema(Constrained)
    props = s["properties"]
    assert props["rate"] == {"type": "number", "exclusiveMinimum": 0, "maximum": 100, "default": 1.0}
    assert props["n"]["minimum"] == 1 and props["n"]["type"] == "integer"
    assert props["pair"]["items"]["minimum"] == 0 and props["pair"]["minItems"] == props["pair"]["maxItems"] == 2
    assert s["additionalProperties"] is False


def _yaml12(v):
    """What an editor's YAML 1.2 parser reads: 9.0e5 is a number (PyYAML's 1.1 reads a string; the loader converts)."""
    if isinstance(v, dict):
        return {k: _yaml12(x) for k, x in v.items()}
    if isinstance(v, list):
        return [_yaml12(x) for x in v]
    if isinstance(v, str) and re.fullmatch(r"[-+]?(\d+\.?\d*|\.\d+)[eE][-+]?\d+", v):
        return float(v)
    return v


def test_hil_run_schema_accepts_every_shipped_experiment_and_refuses_bad_values(capsys):
    import json

    import jsonschema
    import yaml

    from hybrid_hil.hil.cli import main
    from hybrid_hil.hil.experiment import experiment_text, shipped_experiments
    assert main(["run", "--schema"]) == 0
    schema = json.loads(capsys.readouterr().out)
    jsonschema.Draft202012Validator.check_schema(schema)
    for name in shipped_experiments():
        jsonschema.validate(_yaml12(yaml.safe_load(experiment_text(name)[0])), schema)
    data = _yaml12(yaml.safe_load(experiment_text("fig7")[0]))
    for key, bad in (("rate_hz", 0), ("clock", "fast"), ("durations", 1)):
        with pytest.raises(jsonschema.ValidationError):
            jsonschema.validate({**data, key: bad}, schema)
