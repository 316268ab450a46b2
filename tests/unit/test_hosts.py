"""The Host allow-list of both servers."""

from __future__ import annotations

import pytest

from server.hosts import HostAllowList, host_name


@pytest.mark.parametrize(
    ("header", "name"),
    [
        ("localhost", "localhost"),
        ("LOCALHOST:8000", "localhost"),
        ("127.0.0.1:80", "127.0.0.1"),
        ("[::1]:8080", "::1"),
        ("[::1]", "::1"),
        ("example.org.", "example.org"),
        ("", None),
        ("a b", None),
        ("evil.example@127.0.0.1", None),
        ("[::1", None),
        ("[zz]:80", None),
        ("host:port", None),
        (None, None),
    ],
)
def test_host_name(header: str | None, name: str | None) -> None:
    assert host_name(header) == name


def test_loopback_and_the_bind_address_are_allowed_by_default() -> None:
    hosts = HostAllowList("127.0.0.1")
    for ok in ("localhost:1", "127.0.0.1", "[::1]:8000"):
        assert hosts.allows(ok)
    for bad in ("evil.example", "evil.example:8000", "127.0.0.2", "localhost.evil.example"):
        assert not hosts.allows(bad)
    assert HostAllowList("192.0.2.7").allows("192.0.2.7:8000")
    assert not HostAllowList("0.0.0.0").allows("0.0.0.0")  # a wildcard is no name


def test_extra_names_and_the_star() -> None:
    assert HostAllowList(extra=["Servo.LAN"]).allows("servo.lan:443")
    assert HostAllowList(extra=["*"]).allows("anything.example")
    assert not HostAllowList(extra=["*"]).allows("")
