"""The bind check shared by `serve` and the live view."""

import socket

from server.ports import port_problem


def test_a_listening_port_is_a_problem_and_a_free_one_is_not() -> None:
    with socket.socket() as busy:
        busy.bind(("127.0.0.1", 0))
        busy.listen()
        port = busy.getsockname()[1]
        reason = port_problem("127.0.0.1", port)
        assert reason is not None and "in use" in reason.lower()
    assert port_problem("127.0.0.1", port) is None
    assert port_problem("127.0.0.1", 0) is None
    assert port_problem("no-such-host.invalid", 8080) is not None
