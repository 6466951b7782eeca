"""The layers import downwards only, with no circle (issue 18).

hil/ (application, CLI) -> sim_node/ and logs/ -> drivers/ (contract, codecs,
drivers, calibration, device facts).  The test reads every module's imports
with ``ast`` (top-level and function-level alike: a lazy import is still a
dependency) and checks:

- no import in drivers/ names sim_node, logs or hil;
- none in sim_node/ or logs/ names hil;
- no import circle between modules;
- the four folders are imported only as ``hybrid_hil.<folder>``, never bare.

Each check lists every violation, so a failure says what to move.
"""
from __future__ import annotations

import ast
from pathlib import Path

import pytest

ROOT = Path(__file__).resolve().parents[1]
LAYERS = ("hil", "drivers", "sim_node", "logs")
FORBIDDEN = {"drivers": {"sim_node", "logs", "hil"}, "sim_node": {"hil"}, "logs": {"hil"}, "hil": set()}

# Files another change is fixing at the same time.  Listed, not hidden: test_known_exceptions_still_needed
# fails once they are clean.  (logs/replay.py left the list: its experiment tools come in from hil/replay.py.)
PENDING: set[str] = set()


def _modules() -> dict[str, Path]:
    """module name (hybrid_hil.hil.run) -> file."""
    out = {}
    for layer in LAYERS:
        for path in sorted((ROOT / layer).rglob("*.py")):
            rel = path.relative_to(ROOT).with_suffix("")
            parts = list(rel.parts)
            if parts[-1] == "__init__":
                parts.pop()
            out[".".join(["hybrid_hil", *parts])] = path
    return out


MODULES = _modules()


def _imports(path: Path, text: str | None = None) -> list[tuple[int, str]]:
    """(line, absolute module name) of every import in the file (or in `text`, read as that file)."""
    tree = ast.parse(path.read_text(encoding="utf-8") if text is None else text, str(path))
    package = ".".join(["hybrid_hil", *path.relative_to(ROOT).parent.parts])
    out = []
    for node in ast.walk(tree):
        if isinstance(node, ast.Import):
            out += [(node.lineno, a.name) for a in node.names]
        elif isinstance(node, ast.ImportFrom):
            if node.level:
                base = package.rsplit(".", node.level - 1)[0] if node.level > 1 else package
                mod = f"{base}.{node.module}" if node.module else base
            else:
                mod = node.module or ""
            out.append((node.lineno, mod))
            # from hybrid_hil.drivers import calibration: the submodule is the dependency
            out += [(node.lineno, f"{mod}.{a.name}") for a in node.names if f"{mod}.{a.name}" in MODULES]
    return out


def _layer(module: str) -> str | None:
    parts = module.split(".")
    return parts[1] if len(parts) > 1 and parts[0] == "hybrid_hil" and parts[1] in LAYERS else None


def _rel(path: Path) -> str:
    return str(path.relative_to(ROOT))


def _upward_imports() -> list[str]:
    bad = []
    for module, path in MODULES.items():
        here = _layer(module)
        for line, name in _imports(path):
            if _layer(name) in FORBIDDEN[here]:
                bad.append(f"{_rel(path)}:{line}: {here}/ imports {name}")
    return bad


def test_imports_point_down_only():
    bad = [b for b in _upward_imports() if b.split(":")[0] not in PENDING]
    assert not bad, "imports pointing up a layer:\n" + "\n".join(bad)


def test_known_exceptions_still_needed():
    """A file listed in PENDING that has become clean must leave the list (so it stays clean)."""
    still = {b.split(":")[0] for b in _upward_imports()}
    assert PENDING <= still, f"clean now, remove from PENDING: {sorted(PENDING - still)}"


def test_no_bare_top_level_imports():
    bad = []
    for module, path in MODULES.items():
        for line, name in _imports(path):
            if name.split(".")[0] in LAYERS:
                bad.append(f"{_rel(path)}:{line}: import {name} (use hybrid_hil.{name})")
    assert not bad, "\n".join(bad)


def _graph() -> dict[str, set[str]]:
    graph = {}
    for module, path in MODULES.items():
        deps = set()
        for _, name in _imports(path):
            # a name imported from a package module: the longest module prefix is the dependency
            parts = name.split(".")
            for k in range(len(parts), 1, -1):
                cand = ".".join(parts[:k])
                if cand in MODULES:
                    if cand != module:
                        deps.add(cand)
                    break
        graph[module] = deps
    return graph


def _cycles(graph: dict[str, set[str]]) -> list[list[str]]:
    """Strongly connected components of more than one module (Tarjan)."""
    index, low, stack, on, out = {}, {}, [], set(), []
    counter = [0]

    def visit(v: str) -> None:
        index[v] = low[v] = counter[0]
        counter[0] += 1
        stack.append(v)
        on.add(v)
        for w in sorted(graph[v]):
            if w not in index:
                visit(w)
                low[v] = min(low[v], low[w])
            elif w in on:
                low[v] = min(low[v], index[w])
        if low[v] == index[v]:
            comp = []
            while True:
                w = stack.pop()
                on.discard(w)
                comp.append(w)
                if w == v:
                    break
            if len(comp) > 1:
                out.append(sorted(comp))

    for v in sorted(graph):
        if v not in index:
            visit(v)
    return out


def test_no_import_circle():
    graph = _graph()
    pending = {m for m, p in MODULES.items() if _rel(p) in PENDING}
    cycles = [c for c in _cycles(graph) if not set(c) & pending]
    assert not cycles, "import circles:\n" + "\n".join(" <-> ".join(c) for c in cycles)


@pytest.mark.parametrize("text, expect", [
    ("from hybrid_hil.hil.loop import X\n", "hybrid_hil.hil.loop"),
    ("import hybrid_hil.sim_node.plant\n", "hybrid_hil.sim_node.plant"),
])
def test_the_walker_sees_imports(text, expect):
    """The checks above are only as good as the walker: it must see both import forms, nested too."""
    names = [n for _, n in _imports(ROOT / "drivers" / "arm.py", "def f():\n    " + text)]
    assert expect in names
    assert any(_layer(n) in FORBIDDEN["drivers"] for n in names)


def test_relative_imports_resolve():
    names = [n for _, n in _imports(ROOT / "logs" / "taps.py", "from ..hil import run\nfrom . import reader\n")]
    assert "hybrid_hil.hil" in names and "hybrid_hil.logs" in names


def test_the_cycle_finder_finds_a_circle():
    assert _cycles({"a": {"b"}, "b": {"c"}, "c": {"a"}, "d": {"a"}}) == [["a", "b", "c"]]
