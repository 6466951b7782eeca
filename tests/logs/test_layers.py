"""logs/ is the recording layer: it imports drivers/ at most, never sim_node/ or hil/ (issue 18)."""
from __future__ import annotations

import ast
from pathlib import Path

LOGS = Path(__file__).resolve().parents[2] / "logs"


def _imports(path: Path) -> set[str]:
    out: set[str] = set()
    for node in ast.walk(ast.parse(path.read_text(), str(path))):
        if isinstance(node, ast.Import):
            out.update(a.name for a in node.names)
        elif isinstance(node, ast.ImportFrom) and node.module and node.level == 0:
            out.add(node.module)
    return out


def test_logs_imports_point_down_only():
    bad = {f"{p.name}: {m}" for p in LOGS.glob("*.py") for m in _imports(p)
           if m.startswith(("hybrid_hil.hil", "hybrid_hil.sim_node", "hil.", "sim_node."))}
    assert not bad, sorted(bad)


def test_the_format_is_defined_once():
    """Only logs/mcap_format.py spells the magic and the record layouts."""
    for p in LOGS.glob("*.py"):
        if p.name == "mcap_format.py":
            continue
        text = p.read_text()
        assert "MCAP0" not in text, p.name
        assert '"<BQHIQQ"' not in text and '"<BQQQQI"' not in text, p.name
