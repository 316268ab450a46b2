"""Attacks on a real ``pa10-servo serve`` (uvicorn) and its live view: foreign Host headers,
ambiguous request framing, a slow client."""

from __future__ import annotations

import socket
from collections.abc import Iterator
from pathlib import Path

import httpx
import pytest

from tests.support.live_server import Server
from tests.support.viser_client import handshake_status

TOKEN = "e2e-token"


@pytest.fixture(scope="module")
def server(tmp_path_factory: pytest.TempPathFactory) -> Iterator[Server]:
    root = tmp_path_factory.mktemp("rest-guard")
    env = {"PA10_SERVO_TOKEN": TOKEN, "PA10_SERVO_HEADER_TIMEOUT_S": "2"}
    srv = Server(root / "data", root / "server.log", env=env, view=True)
    yield srv
    srv.terminate()


def raw(port: int, request: bytes) -> bytes:
    """Send ``request`` as is and read the whole answer (until the server closes)."""
    with socket.create_connection(("127.0.0.1", port), timeout=30) as s:
        s.sendall(request)
        chunks = []
        while data := s.recv(65536):
            chunks.append(data)
    return b"".join(chunks)


def test_a_foreign_host_is_refused_by_the_rest_api(server: Server) -> None:
    auth = {"Authorization": f"Bearer {TOKEN}"}
    body = {"preset": "case3", "overrides": {"pace": "fast", "duration_s": 1.0}}
    with httpx.Client(base_url=server.url, headers=auth, timeout=30) as c:
        r = c.post("/api/runs", json=body, headers={"Host": "evil.example"})
        assert r.status_code == 400
        assert r.headers["content-type"] == "application/json"
        assert c.get("/api/runs").json()["runs"] == []
        r = c.delete(f"/api/runs/{'0' * 32}", headers={"Host": "evil.example:80"})
        assert r.status_code == 400
        assert c.get("/api/health", headers={"Host": "localhost"}).status_code == 200


def test_a_foreign_host_is_refused_by_the_view(server: Server) -> None:
    port = server.view_port
    assert port is not None
    url = f"http://127.0.0.1:{port}/"
    assert httpx.get(url, headers={"Host": "evil.example"}, timeout=30).status_code == 400
    assert httpx.get(url, timeout=30).status_code == 200
    assert handshake_status(port, f"http://evil.example:{port}", f"evil.example:{port}") == 400
    assert handshake_status(port, "http://evil.example") == 403
    assert handshake_status(port, f"http://127.0.0.1:{port}") == 101


def test_content_length_with_transfer_encoding_is_refused(server: Server) -> None:
    request = (
        b"POST /api/runs HTTP/1.1\r\nHost: 127.0.0.1\r\n"
        b"Authorization: Bearer " + TOKEN.encode() + b"\r\n"
        b"Content-Type: application/json\r\nContent-Length: 4\r\n"
        b"Transfer-Encoding: chunked\r\n\r\n2\r\n{}\r\n0\r\n\r\n"
    )
    answer = raw(server.port, request)
    assert answer.startswith(b"HTTP/1.1 400"), answer[:200]


def test_a_slow_client_is_cut_off(server: Server) -> None:
    """A request dripped one header byte a second never completes: the server closes it
    (after PA10_SERVO_HEADER_TIMEOUT_S = 2 s; the loop's limit is only a safety net)."""
    with socket.create_connection(("127.0.0.1", server.port), timeout=5) as s:
        s.sendall(b"GET /api/health HTTP/1.1\r\nHost: 127.0.0.1\r\n")
        closed = False
        for _ in range(60):
            try:
                s.sendall(b"X")
                s.settimeout(1.0)
                if s.recv(1024) == b"":
                    closed = True
                    break
            except TimeoutError:
                continue
            except (ConnectionResetError, BrokenPipeError):
                closed = True
                break
        assert closed, "the server kept a dripping request open for 60 s"
    # and it still serves everyone else
    assert httpx.get(f"{server.url}/api/health", timeout=30).status_code == 200


def test_an_idle_keep_alive_connection_does_not_pin_the_server(server: Server) -> None:
    """Ten dripping connections (slowloris) do not stop a normal client."""
    socks = []
    try:
        for _ in range(10):
            s = socket.create_connection(("127.0.0.1", server.port), timeout=5)
            s.sendall(b"GET /api/health HTTP/1.1\r\nHost: 127.0.0.1\r\n")
            socks.append(s)
        assert httpx.get(f"{server.url}/api/health", timeout=30).status_code == 200
    finally:
        for s in socks:
            s.close()


def test_the_log_never_shows_the_token(server: Server) -> None:
    assert isinstance(server.log, Path)
    assert TOKEN not in server.log.read_text(errors="replace")
