"""Review (session 4): ``--set`` key paths that index into a list (drivers/config.apply_override)."""
from __future__ import annotations

import pytest

from hybrid_hil.drivers.config import ConfigError, apply_override, key_path


def _data():
    return {"trajectory": {"force": [{"kind": "step", "before": 10.0, "after": 20.0, "at": 1.0},
                                     {"kind": "constant", "value": 0.0}]},
            "limits": {"workspace_x": [0.0, 1.5]}}


@pytest.mark.parametrize("key", ["trajectory.force.0.after", "trajectory.force[0].after"])
def test_set_indexes_into_a_list(key):
    data = _data()
    apply_override(data, f"{key}=3")
    assert data["trajectory"]["force"][0] == {"kind": "step", "before": 10.0, "after": 3, "at": 1.0}
    assert data["trajectory"]["force"][1] == {"kind": "constant", "value": 0.0}


def test_set_replaces_one_list_entry():
    data = _data()
    apply_override(data, "limits.workspace_x.1=1.2")
    apply_override(data, "trajectory.force[1]={kind: constant, value: 4.0}")
    assert data["limits"]["workspace_x"] == [0.0, 1.2]
    assert data["trajectory"]["force"][1] == {"kind": "constant", "value": 4.0}


@pytest.mark.parametrize("assignment, message", [
    ("trajectory.force.2.after=3", "--set trajectory.force.2.after: trajectory.force has 2 entries (index 0..1), no 2"),
    ("trajectory.force.-1.after=3", "--set trajectory.force.-1.after: trajectory.force is a list: index it with 0..1, not '-1'"),
    ("trajectory.force.first.after=3", "--set trajectory.force.first.after: trajectory.force is a list: index it with 0..1, not 'first'"),
    ("trajectory.force.0.after.x=3", "--set trajectory.force.0.after.x: trajectory.force.0.after is not a mapping or a list"),
    ("trajectory.force[0]x=3", "--set trajectory.force[0]x: trajectory.force is a list: index it with 0..1, not '0x'"),
])
def test_bad_index_is_one_line_naming_it(assignment, message):
    with pytest.raises(ConfigError) as info:
        apply_override(_data(), assignment)
    assert str(info.value) == message


def test_key_path_forms():
    assert key_path("a.b[0].c") == ["a", "b", "0", "c"]
    assert key_path("a.b.0.c") == ["a", "b", "0", "c"]
    assert key_path("a[1][2]") == ["a", "1", "2"]
    with pytest.raises(ConfigError, match="empty key in path"):
        apply_override({}, "a..b=1")


def test_empty_list_has_nothing_to_index():
    with pytest.raises(ConfigError, match=r"^--set a.0: a is an empty list: no entry to set$"):
        apply_override({"a": []}, "a.0=1")


def test_a_config_path_that_never_ends_is_refused_not_read_for_ever():
    """`hil run --calibration /dev/zero` read for ever, its memory growing (any endless device or pipe)."""
    import os
    from hybrid_hil.drivers.config import MAX_FILE_BYTES, read_text
    if not os.path.exists("/dev/zero"):
        pytest.skip("no /dev/zero")
    with pytest.raises(ConfigError) as info:
        read_text("/dev/zero", name="zero.yaml")
    assert str(info.value) == f"zero.yaml: more than {MAX_FILE_BYTES // 2**20} MiB: not a config file"


def test_read_text_of_a_small_file_is_unchanged(tmp_path):
    from hybrid_hil.drivers.config import read_text
    p = tmp_path / "a.yaml"
    p.write_text("a: ü\n", encoding="utf-8")
    assert read_text(p) == "a: ü\n"
    p.write_bytes(b"a: \xff\n")
    with pytest.raises(ConfigError, match=r"not UTF-8 text \(byte 3: invalid start byte\)"):
        read_text(p)
