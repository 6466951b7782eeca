import os

from hypothesis import HealthCheck, settings

# CI and the VM are slow and noisy: no per-example deadlines, modest example counts.
settings.register_profile("ci", deadline=None, max_examples=60, suppress_health_check=[HealthCheck.too_slow])
settings.register_profile("dev", deadline=None, max_examples=100, suppress_health_check=[HealthCheck.too_slow])
settings.load_profile(os.environ.get("HYPOTHESIS_PROFILE", "ci"))


import pytest


@pytest.fixture(autouse=True)
def _no_python_can_config_of_this_machine(monkeypatch):
    """python-can's own configuration (CAN_* variables, ~/can.conf, /etc/can.conf, ~/.can, ~/.canrc) selects a
    bus when no -i/-c is given: keep the developer's configuration out of the tests (tests that need one set it)."""
    import can.util
    for key in ("CAN_INTERFACE", "CAN_CHANNEL", "CAN_BITRATE", "CAN_CONFIG"):
        monkeypatch.delenv(key, raising=False)
    monkeypatch.setattr(can.util, "CONFIG_FILES", [])
