"""Start a viser server on exactly the requested port (viser itself drifts to the next free one)."""

from __future__ import annotations

import socket

import viser

from server.hosts import HostAllowList
from server.ports import port_problem
from server.view.guard import (
    GuardUnavailable,
    HandshakeGate,
    check_server,
    check_viser,
    guarded_serve,
)

__all__ = ["ViewError", "ViewPortInUse", "port_is_free", "start_viser"]


class ViewError(RuntimeError):
    """The live view cannot start (the message says why)."""


class ViewPortInUse(ViewError):  # noqa: N818 - reads as the condition it reports
    """The requested viser port is taken; the view never moves to another port."""


def port_is_free(host: str, port: int) -> bool:
    """Whether a TCP server could bind ``host:port`` now (see :func:`server.ports.port_problem`)."""
    return port_problem(host, port) is None


def start_viser(host: str, port: int, gate: HandshakeGate | None = None) -> viser.ViserServer:
    """A viser server bound to ``host:port`` (0: any free port, for tests), behind ``gate``.

    The gate (default: loopback names and the bind address, same-origin websockets) sees
    every HTTP request first (see `server.view.guard`); it accepts websockets only once
    the caller sets ``gate.accepting`` (after installing its message filter).

    Raises:
        ViewPortInUse: the port is taken (checked before and after starting).
        ViewError: the host cannot be resolved, or the installed viser cannot be guarded.
    """
    gate = gate if gate is not None else HandshakeGate(HostAllowList(host))
    try:
        check_viser()
    except GuardUnavailable as exc:
        raise ViewError(str(exc)) from exc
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
    with guarded_serve(gate) as wrapped:
        server = viser.ViserServer(host=host, port=port, verbose=False)
    if port != 0 and server.get_port() != port:  # lost a race for the port
        server.stop()
        raise ViewPortInUse(taken)
    try:
        if wrapped() == 0:
            raise GuardUnavailable("viser did not start through the handshake guard")
        check_server(server)
    except GuardUnavailable as exc:
        server.stop()
        raise ViewError(f"{exc}; the view does not start unguarded") from exc
    return server
