"""The fake run manager used by the live-view tests behaves like the real one."""

from tests.support.live_server import wait_for
from tests.support.view_fakes import FakeManager, quick_config


def test_fake_manager_runs_patches_and_records_events() -> None:
    m = FakeManager()
    run_id = m.submit(quick_config(feature_source="projection"))
    assert m.live_run_id() == run_id
    m.patch(run_id, {"gain": 0.07})
    wait_for(lambda: any(e.kind == "set" for e in m.events[run_id]), what="the set event")
    assert [e.payload for e in m.events[run_id] if e.kind == "set"] == [{"gain": 0.07}]
    m.stop(run_id)
    m.shutdown()
    assert m.status[run_id] == "stopped"
