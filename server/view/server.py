"""Start a viser server on exactly the requested port (viser itself drifts to the next free one)."""

from __future__ import annotations

import socket

import viser

from server.ports import port_problem

__all__ = ["ViewError", "ViewPortInUse", "port_is_free", "start_viser"]


class ViewError(RuntimeError):
    """The live view cannot start (the message says why)."""


class ViewPortInUse(ViewError):  # noqa: N818 - reads as the condition it reports
    """The requested viser port is taken; the view never moves to another port."""


def port_is_free(host: str, port: int) -> bool:
    """Whether a TCP server could bind ``host:port`` now (see :func:`server.ports.port_problem`)."""
    return port_problem(host, port) is None


def start_viser(host: str, port: int) -> viser.ViserServer:
    """A viser server bound to ``host:port`` (0: any free port, for tests).

    Raises:
        ViewPortInUse: the port is taken (checked before and after starting).
        ViewError: the host cannot be resolved.
    """
    try:
        socket.getaddrinfo(host, port, type=socket.SOCK_STREAM)
    except socket.gaierror as exc:
        raise ViewError(f"viser host {host!r}: cannot resolve it ({exc})") from exc
    taken = (
        f"viser port {port} on {host} is already in use: stop what holds it or choose "
        "another with --viser-port (the view never moves to another port)"
    )
    if port != 0 and not port_is_free(host, port):
        raise ViewPortInUse(taken)
    server = viser.ViserServer(host=host, port=port, verbose=False)
    if port != 0 and server.get_port() != port:  # lost a race for the port
        server.stop()
        raise ViewPortInUse(taken)
    return server
