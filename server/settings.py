"""Server settings from arguments and ``PA10_SERVO_*`` environment variables (pydantic-settings)."""

from __future__ import annotations

import ipaddress
from pathlib import Path

from pydantic import AliasChoices, Field, SecretStr
from pydantic_settings import BaseSettings, SettingsConfigDict

DB_FILE = "runs.sqlite3"
"""Name of the SQLite file inside the data directory."""

_DEFAULT_WEB_DIR = Path(__file__).resolve().parent.parent / "web"


def is_loopback(host: str) -> bool:
    """Whether ``host`` (an address or ``localhost``) only listens on the loopback interface."""
    if host.lower() == "localhost":
        return True
    try:
        return ipaddress.ip_address(host.strip("[]")).is_loopback
    except ValueError:  # a host name other than localhost: may resolve to anything
        return False


class Settings(BaseSettings):
    """Everything the server reads at start-up; each field also reads ``PA10_SERVO_<FIELD>``.

    The data directory is ``PA10_SERVO_DATA`` (or ``PA10_SERVO_DATA_DIR``); it and
    the web directory are the only paths the server uses: nothing a client sends
    becomes a path.
    """

    model_config = SettingsConfigDict(
        env_prefix="PA10_SERVO_", extra="ignore", populate_by_name=True, frozen=True
    )

    host: str = Field(default="127.0.0.1", description="Address uvicorn binds to")
    port: int = Field(default=8000, ge=0, le=65535, description="TCP port of the REST API")
    data_dir: Path = Field(
        default=Path("data"),
        validation_alias=AliasChoices("PA10_SERVO_DATA", "PA10_SERVO_DATA_DIR"),
        description="Directory of the run database (relative paths: to the working directory)",
    )
    web_dir: Path | None = Field(
        default=_DEFAULT_WEB_DIR, description="Static web client served at / (if it exists)"
    )
    max_parallel: int = Field(default=2, ge=1, le=64, description="Concurrent 'fast' runs [-]")
    max_queue: int = Field(default=16, ge=0, le=10_000, description="Runs waiting to start [-]")
    max_duration_s: float = Field(
        default=3600.0, gt=0.0, le=3600.0, description="Longest accepted run duration [s]"
    )
    max_samples: int = Field(
        default=200_000, ge=1, description="Most control cycles (sample rows) per run [-]"
    )
    max_study_runs: int = Field(
        default=10_000, ge=1, le=10_000, description="Most runs one study may have [-]"
    )
    max_study_samples: int = Field(
        default=10_000_000,
        ge=1,
        description="Most control cycles (sample rows) of all of one study's runs [-]",
    )
    ray_address: str | None = Field(
        default=None,
        description="Ray cluster of the 'ray' study backend (default: RAY_ADDRESS, else a "
        "local Ray instance)",
    )
    ray_cpus: int | None = Field(
        default=None, ge=1, le=1024, description="CPUs of a local Ray instance [-] (default: all)"
    )
    ray_object_store_mb: int | None = Field(
        default=None,
        ge=80,
        le=1_000_000,
        description="Object store of a local Ray instance [MB] (default: Ray's own 30 % of "
        "the RAM when the free /dev/shm holds that, else half the free /dev/shm; 256 MB in "
        "files under the temp folder when /dev/shm has less than 160 MB free)",
    )
    max_request_bytes: int = Field(
        default=1_000_000, ge=1024, description="Largest accepted request body [bytes]"
    )
    flush_every_s: float = Field(
        default=0.5, gt=0.0, le=1.0, description="Interval of sample writes to the store [s]"
    )
    image_every: int = Field(
        default=2, ge=0, description="Keep the hand image of every N-th cycle (0: never) [-]"
    )
    token: SecretStr | None = Field(
        default=None,
        description="If set, mutating endpoints require 'Authorization: Bearer <token>'",
    )
    allow_remote_without_token: bool = Field(
        default=False, description="Allow a non-loopback host without a token (unsafe)"
    )
    cors_origins: list[str] = Field(
        default_factory=list, description="Origins allowed by CORS (empty: CORS closed)"
    )
    allowed_hosts: list[str] = Field(
        default_factory=list,
        description="Host names the servers answer besides localhost, 127.0.0.1, [::1] and "
        "the bind addresses (e.g. the name a reverse proxy forwards); '*': any (see "
        "docs/SECURITY.md)",
    )
    view_origins: list[str] = Field(
        default_factory=list,
        description="Websocket origins the live view accepts besides its own page's "
        "(scheme://host[:port], e.g. behind a reverse proxy)",
    )
    read_token: bool = Field(
        default=False,
        description="Also require the token for reading (GET) endpoints, not only for changes",
    )
    max_figure_renders: int = Field(
        default=1, ge=1, le=16, description="Figures rendered at the same time (more: 429) [-]"
    )
    max_figure_waiting: int = Field(
        default=8,
        ge=0,
        le=256,
        description="Figure requests that wait for a render slot (a page's figures); more: 429",
    )
    figure_cache_mb: float = Field(
        default=32.0, ge=0.0, le=1024.0, description="Cache of finished runs' figures [MB]"
    )
    header_timeout_s: float = Field(
        default=10.0,
        gt=0.0,
        le=300.0,
        description="Time a client has to send a whole request (headers and body) [s]",
    )
    export_send_timeout_s: float = Field(
        default=60.0,
        gt=0.0,
        le=3600.0,
        description="Time a download may wait for its client to take the next chunk [s]; a "
        "client that stops reading is cut off then, so it never holds an export slot forever",
    )
    max_connections: int = Field(
        default=200, ge=4, description="Open HTTP connections at most (more: 503) [-]"
    )
    store_reserve_mb: float = Field(
        default=8.0,
        ge=0.0,
        le=1024.0,
        description="Disk space kept in reserve next to the database, released so that "
        "deleting runs and restarting work on a full disk [MB]",
    )
    view_enabled: bool = Field(default=True, description="Start the viser live view, if present")
    view_host: str = Field(default="127.0.0.1", description="Address the viser view binds to")
    view_port: int = Field(default=8080, ge=0, le=65535, description="TCP port of the viser view")
    shutdown_timeout_s: float = Field(
        default=10.0, gt=0.0, description="How long shutdown waits for running runs to stop [s]"
    )

    @property
    def db_path(self) -> Path:
        """The SQLite file of the run store."""
        return self.data_dir / DB_FILE

    def bind_problem(self) -> str | None:
        """Why the bind addresses are refused, else None.

        A non-loopback REST ``host`` needs a token (or the force flag), and so does a
        non-loopback ``view_host``: with a token the live view's controls are read-only in
        every browser until it is unlocked there with the token; without one anyone reaching
        the view would control runs. Neither server has transport security and the view
        shows the live run to anyone (docs/SECURITY.md: put a TLS proxy in front).
        """
        if self.allow_remote_without_token:
            return None
        if not is_loopback(self.host) and self.token is None:
            return (
                f"refusing to listen on {self.host!r} without an API token: set "
                "PA10_SERVO_TOKEN, bind to 127.0.0.1, or pass --allow-remote-without-token"
            )
        if self.view_enabled and not is_loopback(self.view_host) and self.token is None:
            return (
                f"refusing to serve the live view on {self.view_host!r} without an API token "
                "(anyone reaching it would control runs): set PA10_SERVO_TOKEN (its controls "
                "are then locked in each browser until unlocked with it), bind it to "
                "127.0.0.1, use --no-view, or pass --allow-remote-without-token"
            )
        return None
