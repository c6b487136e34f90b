"""Serial backend: coact-usm/1 and SRI M8128 drivers over pyserial, and the pty emulator."""

from __future__ import annotations

from ...errors import DeviceError


def open_serial_rig(rig):
    """Open the real rig's devices from the rig file's `connection` part."""
    raise DeviceError("the serial backend is not available in this build")
