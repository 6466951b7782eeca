"""Opening a python-can bus from a config section or from CLI flags.

Flags are named as python-can names them (``-i/--interface``, ``-c/--channel``,
``-b/--bitrate``, ``--fd``).  Whatever is not given is left to python-can, so
its own config file (``~/can.ini``, ``~/.canrc``, ``can.ini``) and environment
variables (``CAN_INTERFACE``, ``CAN_CHANNEL``, ``CAN_BITRATE``, ``CAN_CONFIG``)
apply as they do for python-can's own tools.
"""
from __future__ import annotations

import argparse
from typing import Any, Mapping

import can

from hybrid_hil.drivers.errors import HilError


class BusOpenError(HilError, RuntimeError):
    """The bus could not be opened; the message says why in one line."""


def add_bus_arguments(parser: argparse.ArgumentParser) -> None:
    group = parser.add_argument_group("CAN bus (python-can)")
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
