"""Which runs a cache was told to forget, so that it never keeps what it read before.

A per-process cache (validated run models, figure rows) is told by the store's forget
hook when a run is deleted or ends. A request that read a run's record before that and
builds the entry after must not keep it: it takes :attr:`ForgetLog.count` (a *mark*)
before reading the record, and asks :meth:`ForgetLog.since` before it keeps the entry.
"""

from __future__ import annotations

from collections import OrderedDict

__all__ = ["ForgetLog"]


class ForgetLog:
    """The latest forgets of a cache (not locked itself: used under its cache's lock).

    Args:
        listed: how many of the latest forgets are listed by run id; a mark older than
            the oldest listed one is treated as forgotten for every run (it cannot be told).
    """

    def __init__(self, listed: int = 4096) -> None:
        self.count = 0  # forgets so far: a mark
        self._latest: OrderedDict[str, int] = OrderedDict()  # run id -> its forget's number
        self._listed = max(1, int(listed))
        self._unlisted = 0  # the number of the newest forget no longer listed

    def record(self, run_id: str) -> None:
        """Note that ``run_id`` was forgotten now."""
        self.count += 1
        self._latest[run_id] = self.count
        self._latest.move_to_end(run_id)
        while len(self._latest) > self._listed:
            _, self._unlisted = self._latest.popitem(last=False)

    def since(self, run_id: str, mark: int) -> bool:
        """Whether ``run_id`` may have been forgotten after ``mark`` (a :attr:`count`)."""
        return mark < self._unlisted or self._latest.get(run_id, 0) > mark
