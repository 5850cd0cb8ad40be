"""Which sockets a process holds, read from /proc (Linux): to check that middleware traffic
stays where the project's configuration says (loopback by default).

Addresses are as ``/proc/net/{tcp,udp}[6]`` write them: hex ``ip:port``, the IPv4 address
little-endian (127.0.0.1 is ``0100007F``). No dependency beyond the standard library.
"""

from __future__ import annotations

import os

LOOPBACK_HEX = "0100007F"
"""127.0.0.1 as /proc/net/udp and /proc/net/tcp write it."""


def sockets_of(pid: int, tables: tuple[str, ...] = ("tcp", "tcp6", "udp", "udp6")) -> dict[str, list[tuple[str, str]]]:
    """Per table (``tcp``, ``udp``...), the (local, remote) addresses of the sockets of ``pid``."""
    inodes = set()
    for fd in os.listdir(f"/proc/{pid}/fd"):
        try:
            target = os.readlink(f"/proc/{pid}/fd/{fd}")
        except OSError:
            continue
        if target.startswith("socket:["):
            inodes.add(target[8:-1])
    found: dict[str, list[tuple[str, str]]] = {}
    for table in tables:
        with open(f"/proc/{pid}/net/{table}") as f:
            for line in f.readlines()[1:]:
                cols = line.split()
                if cols[9] in inodes:
                    found.setdefault(table, []).append((cols[1], cols[2]))
    return found


def udp_local_addresses(pid: int) -> list[str]:
    """Local addresses of the UDP (v4 and v6) sockets of ``pid``."""
    return [local for rows in sockets_of(pid, ("udp", "udp6")).values() for local, _ in rows]
