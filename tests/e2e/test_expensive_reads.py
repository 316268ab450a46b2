"""Expensive reads on a real server: a CSV export of a run deleted mid-stream never looks
complete, figures of ended runs are cached and dropped with their run."""

from __future__ import annotations

import csv
import io
import socket
from collections.abc import Iterator

import httpx
import numpy as np
import pytest

from server.settings import DB_FILE
from server.sim.columns import sample_columns
from server.sim.config import preset
from server.store import RunStore
from tests.support.live_server import Server, wait_for

ROWS = 30_000  #: a ~20 MB CSV: far more than the loopback socket buffers hold
FAST = {"feature_source": "projection", "pace": "fast"}

pytestmark = pytest.mark.slow


def _seed(store: RunStore, rows: int) -> str:
    config = preset("case3", FAST | {"duration_s": 2000.0})
    columns = sample_columns(config)
    data = np.random.default_rng(3).standard_normal((rows, len(columns)))
    data[:, 0] = np.arange(rows)
    run_id = store.create_run(config.model_dump(mode="json"), "case3", status="running")
    store.set_columns(run_id, columns)
    for k in range(0, rows, 5000):
        store.append_samples(run_id, k, data[k : k + 5000])
    store.finish_run(run_id, "finished", "seeded by the test")
    return run_id


@pytest.fixture(scope="module")
def seeded(tmp_path_factory: pytest.TempPathFactory) -> Iterator[tuple[Server, list[str]]]:
    root = tmp_path_factory.mktemp("reads")
    with RunStore(root / "data" / DB_FILE) as store:
        ids = [_seed(store, ROWS), _seed(store, 500), _seed(store, 400)]
    server = Server(root / "data", root / "server.log")
    yield server, ids
    server.terminate()


def test_a_csv_export_of_a_run_deleted_mid_stream_is_never_a_silent_short_file(
    seeded: tuple[Server, list[str]],
) -> None:
    server, ids = seeded
    run_id = ids[0]
    received = bytearray()
    aborted = False
    with (
        httpx.Client(base_url=server.url, timeout=60) as reader,
        httpx.Client(base_url=server.url, timeout=60) as other,
        reader.stream("GET", f"/api/runs/{run_id}/export") as r,
    ):
        assert r.status_code == 200
        chunks = r.iter_bytes()
        received += next(chunks)
        assert other.delete(f"/api/runs/{run_id}").status_code == 204  # mid-stream
        try:
            for chunk in chunks:
                received += chunk
        except httpx.RemoteProtocolError:  # the incomplete chunked body
            aborted = True
    lines = list(csv.reader(io.StringIO(received.decode(errors="replace"))))
    assert aborted or len(lines) - 1 == ROWS, f"{len(lines) - 1} of {ROWS} rows and no error"
    assert aborted  # with ~20 MB to send, the delete came before the end
    assert httpx.get(f"{server.url}/api/health", timeout=60).status_code == 200


def test_figures_of_ended_runs_are_cached_until_the_run_is_deleted(
    seeded: tuple[Server, list[str]],
) -> None:
    server, ids = seeded
    a, b = ids[1], ids[2]
    with httpx.Client(base_url=server.url, timeout=60) as c:
        url = f"/api/compare.png?ids={a},{b}&width_px=640&height_px=400"
        first = c.get(url)
        assert first.status_code == 200
        assert c.get(url).content == first.content
        assert c.delete(f"/api/runs/{b}").status_code == 204
        assert c.get(url).status_code == 404  # not served from the cache
        assert c.get(f"/api/runs/{a}/figures/error.png").status_code == 200
        bad = c.get("/api/compare.png?ids=" + ",".join(["x" * 5000, a]))
        assert bad.status_code == 422 and len(bad.content) < 2000


def test_clients_that_stop_reading_downloads_give_their_export_slots_back(
    tmp_path_factory: pytest.TempPathFactory,
) -> None:
    """Four clients that ask for a CSV export and then read nothing (a zero TCP window)
    held every CSV slot for as long as they kept their connections: past the send timeout
    they are cut off and the slots are free again."""
    root = tmp_path_factory.mktemp("stalled")
    with RunStore(root / "data" / DB_FILE) as store:
        run_id = _seed(store, ROWS)
    server = Server(
        root / "data", root / "server.log", env={"PA10_SERVO_EXPORT_SEND_TIMEOUT_S": "2"}
    )
    stalled: list[socket.socket] = []
    try:
        request = (
            f"GET /api/runs/{run_id}/export HTTP/1.1\r\nHost: 127.0.0.1:{server.port}\r\n\r\n"
        ).encode()
        for _ in range(4):
            s = socket.socket()
            s.setsockopt(socket.SOL_SOCKET, socket.SO_RCVBUF, 4096)
            s.settimeout(60)
            s.connect(("127.0.0.1", server.port))
            s.sendall(request)
            assert s.recv(12) == b"HTTP/1.1 200"  # then it reads nothing more
            stalled.append(s)

        def export_status() -> int:
            with (
                httpx.Client(base_url=server.url, timeout=60) as c,
                c.stream("GET", f"/api/runs/{run_id}/export") as r,
            ):
                return r.status_code

        wait_for(lambda: export_status() == 200, 120, "a CSV slot given back by a stalled client")
        assert httpx.get(f"{server.url}/api/health", timeout=60).status_code == 200
    finally:
        for s in stalled:
            s.close()
        server.terminate()
