"""hybrid-hil: hybrid position/force control over CAN."""
__version__ = "0.1.0"

PENDING_SIGNALS: list[str] = []
"""Signals that reached ``hil`` before the command installed its own handlers (hil/cli.py's early SIGINT
handler).  CPython can swallow the KeyboardInterrupt such a signal raises (inside an import's lock
callback: "Exception ignored in ..."), so the signal is also remembered here, and the command's
``install_signal_handlers`` (hil/loop.py) turns it into a stop request: a start-up safe stop."""
