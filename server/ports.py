"""Whether a TCP port can be bound now: the one check behind `serve` and the live view."""

from __future__ import annotations

import socket


def port_problem(host: str, port: int) -> str | None:
    """Why a server could not bind ``host:port`` now (e.g. 'Address already in use'), or None.

    Binds with SO_REUSEADDR, as uvicorn and asyncio (viser) do, so a port in TIME_WAIT
    counts as free. Port 0 (any free port) is always possible.
    """
    if port == 0:
        return None
    try:
        infos = socket.getaddrinfo(host, port, type=socket.SOCK_STREAM)
    except socket.gaierror as exc:
        return f"cannot resolve {host!r}: {exc}"
    for family, kind, proto, _, address in infos:
        with socket.socket(family, kind, proto) as sock:
            sock.setsockopt(socket.SOL_SOCKET, socket.SO_REUSEADDR, 1)
            try:
                sock.bind(address)
            except OSError as exc:
                return exc.strerror or str(exc)
    return None
