"""The Host allow-list of both servers (REST API and live view): defence against DNS rebinding.

A web page on another site can make the operator's browser send requests to a port on
127.0.0.1 under its own name (DNS rebinding): the request then carries ``Host:
evil.example``. Both servers answer only the names they are reached by legitimately:
the loopback names (``localhost``, ``127.0.0.1``, ``[::1]``) with any port, the address
they are bound to (unless it is a wildcard such as ``0.0.0.0``) and the extra names in
``PA10_SERVO_ALLOWED_HOSTS`` (e.g. the name a reverse proxy forwards). ``*`` allows any
name (only behind a proxy that checks Host itself). See docs/SECURITY.md.
"""

from __future__ import annotations

import ipaddress
from collections.abc import Iterable

__all__ = ["LOOPBACK_NAMES", "HostAllowList", "host_name"]

LOOPBACK_NAMES = ("localhost", "127.0.0.1", "::1")
"""Names every server answers to (with any port)."""

_WILDCARDS = {"0.0.0.0", "::", ""}


def host_name(header: str | None) -> str | None:
    """The host of a ``Host`` header without its port, lower case (``[::1]:8000`` → ``::1``).

    Returns None for a missing or malformed header.
    """
    if header is None:
        return None
    text = header.strip().lower()
    if not text or any(c.isspace() or c in "/@?#\\" for c in text):
        return None
    if text.startswith("["):  # [IPv6]:port
        end = text.find("]")
        if end < 0 or (end + 1 < len(text) and text[end + 1] != ":"):
            return None
        name, rest = text[1:end], text[end + 2 :]
        try:
            ipaddress.IPv6Address(name)
        except ValueError:
            return None
    else:
        name, _, rest = text.partition(":")
    if rest and not rest.isdigit():
        return None
    name = name.rstrip(".")
    return name or None


def _normalise(name: str) -> str:
    text = name.strip().lower().rstrip(".")
    return text[1:-1] if text.startswith("[") and text.endswith("]") else text


class HostAllowList:
    """Which ``Host`` headers a server answers.

    Args:
        bind_host: the address the server is bound to (allowed unless a wildcard).
        extra: further names (no port); ``*`` allows every name.
    """

    def __init__(self, bind_host: str = "127.0.0.1", extra: Iterable[str] = ()) -> None:
        names = {*LOOPBACK_NAMES, *(_normalise(n) for n in extra)}
        bind = _normalise(bind_host)
        if bind not in _WILDCARDS:
            names.add(bind)
        self.any = "*" in names
        self.names = frozenset(n for n in names if n and n != "*")

    def allows(self, header: str | None) -> bool:
        """Whether a request with this ``Host`` header is answered."""
        name = host_name(header)
        if name is None:
            return False
        return self.any or name in self.names

    def describe(self) -> str:
        """The allowed names, for messages."""
        return "any host" if self.any else ", ".join(sorted(self.names))
