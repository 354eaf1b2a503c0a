"""HOST[:PORT] as the commands take it (--view, --usbip, ports --usbip): one parser for all."""
from __future__ import annotations


def host_port(text: str, default_port: int, default_host: str = "127.0.0.1") -> tuple[str, int]:
    """"HOST", "HOST:PORT", ":PORT" or "[V6]:PORT" -> (host, port), an empty host being default_host
    and a missing port default_port; ValueError for anything else (a port outside 0..65535)."""
    host, port = text, None
    if text.startswith("["):  # [::1]:3240: the brackets keep the address's colons apart
        end = text.find("]")
        rest = text[end + 1:] if end > 0 else None
        if rest is None or (rest and not rest.startswith(":")):
            raise ValueError(f"not HOST[:PORT]: {text}")
        host, port = text[1:end], (rest[1:] if rest else None)
    elif text.count(":") == 1:
        host, port = text.split(":")
    number = default_port if port is None else int(port)  # ValueError for a port that is no number
    if not 0 <= number <= 65535:
        raise ValueError(f"port {number} out of range")
    return host or default_host, number
