"""The object store of the ray backend's own local Ray instance: in /dev/shm when it can
be, else a bounded store in files under the temp folder, said once; the setting wins."""

from __future__ import annotations

import logging
import sys
import tempfile
import types
from typing import Any

import pytest

from server.settings import Settings
from server.studies import ray_backend
from server.studies.ray_backend import STORE_IN_FILES_BYTES, RayBackend, local_store_options

GB = 1_000_000_000
MB = 1_000_000


def test_a_dev_shm_that_holds_rays_default_store_keeps_rays_defaults() -> None:
    assert local_store_options(None, 12 * GB, 24 * GB) == {}
    assert local_store_options(None, None, 24 * GB) == {}  # no /dev/shm: Ray decides


def test_a_smaller_dev_shm_gets_a_store_of_half_of_it() -> None:
    # 1 GB free (docker run --shm-size=1g) of 24 GB RAM: Ray's 7.2 GB would go to files
    assert local_store_options(None, 1 * GB, 24 * GB) == {"object_store_memory": GB // 2}
    assert local_store_options(None, 160 * MB, 24 * GB) == {"object_store_memory": 80 * MB}


def test_a_container_s_64_mb_dev_shm_gets_a_bounded_store_in_files() -> None:
    options = local_store_options(None, 64 * MB, 24 * GB)
    assert options == {
        "object_store_memory": STORE_IN_FILES_BYTES,
        "_plasma_directory": tempfile.gettempdir(),
    }
    assert STORE_IN_FILES_BYTES < 1 * GB  # not Ray's 30 % of the RAM on disk


def test_the_setting_gives_the_size_and_ray_places_it() -> None:
    for shm in (None, 64 * MB, 12 * GB):
        assert local_store_options(500, shm, 24 * GB) == {"object_store_memory": 500 * MB}


def test_the_setting_is_read_from_the_environment(monkeypatch: pytest.MonkeyPatch) -> None:
    assert Settings().ray_object_store_mb is None
    monkeypatch.setenv("PA10_SERVO_RAY_OBJECT_STORE_MB", "500")
    assert Settings().ray_object_store_mb == 500
    monkeypatch.setenv("PA10_SERVO_RAY_OBJECT_STORE_MB", "10")  # below Ray's least store
    with pytest.raises(ValueError, match="ray_object_store_mb"):
        Settings()


class _FakeRay(types.ModuleType):
    """What RayBackend calls of ``ray`` to start and stop a local instance."""

    def __init__(self) -> None:
        super().__init__("ray")
        self.calls: list[dict[str, Any]] = []

    def is_initialized(self) -> bool:
        return False

    def init(self, address: str | None = None, **kwargs: Any) -> None:
        self.calls.append({"address": address, **kwargs})

    def remote(self, **options: Any) -> Any:
        return lambda fn: fn

    def shutdown(self) -> None:
        pass


@pytest.mark.parametrize(
    ("address", "setting", "shm", "expected"),
    [
        (None, None, 64 * MB, {"object_store_memory": STORE_IN_FILES_BYTES}),
        (None, 300, 64 * MB, {"object_store_memory": 300 * MB}),
        ("ray://head:10001", 300, 64 * MB, {}),  # a cluster's store is the cluster's
    ],
)
def test_a_local_instance_is_started_with_its_store(
    monkeypatch: pytest.MonkeyPatch,
    caplog: pytest.LogCaptureFixture,
    address: str | None,
    setting: int | None,
    shm: int,
    expected: dict[str, int],
) -> None:
    fake = _FakeRay()
    monkeypatch.setitem(sys.modules, "ray", fake)
    monkeypatch.delenv("RAY_ADDRESS", raising=False)
    monkeypatch.setattr(ray_backend, "_shm_free_bytes", lambda: shm)
    with caplog.at_level(logging.INFO, logger=ray_backend.__name__):
        backend = RayBackend(address=address, num_cpus=2, object_store_mb=setting)
        backend.close()
    (call,) = fake.calls
    assert call["address"] == address
    assert {k: v for k, v in call.items() if k == "object_store_memory"} == expected
    in_files = "_plasma_directory" in call
    assert in_files == (address is None and setting is None)
    said = [r.getMessage() for r in caplog.records if "object store" in r.getMessage()]
    assert len(said) == (1 if in_files else 0)
    if in_files:
        assert "--shm-size" in said[0] and call["_plasma_directory"] in said[0]
