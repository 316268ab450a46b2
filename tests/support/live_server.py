"""A real ``pa10-servo serve`` subprocess on a free loopback port, for end-to-end tests."""

from __future__ import annotations

import os
import signal
import socket
import subprocess
import sys
import threading
import time
from collections.abc import Callable, Iterator
from contextlib import contextmanager
from pathlib import Path
from typing import Any

import httpx

ROOT = Path(__file__).resolve().parents[2]
ENDED = {"finished", "stopped", "failed", "interrupted"}


def free_port() -> int:
    """A loopback TCP port that is free right now."""
    with socket.socket() as s:
        s.bind(("127.0.0.1", 0))
        return int(s.getsockname()[1])


def wait_for(
    cond: Callable[[], Any],
    timeout_s: float = 120.0,
    what: str = "a condition",
    *,
    poll_s: float = 0.05,
) -> Any:
    """Poll ``cond`` every ``poll_s`` until it is truthy and return its value; fail after
    ``timeout_s``.

    Give a timeout that only a hang reaches (a busy machine is slower, never wrong; the
    default, 120 s, is one), and a longer ``poll_s`` to a ``cond`` that costs (a screenshot).
    """
    deadline = time.monotonic() + timeout_s
    while True:
        value = cond()
        if value or time.monotonic() > deadline:
            assert value, f"timed out after {timeout_s} s waiting for {what}"
            return value
        time.sleep(poll_s)


@contextmanager
def app_in_thread(app: Any, port: int) -> Iterator[str]:
    """Serve the ASGI ``app`` with uvicorn in a daemon thread on loopback ``port``.

    Yields its URL once ``/api/health`` answers; stops the server on exit.
    """
    import uvicorn

    srv = uvicorn.Server(uvicorn.Config(app, host="127.0.0.1", port=port, log_level="warning"))
    thread = threading.Thread(target=srv.run, name="uvicorn", daemon=True)
    thread.start()
    url = f"http://127.0.0.1:{port}"

    def healthy() -> bool:
        try:
            return httpx.get(f"{url}/api/health", timeout=1).status_code == 200
        except httpx.HTTPError:
            return False

    try:
        wait_for(healthy, 120, "the server to start")
        yield url
    finally:
        srv.should_exit = True
        thread.join(timeout=30)


def wait_ended(client: httpx.Client, run_id: str, timeout_s: float = 180.0) -> dict[str, Any]:
    """The run's record once it has ended."""
    ended: dict[str, Any] = wait_for(
        lambda: (r := client.get(f"/api/runs/{run_id}").json())["status"] in ENDED and r,
        timeout_s,
        f"run {run_id} to end",
    )
    return ended


class Server:
    """One ``python -m server.cli serve`` subprocess (no token, no live view unless ``view``).

    ``env`` adds environment variables (e.g. ``PA10_SERVO_TOKEN``); ``view`` starts the
    live view on a free port (``view_port``). ``code``: Python source run instead of
    ``-m server.cli`` (e.g. a test's hook), which ends by calling ``server.cli.console()``.

    Its output goes to ``log`` (a file, never a pipe that could fill up).
    """

    def __init__(
        self,
        data: Path,
        log: Path | None = None,
        *extra: str,
        env: dict[str, str] | None = None,
        view: bool = False,
        code: str | None = None,
    ) -> None:
        self.data = data
        self._python = ("-m", "server.cli") if code is None else ("-c", code)
        self._log_given = log
        environ = os.environ | {"PA10_SERVO_FLUSH_EVERY_S": "0.1"}
        environ.pop("PA10_SERVO_TOKEN", None)
        environ |= env or {}
        for _ in range(5):  # a port taken between free_port() and the bind: other ones
            if self._start(environ, extra, view):
                return
        raise RuntimeError(f"server did not start: {self.log.read_text(errors='replace')}")

    def _start(self, environ: dict[str, str], extra: tuple[str, ...], view: bool) -> bool:
        """Start on free ports; True once healthy, False if a port was taken meanwhile."""
        self.port = free_port()
        self.url = f"http://127.0.0.1:{self.port}"
        log = self._log_given
        self.log = log if log is not None else self.data.parent / f"server-{self.port}.log"
        self.log.parent.mkdir(parents=True, exist_ok=True)
        argv = [sys.executable, *self._python, "serve", "--port", str(self.port)]
        argv += ["--data", str(self.data), "--log-level", "warning", *extra]
        self.view_port = free_port() if view else None
        argv += ["--viser-port", str(self.view_port)] if view else ["--no-view"]
        with self.log.open("wb") as out:
            self.proc = subprocess.Popen(argv, cwd=ROOT, env=environ, stdout=out, stderr=out)
        self.pid = self.proc.pid
        deadline = time.monotonic() + 120.0  # start-up (imports, MuJoCo) on a busy machine
        while time.monotonic() < deadline:
            if self.proc.poll() is not None:
                text = self.log.read_text(errors="replace")
                if "in use" in text:
                    return False
                raise RuntimeError(f"server exited: {text}")
            try:
                if httpx.get(f"{self.url}/api/health", timeout=5.0).status_code == 200:
                    return True
            except httpx.TransportError:
                time.sleep(0.1)
        self.kill()
        raise RuntimeError("server did not come up")

    def terminate(self) -> int:
        """SIGINT (a clean shutdown); the exit code."""
        self.proc.send_signal(signal.SIGINT)
        return self.proc.wait(timeout=90.0)  # a safety bound: runs stop, workers end

    def kill(self) -> None:
        """SIGKILL, if it still runs."""
        if self.proc.poll() is None:
            self.proc.kill()
            self.proc.wait(timeout=10.0)
