"""Opening a python-can bus from CLI flags, an experiment's bus section, or python-can's own configuration.

Flags are named as python-can names them (``-i/--interface``, ``-c/--channel``,
``-b/--bitrate``, ``--fd``).  Which bus a command uses (``choose_bus``), first
match wins:

1. any bus flag on the command line (``-i``, ``-c``, ``-b``, ``--fd``,
   ``--bus-option``): that bus; what the flags leave out python-can fills
   from its configuration (below), as ``can.Bus()`` always does;
2. the experiment file's ``bus:`` section, where it names an ``interface``;
3. python-can's own configuration, read with ``can.util.load_config()``, where
   it names an ``interface``: ``can.rc``, then the environment (``CAN_CONFIG``
   as a JSON object, overridden key by key by ``CAN_INTERFACE``,
   ``CAN_CHANNEL``, ``CAN_BITRATE``), then the ``[default]`` section of the
   config files, on Linux and macOS ``~/can.conf``, ``/etc/can.conf``,
   ``~/.can``, ``~/.canrc`` (later files override earlier ones), on Windows
   ``~/can.conf``, ``can.ini``, ``%APPDATA%/can.ini``;
4. none: ``hil run`` and ``hil calibrate`` use the embedded simulated rig,
   ``hil sim`` refuses (a standalone node needs a bus).

A channel without an interface (``CAN_CHANNEL`` alone) selects nothing.  When
a bus comes from 2 or 3, the commands say on stderr which one and from where,
so nobody drives a real arm, or simulates, by surprise.
"""
from __future__ import annotations

import argparse
import os
from dataclasses import dataclass
from typing import Any, Mapping

import can
import can.util

from hybrid_hil.drivers.errors import HilError


class BusOpenError(HilError, RuntimeError):
    """The bus could not be opened; the message says why in one line."""


def add_bus_arguments(parser: argparse.ArgumentParser) -> None:
    group = parser.add_argument_group(
        "CAN bus (python-can)",
        "Without any of these: the experiment's bus section, else python-can's own configuration "
        "(CAN_INTERFACE/CAN_CHANNEL/CAN_BITRATE/CAN_CONFIG, or the [default] section of ~/can.conf, "
        "/etc/can.conf, ~/.can, ~/.canrc) where it names an interface, else the embedded simulated rig; "
        "a bus not given here is named on stderr.")
    group.add_argument("-i", "--interface", help="python-can interface: socketcan, virtual, udp_multicast, pcan, kvaser, ...")
    group.add_argument("-c", "--channel", help="channel, e.g. can0, vcan0, or a udp_multicast group")
    group.add_argument("-b", "--bitrate", type=int, help="bitrate in bit/s, e.g. 1000000")
    group.add_argument("--fd", action="store_true", default=None, help="open the bus in CAN FD mode")
    group.add_argument("--bus-option", action="append", default=[], metavar="KEY=VALUE",
                       help="extra python-can bus argument (repeatable), e.g. receive_own_messages=false")


def _parse_value(text: str) -> Any:
    low = text.lower()
    if low in ("true", "false"):
        return low == "true"
    for conv in (int, float):
        try:
            return conv(text)
        except ValueError:
            pass
    return text


def bus_kwargs_from_args(args: argparse.Namespace) -> dict[str, Any] | None:
    """python-can keyword arguments from the flags, or None when no bus flag was given."""
    kwargs: dict[str, Any] = {}
    for key in ("interface", "channel", "bitrate", "fd"):
        value = getattr(args, key, None)
        if value is not None:
            kwargs[key] = value
    for item in getattr(args, "bus_option", []) or []:
        if "=" not in item:
            raise BusOpenError(f"--bus-option {item!r}: expected KEY=VALUE")
        key, value = item.split("=", 1)
        kwargs[key.strip()] = _parse_value(value.strip())
    return kwargs or None


def open_bus(section: Mapping[str, Any] | None = None, **overrides: Any) -> can.BusABC:
    """Open a bus from a config section (keys as python-can's) updated by `overrides`.

    Keys whose value is None are dropped, so python-can's config file and
    environment fill them.  Any failure becomes one BusOpenError line.
    """
    kwargs: dict[str, Any] = {}
    for source in (section or {}), overrides:
        for key, value in source.items():
            if key == "options" and isinstance(value, Mapping):
                kwargs.update(value)
            elif value is not None:
                kwargs[key] = value
    if kwargs.get("fd") is False:
        kwargs.pop("fd")
    where = ", ".join(f"{k}={v}" for k, v in kwargs.items()) or "python-can defaults"
    try:
        return can.Bus(**kwargs)
    except (can.CanError, OSError, ValueError, TypeError, ImportError, NotImplementedError) as exc:
        reason = str(exc).strip().splitlines()[0] if str(exc).strip() else type(exc).__name__
        raise BusOpenError(f"cannot open CAN bus ({where}): {reason}") from None


ENV_KEYS = ("CAN_INTERFACE", "CAN_CHANNEL", "CAN_BITRATE", "CAN_CONFIG")


def _config_files() -> list[str]:
    """python-can's config files that exist here, in the order it reads them."""
    return [p for p in (os.path.expanduser(f) for f in can.util.CONFIG_FILES) if os.path.isfile(p)]


def python_can_config() -> tuple[dict[str, Any], str]:
    """(the bus python-can's own configuration names, where from) or ({}, note) when it names no interface.

    Read with python-can's ``can.util.load_config()`` (so exactly what ``can.Bus()``
    would use); the second item says which sources supplied it, or why nothing
    is selected ("" when python-can is not configured at all).
    """
    env = [k for k in ENV_KEYS if os.environ.get(k)]
    files = _config_files()
    try:
        raw_env = can.util.load_environment_config()
    except ValueError as exc:   # CAN_CONFIG is not JSON
        raise BusOpenError(f"CAN_CONFIG: not a JSON object ({str(exc).splitlines()[0]})") from None
    raw_file = can.util.load_file_config()
    rc = dict(getattr(can, "rc", {}) or {})
    named = [] if not rc else ["can.rc"]
    named += [f"{k}={os.environ[k]}" for k in env]
    named += [f"config file {', '.join(files)}"] if raw_file else []
    where = "; ".join(named)
    interface = rc.get("interface") or rc.get("bustype") or raw_env.get("interface") or raw_file.get("interface") \
        or raw_file.get("bustype")
    if not interface:
        if rc or raw_env or raw_file:
            return {}, f"python-can's configuration ({where}) names no interface: no bus selected"
        return {}, ""
    try:
        config = dict(can.util.load_config())
    except (can.CanInterfaceNotImplementedError, ValueError, TypeError) as exc:
        raise BusOpenError(f"python-can's configuration ({where}): {str(exc).splitlines()[0]}") from None
    return {k: v for k, v in config.items() if v is not None}, f"python-can's configuration ({where})"


@dataclass(frozen=True)
class BusChoice:
    """Which bus a command uses, and where that came from."""

    kwargs: dict[str, Any] | None
    """python-can keyword arguments, or None: no bus named anywhere."""
    origin: str
    """"command line", "experiment file", "python-can's configuration (...)", or "" (nothing named)."""
    note: str = ""
    """Something worth saying although it selected nothing (a channel without an interface)."""

    def describe(self) -> str:
        return ", ".join(f"{k}={v}" for k, v in (self.kwargs or {}).items())

    def announcement(self, fallback: str) -> str:
        """The stderr line for a bus not chosen on the command line ("" when there is nothing to say).

        `fallback` names what runs when no bus is chosen (e.g. "the embedded simulated rig")."""
        if self.origin == "command line":
            return ""
        if self.kwargs is not None:
            return f"no -i/-c given: using the CAN bus {self.describe()} from {self.origin}"
        if self.note:
            return f"{self.note}; using {fallback}"
        return ""


def choose_bus(args: argparse.Namespace | None, section: Mapping[str, Any] | None = None) -> BusChoice:
    """The bus for a command: flags, then the experiment's bus section, then python-can's configuration."""
    kwargs = bus_kwargs_from_args(args) if args is not None else None
    fd = bool(kwargs and kwargs.get("fd"))
    if kwargs is not None and set(kwargs) - {"fd"}:
        return BusChoice(kwargs, "command line")
    if fd:      # --fd alone picks no bus: it says the bus (whichever is chosen below) is CAN FD
        choice = choose_bus(None, section)
        return BusChoice(dict(choice.kwargs, fd=True) if choice.kwargs is not None else None,
                         choice.origin, choice.note)
    if section and section.get("interface"):
        kw = {k: section[k] for k in ("interface", "channel", "bitrate") if section.get(k) is not None}
        if section.get("fd"):
            kw["fd"] = True
        kw.update(section.get("options") or {})
        return BusChoice(kw, "experiment file")
    config, where = python_can_config()
    if config:
        return BusChoice(config, where)
    return BusChoice(None, "", where)


def ignored_config_note() -> str:
    """What python-can's configuration would have selected (for a command told to ignore it)."""
    config, where = python_can_config()
    return f"{', '.join(f'{k}={v}' for k, v in config.items())} from {where}" if config else ""
