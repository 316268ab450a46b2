"""Nothing the live view sends piles up for a slow (or absent) browser.

viser keeps the messages it has not yet sent in one buffer per server (replayed to each
client from its own cursor); a newer message for the same scene node or GUI property
replaces the older one (docs/ARCHITECTURE.md, "Processes and threads"). So the buffer's
size follows the number of elements on the page, not the number of updates: a client
that reads slowly gets the newest state when it catches up, never a backlog.
"""

from __future__ import annotations

from collections.abc import Iterator

import numpy as np
import pytest

from server.view.view import LiveView
from tests.support.view_fakes import fake_live_view


@pytest.fixture
def view() -> Iterator[LiveView]:
    with fake_live_view() as (v, _):
        yield v


def _pending(view: LiveView) -> int:
    """Messages viser holds for its clients (its broadcast buffer; internal to viser)."""
    return len(view.server._websock_server._broadcast_buffer.message_from_id)


def test_many_pose_and_image_updates_keep_the_outgoing_buffer_bounded(view: LiveView) -> None:
    rng = np.random.default_rng(0)
    home = view.model.qpos0.copy()

    def burst(n: int) -> None:
        for _ in range(n):
            view._show_pose(home + rng.normal(0.0, 0.2, home.shape))
            view.image.image = rng.integers(0, 255, (48, 64, 3), dtype=np.uint8)

    burst(50)
    after_some = _pending(view)
    burst(500)
    assert _pending(view) <= after_some  # ten times the updates, not one message more
