"""ForgetLog: which runs a cache was told to forget after a mark."""

from __future__ import annotations

from server.api.forget_log import ForgetLog


def test_a_run_forgotten_after_the_mark_is_told_and_others_are_not() -> None:
    log = ForgetLog(listed=4)
    log.record("a")
    mark = log.count
    assert not log.since("a", mark)  # forgotten before the mark: a new read is good
    log.record("b")
    assert log.since("b", mark) and not log.since("c", mark)
    assert log.since("a", 0)  # an older mark: "a" was forgotten after it


def test_a_mark_older_than_every_listed_forget_counts_as_forgotten_for_all() -> None:
    log = ForgetLog(listed=2)
    mark = log.count
    for run_id in ("a", "b", "c"):  # "a" falls off the list
        log.record(run_id)
    assert log.since("a", mark) and log.since("never-seen", mark)
    fresh = log.count
    assert not log.since("a", fresh) and not log.since("never-seen", fresh)
