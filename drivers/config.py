"""Typed configuration: YAML in, frozen dataclasses out, errors that name the key path.

Every parameter has its typed default in exactly one place: the frozen
dataclass of the model that uses it (PlantParams beside the plant,
ControllerParams beside the controller, ...), and its constraints beside it,
declared once on the field's type:

    Kw: Annotated[float, Range(gt=0)] = 8e5
    drop_rate: Annotated[float, PROBABILITY] = 0.0

``check_fields(self)`` in the dataclass's ``__post_init__`` checks them
(whether it is built from YAML or in code); the ``__post_init__`` keeps only
the model's cross-field checks.  This module builds any such dataclass from a
mapping (checking names and types on the way), applies ``--set key.path=value``
overrides, and reads YAML files with bounded cost (``parse_yaml``: no
duplicate keys, bounded alias expansion and depth).  An error is one
``ConfigError`` line: ``<file>: <key.path>: <reason>``.  It sits in drivers/,
below the simulator and the application, which both load YAML through it.
"""
from __future__ import annotations

import copy
import dataclasses
import functools
import math
import numbers
import re
import reprlib
import types
from pathlib import Path
from typing import Annotated, Any, Literal, Mapping, Union, get_args, get_origin
from typing import get_type_hints as _typing_get_type_hints

import yaml

from hybrid_hil.drivers.errors import HilError


@functools.lru_cache(maxsize=None)
def get_type_hints(cls: type, include_extras: bool = False) -> dict[str, Any]:
    """``typing.get_type_hints`` once per class (the config classes do not change; ~30 us a call,
    and a study's validation builds every point's experiment).  The dict is shared: read it only."""
    return _typing_get_type_hints(cls, include_extras=include_extras)


class ConfigError(HilError, ValueError):
    """A configuration that cannot be used; the message names the key path and the reason."""


_MISSING = dataclasses.MISSING
INT_LIMIT = 2 ** 63
"""Integers in a config are 64-bit: a longer one is refused (numpy, the bus and the clocks take int64)."""
YAML_MAX_NODES = 100_000
"""A YAML file may expand (aliases followed) to at most this many nodes: an alias bomb is refused."""
YAML_MAX_DEPTH = 64
"""Nesting deeper than this is refused (no RecursionError from the loader or from us)."""

_short = reprlib.Repr()
_short.maxlevel, _short.maxlist, _short.maxtuple, _short.maxdict = 2, 4, 4, 4
_short.maxstring, _short.maxother, _short.maxlong = 30, 30, 30


def short_repr(value: Any) -> str:
    """repr() bounded in time and length, for error messages (never a whole expanded value)."""
    try:
        return _short.repr(value)
    except Exception:  # noqa: BLE001 - a message must not fail
        return f"<{type(value).__name__}>"


def _describe(value: Any) -> str:
    return f"{type(value).__name__} {short_repr(value)}"


# ------------------------------------------------------------------------------------------
# constraints declared on the field: Annotated[float, Range(ge=0)]
# ------------------------------------------------------------------------------------------
@dataclasses.dataclass(frozen=True)
class Range:
    """A field's allowed values: bounds (each optional), finiteness, and for a tuple its length.

    On a tuple field the bounds apply to every entry.  ``None`` passes when the
    field's type allows it.
    """

    ge: float | None = None
    gt: float | None = None
    le: float | None = None
    lt: float | None = None
    n: int | None = None
    """A tuple field: exactly this many entries."""

    def text(self, integer: bool = False) -> str:
        lo = (f"[{self.ge:g}" if self.ge is not None else f"({self.gt:g}" if self.gt is not None else None)
        hi = (f"{self.le:g}]" if self.le is not None else f"{self.lt:g})" if self.lt is not None else None)
        fin = "" if integer else "finite and "
        if lo and hi:
            return f"must be {'an integer' if integer else 'finite and'} in {lo}, {hi}"
        if lo:
            return f"must be {fin}{'>=' if self.ge is not None else '>'} {lo[1:]}"
        if hi:
            return f"must be {fin}{'<=' if self.le is not None else '<'} {hi[:-1]}"
        return "must be an integer" if integer else "must be finite"

    def ok(self, v: Any, integer: bool) -> bool:
        if isinstance(v, bool) or not isinstance(v, numbers.Real) or (integer and not isinstance(v, numbers.Integral)):
            return False
        if not integer and not math.isfinite(v):
            return False
        return ((self.ge is None or v >= self.ge) and (self.gt is None or v > self.gt)
                and (self.le is None or v <= self.le) and (self.lt is None or v < self.lt))


FINITE = Range()
"""Any finite number."""
NON_NEGATIVE = Range(ge=0)
POSITIVE = Range(gt=0)
PROBABILITY = Range(ge=0, le=1)


def _scalar_type(tp: Any) -> Any:
    """The number type a constraint applies to: int or float (inside tuple[...] and X | None)."""
    if get_origin(tp) in (Union, types.UnionType):
        tp = next(a for a in get_args(tp) if a is not type(None))
    if get_origin(tp) is tuple:
        tp = get_args(tp)[0]
    return tp


@functools.cache
def constraints(cls: type) -> tuple[tuple[str, Any, Range], ...]:
    """(field name, annotated type, Range) of every constrained field of dataclass `cls`."""
    hints = get_type_hints(cls, include_extras=True)
    out = []
    for f in dataclasses.fields(cls):
        tp = hints.get(f.name)
        if get_origin(tp) is Annotated:
            base, *meta = get_args(tp)
            out += [(f.name, base, m) for m in meta if isinstance(m, Range)]
    return tuple(out)


def check_fields(obj: Any) -> None:
    """Check every field of dataclass instance `obj` against its declared Range; ValueError names the field."""
    for name, base, rng in constraints(type(obj)):
        v = getattr(obj, name)
        if v is None and get_origin(base) in (Union, types.UnionType) and type(None) in get_args(base):
            continue
        integer = _scalar_type(base) is int
        if isinstance(v, (tuple, list)):
            if rng.n is not None and len(v) != rng.n:
                raise ValueError(f"{name}: needs {rng.n} values, got {len(v)}")
            if not all(rng.ok(x, integer) for x in v):
                raise ValueError(f"{name}: values {rng.text(integer)}, got {short_repr(v)}")
        elif not rng.ok(v, integer):
            raise ValueError(f"{name}: {rng.text(integer)}, got {short_repr(v)}")


def _convert(tp: Any, value: Any, path: str) -> Any:
    origin = get_origin(tp)
    if tp is Any:
        return value
    if origin is Literal:
        allowed = get_args(tp)
        if value not in allowed:
            raise ConfigError(f"{path}: {value!r} is not one of {', '.join(map(repr, allowed))}")
        return value
    if origin in (Union, types.UnionType):
        options = get_args(tp)
        if value is None and type(None) in options:
            return None
        candidates = [o for o in options if o is not type(None)]
        # tagged union of dataclasses: pick by the 'kind' key
        if all(dataclasses.is_dataclass(o) for o in candidates) and isinstance(value, Mapping):
            kinds = {}
            for o in candidates:
                kind_tp = get_type_hints(o).get("kind")
                for k in get_args(kind_tp) if get_origin(kind_tp) is Literal else ():
                    kinds[k] = o
            kind = value.get("kind")
            if not isinstance(kind, str) or kind not in kinds:
                raise ConfigError(f"{path}.kind: {kind!r} is not one of {', '.join(map(repr, kinds))}")
            return build(kinds[kind], value, path)
        errors = []
        for option in candidates:
            try:
                return _convert(option, value, path)
            except ConfigError as exc:
                errors.append(str(exc))
        raise ConfigError(errors[0] if len(errors) == 1
                          else f"{path}: {_describe(value)} matches none of the allowed types")
    if dataclasses.is_dataclass(tp):
        if isinstance(value, tp):
            return value
        if not isinstance(value, Mapping):
            raise ConfigError(f"{path}: expected a mapping, got {_describe(value)}")
        return build(tp, value, path)
    if origin is tuple:
        args = get_args(tp)
        if isinstance(value, (str, bytes)) or not isinstance(value, (list, tuple)):
            raise ConfigError(f"{path}: expected a list, got {_describe(value)}")
        if len(args) == 2 and args[1] is Ellipsis:
            return tuple(_convert(args[0], v, f"{path}[{i}]") for i, v in enumerate(value))
        if len(value) != len(args):
            raise ConfigError(f"{path}: expected {len(args)} values, got {len(value)}")
        return tuple(_convert(a, v, f"{path}[{i}]") for i, (a, v) in enumerate(zip(args, value)))
    if origin is dict:
        if not isinstance(value, Mapping):
            raise ConfigError(f"{path}: expected a mapping, got {_describe(value)}")
        kt, vt = get_args(tp) or (str, Any)
        return {_convert(kt, k, path): _convert(vt, v, f"{path}.{k}") for k, v in value.items()}
    if tp is bool:
        if not isinstance(value, bool):
            raise ConfigError(f"{path}: expected true or false, got {_describe(value)}")
        return value
    if tp is int:
        if isinstance(value, bool) or not isinstance(value, int):
            if isinstance(value, float) and value.is_integer():
                value = int(value)
            else:
                raise ConfigError(f"{path}: expected an integer, got {_describe(value)}")
        if not -INT_LIMIT <= value < INT_LIMIT:
            raise ConfigError(f"{path}: integer out of range (more than 64 bits)")
        return value
    if tp is float:
        if isinstance(value, str):
            try:
                value = float(value)  # YAML 1.1 reads 9e5 as a string
            except ValueError:
                raise ConfigError(f"{path}: expected a number, got {_describe(value)}") from None
        if isinstance(value, bool) or not isinstance(value, (int, float)):
            raise ConfigError(f"{path}: expected a number, got {_describe(value)}")
        try:
            value = float(value)
        except OverflowError:   # an integer of hundreds of digits
            raise ConfigError(f"{path}: number too large") from None
        if not math.isfinite(value):
            raise ConfigError(f"{path}: {value} is not a finite number")
        return value
    if tp is str:
        if not isinstance(value, str):
            raise ConfigError(f"{path}: expected a string, got {_describe(value)}")
        return value
    raise ConfigError(f"{path}: unsupported field type {tp!r}")


def build(cls: type, data: Mapping[str, Any] | None, path: str = "") -> Any:
    """Build dataclass `cls` from `data`, checking names, types and each __post_init__."""
    data = {} if data is None else data
    if not isinstance(data, Mapping):
        raise ConfigError(f"{path or '(top level)'}: expected a mapping, got {_describe(data)}")
    hints = get_type_hints(cls)
    fields = {f.name: f for f in dataclasses.fields(cls) if f.init}
    prefix = f"{path}." if path else ""
    for key in data:
        if key not in fields:
            shown = key if isinstance(key, str) and key.isprintable() and 0 < len(key) <= 40 else short_repr(key)
            raise ConfigError(f"{prefix}{shown}: unknown key (known: {', '.join(fields)})")
    kwargs = {}
    for name, f in fields.items():
        if name in data:
            kwargs[name] = _convert(hints[name], data[name], f"{prefix}{name}")
        elif f.default is _MISSING and f.default_factory is _MISSING:  # type: ignore[misc]
            raise ConfigError(f"{prefix}{name}: missing required key")
    try:
        return cls(**kwargs)
    except ConfigError:
        raise
    except (ValueError, TypeError) as exc:
        msg = str(exc).splitlines()[0] if str(exc) else type(exc).__name__
        raise ConfigError(f"{prefix}{msg}" if path else msg) from None


def _json_default(value: Any) -> Any:
    plain = to_plain(value)
    if isinstance(plain, float) and not math.isfinite(plain):
        return _MISSING
    return plain


def _schema(tp: Any, defs: dict[str, Any]) -> dict[str, Any]:
    """The JSON Schema of one field type, as build() reads it (Range constraints included)."""
    if get_origin(tp) is Annotated:
        base, *meta = get_args(tp)
        out = _schema(base, defs)
        for m in meta:
            if isinstance(m, Range):
                target = out["items"] if out.get("type") == "array" and "items" in out else out
                for key, bound in (("minimum", m.ge), ("exclusiveMinimum", m.gt), ("maximum", m.le),
                                   ("exclusiveMaximum", m.lt)):
                    if bound is not None:
                        target[key] = bound
                if m.n is not None and out.get("type") == "array":
                    out["minItems"] = out["maxItems"] = m.n
        return out
    origin = get_origin(tp)
    if tp is Any:
        return {}
    if origin is Literal:
        return {"enum": list(get_args(tp))}
    if origin in (Union, types.UnionType):
        return {"anyOf": [_schema(o, defs) for o in get_args(tp)]}
    if tp is type(None):
        return {"type": "null"}
    if dataclasses.is_dataclass(tp):
        name = tp.__name__
        if name not in defs:
            defs[name] = {}   # placeholder: recursion stops here
            hints = get_type_hints(tp, include_extras=True)
            props, required = {}, []
            for f in dataclasses.fields(tp):
                if not f.init:
                    continue
                prop = _schema(hints[f.name], defs)
                if f.default is not _MISSING:
                    d = _json_default(f.default)
                elif f.default_factory is not _MISSING:  # type: ignore[misc]
                    try:
                        d = _json_default(f.default_factory())  # type: ignore[misc]
                    except ValueError:     # a factory that refuses to default: the key is required
                        d = _MISSING
                        required.append(f.name)
                else:
                    d = _MISSING
                    required.append(f.name)
                if d is not _MISSING:
                    prop["default"] = d
                props[f.name] = prop
            defs[name] = {"type": "object", "description": (tp.__doc__ or "").strip().splitlines()[0],
                          "properties": props, "additionalProperties": False,
                          **({"required": required} if required else {})}
        return {"$ref": f"#/$defs/{name}"}
    if origin is tuple:
        args = get_args(tp)
        if len(args) == 2 and args[1] is Ellipsis:
            return {"type": "array", "items": _schema(args[0], defs)}
        return {"type": "array", "prefixItems": [_schema(a, defs) for a in args], "minItems": len(args),
                "maxItems": len(args)}
    if origin in (dict, Mapping) or tp is dict:
        args = get_args(tp)
        return {"type": "object", **({"additionalProperties": _schema(args[1], defs)} if args else {})}
    if origin is frozenset:
        return {"type": "array", "uniqueItems": True, "items": _schema(get_args(tp)[0], defs)}
    simple = {bool: {"type": "boolean"}, int: {"type": "integer", "minimum": -INT_LIMIT, "maximum": INT_LIMIT - 1},
              float: {"type": "number"}, str: {"type": "string"}}
    if tp in simple:
        return dict(simple[tp])
    return {}


def json_schema(cls: type, title: str | None = None) -> dict[str, Any]:
    """A JSON Schema (2020-12) of the YAML that build(cls, ...) accepts: types, enums, ranges, defaults.

    For editors (yaml-language-server's ``# yaml-language-server: $schema=...``); the loader
    stays the judge: cross-field checks (a ramp's t1 > t0, the bus load) are not in it.
    """
    defs: dict[str, Any] = {}
    root = _schema(cls, defs)
    top = defs.pop(cls.__name__)
    return {"$schema": "https://json-schema.org/draft/2020-12/schema", "title": title or cls.__name__,
            **{k: v for k, v in top.items()}, "$defs": defs} if root else {}


def to_plain(obj: Any) -> Any:
    """A dataclass tree as plain YAML-able data (tuples become lists)."""
    if dataclasses.is_dataclass(obj) and not isinstance(obj, type):
        return {f.name: to_plain(getattr(obj, f.name)) for f in dataclasses.fields(obj)}
    if isinstance(obj, (list, tuple)):
        return [to_plain(v) for v in obj]
    if isinstance(obj, dict):
        return {k: to_plain(v) for k, v in obj.items()}
    return obj


class _StrictLoader(yaml.SafeLoader):
    """SafeLoader that refuses a mapping with the same key twice (merge keys ``<<`` may still be overridden)
    and nesting deeper than YAML_MAX_DEPTH (checked while composing: the composer recurses per level)."""

    _depth = 0

    def compose_node(self, parent, index):
        self._depth += 1
        try:
            if self._depth > YAML_MAX_DEPTH:
                raise yaml.composer.ComposerError(None, None, f"nesting deeper than {YAML_MAX_DEPTH} levels",
                                                  self.peek_event().start_mark)
            return super().compose_node(parent, index)
        finally:
            self._depth -= 1

    def construct_mapping(self, node, deep=False):
        if isinstance(node, yaml.MappingNode):
            seen = set()
            for key_node, _ in node.value:
                if key_node.tag == "tag:yaml.org,2002:merge":
                    continue
                key = self.construct_object(key_node, deep=True)
                try:
                    dup = key in seen
                    seen.add(key)
                except TypeError:   # an unhashable key: the base class says so
                    continue
                if dup:
                    raise yaml.constructor.ConstructorError(
                        None, None, f"duplicate key {short_repr(key)}", key_node.start_mark)
        return super().construct_mapping(node, deep)


def _check_size(root: yaml.Node, source: str, error: type[Exception]) -> None:
    """Refuse a node graph that expands (aliases followed) beyond YAML_MAX_NODES or YAML_MAX_DEPTH.

    An alias is the same node object at several places: each node's expanded
    size is counted once (memoised), so this costs one pass over the file.
    """
    size: dict[int, int] = {}
    stack: list[tuple[yaml.Node, int, bool]] = [(root, 1, False)]
    while stack:
        node, depth, done = stack.pop()
        if depth > YAML_MAX_DEPTH:
            raise error(f"{source}: line {node.start_mark.line + 1}: nesting deeper than {YAML_MAX_DEPTH} levels")
        kids = ([c for kv in node.value for c in kv] if isinstance(node, yaml.MappingNode)
                else list(node.value) if isinstance(node, yaml.SequenceNode) else [])
        if done:
            size[id(node)] = 1 + sum(size[id(c)] for c in kids)
            if size[id(node)] > YAML_MAX_NODES:
                raise error(f"{source}: line {node.start_mark.line + 1}: expands to more than {YAML_MAX_NODES} "
                            f"values (aliases of aliases?)")
            continue
        if id(node) in size:
            continue
        stack.append((node, depth, True))
        stack += [(c, depth + 1, False) for c in kids if id(c) not in size]


_PARSED: dict[tuple[str, str], Any] = {}
_PARSED_MAX = 64


def load_yaml(text: str, source: str, error: type[Exception] = ConfigError) -> Any:
    """Any YAML document, strictly and in bounded time: ``error`` (one line naming the source) otherwise.

    A document parsed before (the same text) is not parsed again: the caller gets a deep copy of
    that parse (a study builds every point's experiment from the same files)."""
    key = (text, source)
    hit = _PARSED.get(key, _MISSING)
    if hit is not _MISSING:
        return copy.deepcopy(hit)
    data = _load_yaml(text, source, error)
    if len(_PARSED) >= _PARSED_MAX:
        _PARSED.clear()
    _PARSED[key] = data
    return copy.deepcopy(data)


def _load_yaml(text: str, source: str, error: type[Exception]) -> Any:
    loader = None
    try:
        loader = _StrictLoader(text)   # its reader refuses control characters at once
        node = loader.get_single_node()
        if node is None:
            return None
        _check_size(node, source, error)
        return loader.construct_document(node)
    except yaml.YAMLError as exc:
        mark = getattr(exc, "problem_mark", None)
        where = f": line {mark.line + 1}" if mark is not None else ""
        problem = getattr(exc, "problem", None) or str(exc).splitlines()[0]
        raise error(f"{source}{where}: invalid YAML: {' '.join(str(problem).split())}") from None
    except RecursionError:   # the composer recurses per level, before _check_size sees the depth
        raise error(f"{source}: nesting deeper than {YAML_MAX_DEPTH} levels") from None
    finally:
        if loader is not None:
            loader.dispose()


def parse_yaml(text: str, source: str, error: type[Exception] = ConfigError) -> dict[str, Any]:
    """A YAML file whose top level is a mapping (see load_yaml); {} for an empty one."""
    data = load_yaml(text, source, error)
    if data is None:
        return {}
    if not isinstance(data, dict):
        raise error(f"{source}: expected a mapping at the top level, got {_describe(data)}")
    return data


MAX_FILE_BYTES = 16 * 2**20
"""The largest config file read (a shipped one is a few kB): an endless device (/dev/zero) or a wrong
file is refused after this much, not read for ever."""


def read_text(path: str | Path, error: type[Exception] = ConfigError, name: str | None = None) -> str:
    """A config file's text (UTF-8): ``error`` "<file>: cannot read: <why>" otherwise."""
    where = name or str(path)
    try:
        with open(path, "rb") as f:
            raw = f.read(MAX_FILE_BYTES + 1)
        if len(raw) > MAX_FILE_BYTES:
            raise error(f"{where}: more than {MAX_FILE_BYTES // 2**20} MiB: not a config file")
        return raw.decode("utf-8").replace("\r\n", "\n").replace("\r", "\n")   # (as read_text's newlines)
    except UnicodeDecodeError as exc:
        raise error(f"{where}: not UTF-8 text (byte {exc.start}: {exc.reason})") from None
    except OSError as exc:
        raise error(f"{where}: cannot read: {exc.strerror or exc}") from None


_INDEX = re.compile(r"\[(\d*)\]")


def key_path(key: str) -> list[str]:
    """A ``--set`` key's parts: ``a.b.0.c`` and ``a.b[0].c`` (the form error lines print) alike."""
    return _INDEX.sub(r".\1", key.strip()).split(".")


def apply_override(data: dict[str, Any], assignment: str) -> None:
    """Apply one ``key.path=value`` (value parsed as YAML) to a raw config mapping, in place.

    A part of the path that meets a list indexes it: ``trajectory.force.0.after=3`` or
    ``trajectory.force[0].after=3`` (an index within the list the file gives; no append)."""
    if "=" not in assignment:
        raise ConfigError(f"--set {assignment!r}: expected KEY.PATH=VALUE")
    key, text = assignment.split("=", 1)
    parts = key_path(key)
    if not all(parts):
        raise ConfigError(f"--set {assignment!r}: empty key in path")
    try:
        value = load_yaml(text, f"--set {key}") if text.strip() else ""
    except ConfigError as exc:
        if "invalid YAML" not in str(exc):
            raise
        value = text
    node: Any = data
    for i, part in enumerate(parts):
        where = ".".join(parts[:i])
        if isinstance(node, list):
            if not (part.isdigit() and part.isascii()):
                raise ConfigError(f"--set {key}: {where} is a list: index it with 0..{len(node) - 1}, not {part!r}")
            if not node:
                raise ConfigError(f"--set {key}: {where} is an empty list: no entry to set")
            if int(part) >= len(node):
                raise ConfigError(f"--set {key}: {where} has {len(node)} entries (index 0..{len(node) - 1}), "
                                  f"no {int(part)}")
            part = int(part)
        elif not isinstance(node, dict):
            raise ConfigError(f"--set {key}: {where} is not a mapping or a list")
        if i == len(parts) - 1:
            node[part] = value
            return
        child = node[part] if isinstance(node, list) else node.get(part)
        if child is None:
            child = node[part] = {}
        node = child
