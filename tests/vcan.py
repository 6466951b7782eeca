"""The SocketCAN test files' common guard: they run inside ../shared/vcan/run-in-vm (see .ci/run)."""
import os

import pytest


def require_vcan() -> None:
    """Skip the calling test module where there is no vcan0 (this kernel has no CAN), with the reason;
    fail instead where HIL_REQUIRE_VCAN is set (inside the VM, a missing vcan0 is a broken set-up)."""
    if os.path.exists("/sys/class/net/vcan0"):
        return
    if os.environ.get("HIL_REQUIRE_VCAN"):
        raise RuntimeError("HIL_REQUIRE_VCAN is set but there is no vcan0")
    pytest.skip("no SocketCAN vcan0 here (this kernel has no CAN); .ci/run runs these in the vcan VM",
                allow_module_level=True)
