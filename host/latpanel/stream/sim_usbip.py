"""Finding the USB/IP servers of running `latpanel sim --usbip` processes, for --port auto and
`latpanel ports`: a simulated USB board is found where a plugged-in one would be, without the
user giving its address.

A process of this user whose command line is `latpanel sim … --usbip …` is asked for its
listening TCP sockets (/proc/PID/fd's socket inodes against the LISTEN rows of /proc/net/tcp and
tcp6), so a server on a free port (`--usbip 127.0.0.1:0`) is found as well as one on 3240. The
same process may also listen for its live view (--view); the caller's OP_REQ_DEVLIST tells the two
apart (an HTTP server is no USB/IP server: discovery drops it).
"""
from __future__ import annotations

import ipaddress

LISTEN = "0A"  # include/net/tcp_states.h TCP_LISTEN, as /proc/net/tcp prints it


def _listening() -> dict[int, tuple[str, int]]:
    """socket inode -> (host, port) of every listening TCP socket of this network namespace."""
    out: dict[int, tuple[str, int]] = {}
    for name, size in (("tcp", 4), ("tcp6", 16)):
        try:
            with open(f"/proc/net/{name}", encoding="ascii") as f:
                rows = f.read().splitlines()[1:]
        except OSError:
            continue
        for row in rows:
            cols = row.split()
            if len(cols) < 10 or cols[3] != LISTEN:
                continue
            address, port = cols[1].split(":")
            raw = bytes.fromhex(address)
            # the kernel prints each 32-bit word in host order (little-endian here)
            raw = b"".join(raw[k:k + 4][::-1] for k in range(0, len(raw), 4))
            host = ipaddress.ip_address(raw[:size])
            if isinstance(host, ipaddress.IPv6Address) and host.ipv4_mapped:
                host = host.ipv4_mapped
            if host.is_unspecified:
                host = ipaddress.ip_address("127.0.0.1" if size == 4 else "::1")
            out[int(cols[9])] = (str(host), int(port, 16))
    return out


def sim_usbip_servers() -> list[str]:
    """"HOST:PORT" ("[HOST]:PORT" for IPv6) of every TCP socket a `latpanel sim --usbip` process
    of this user listens on, in pid order."""
    from .discovery import sim_processes

    listening = None
    found: list[str] = []
    for _pid, argv, fds in sim_processes():
        if not any(a == "--usbip" or a.startswith("--usbip=") for a in argv):
            continue
        if listening is None:
            listening = _listening()
        for _fd, target in fds:
            inode = int(target[8:-1]) if target.startswith("socket:[") else None
            if inode in listening:
                host, port = listening[inode]
                name = f"[{host}]:{port}" if ":" in host else f"{host}:{port}"
                if name not in found:
                    found.append(name)
    return found
