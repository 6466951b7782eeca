"""What ``hil run``, ``hil sim`` and ``hil calibrate`` share: the bus choice, said on stderr, and the live view.

``select_bus``: drivers/bus.py's ``choose_bus`` (flags, then the experiment's bus section, then
python-can's own configuration) with ``--embedded`` / ``--sim`` and the stderr line that says which
bus is used whenever it was not given with -i/-c.  ``start_live``: ``--live [PORT]``, the Foxglove
WebSocket view (logs/live.py) attached to a recorder as its sink.
"""
from __future__ import annotations

import sys

from hybrid_hil.drivers.bus import bus_kwargs_from_args, choose_bus, ignored_config_note


def select_bus(args, section=None, fallback: str = "the embedded simulated rig",
               opt_out: str = "--embedded") -> dict | None:
    """The bus of `hil run` / `hil calibrate` (drivers/bus.py: flags, experiment, python-can's config), or
    None for the embedded rig; says on stderr where a bus not given with -i/-c came from."""
    import dataclasses
    if dataclasses.is_dataclass(section):
        section = dataclasses.asdict(section)
    if getattr(args, "embedded", False):
        if set(bus_kwargs_from_args(args) or {}) - {"fd"}:
            from hybrid_hil.drivers.errors import UsageError
            raise UsageError("--embedded runs the embedded simulated rig: it takes no -i/-c/-b/--bus-option")
        ignored = ignored_config_note() or (f"interface={section['interface']} from the experiment file"
                                            if section and section.get("interface") else "")
        if ignored:
            print(f"hil: --embedded: not using the CAN bus {ignored}; using {fallback}", file=sys.stderr)
        return None
    choice = choose_bus(args, section)
    line = choice.announcement(fallback)
    given = {k: section[k] for k in ("channel", "bitrate", "options") if section and section.get(k)}
    if choice.kwargs is None and given and not section.get("interface"):   # (an interface forgotten: say so)
        shown = ", ".join(f"{k}={v}" if k != "options" else "options" for k, v in given.items())
        print(f"hil: the experiment's bus section ({shown}) names no interface: no bus selected; "
              f"using {fallback}", file=sys.stderr)
    if line:
        hint = f" ({opt_out} runs {fallback} instead)" if choice.kwargs is not None else ""
        print(f"hil: {line}{hint}", file=sys.stderr)
    return choice.kwargs


def start_live(args, recorder):
    """`--live [PORT]`: the Foxglove WebSocket live view as a sink of `recorder` (logs/live.py), or None."""
    port = getattr(args, "live", None)
    if port is None:
        return None
    from hybrid_hil.logs.live import FoxgloveLive
    rate = getattr(args, "live_rate", 0.0) or 0.0
    if not (rate >= 0.0):
        from hybrid_hil.drivers.errors import UsageError
        raise UsageError(f"--live-rate: must be >= 0 messages a second, got {rate:g}")
    live = FoxgloveLive(getattr(args, "live_host", "127.0.0.1"), port, max_rate_hz=rate)
    recorder.add_sink(live)
    print(f"hil: live view on {live.url} (Foxglove: Open connection -> Foxglove WebSocket; "
          f"layout: {live_layout_path()})", file=sys.stderr, flush=True)
    return live


def live_layout_path() -> str:
    from importlib import resources
    return str(resources.files("hybrid_hil.logs").joinpath("foxglove_layout.json"))
