"""Opening the serial port or pyserial URL (sim:// included) a command was given, with the
commands' one-line errors: a malformed URL or setting is the user's (UserError, exit 2), a port
that cannot be opened a failure (RuntimeFailure, exit 1)."""
from __future__ import annotations

from ..errors import RuntimeFailure, UserError


def open_port(port: str, baud: int, *, timeout: float, write_timeout: float):
    import serial

    from ..sim import serial_url  # noqa: F401  (registers sim://)

    try:
        return serial.serial_for_url(port, baudrate=baud, timeout=timeout, write_timeout=write_timeout)
    except ValueError as exc:
        raise UserError(f"--port {port}: {exc}") from None
    except (serial.SerialException, OSError) as exc:
        raise RuntimeFailure(f"cannot open {port}: {exc}") from None
