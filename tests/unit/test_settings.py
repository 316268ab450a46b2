"""Server settings: defaults, PA10_SERVO_* environment, the bind rule; the serve command."""

from __future__ import annotations

import re
from pathlib import Path

import pytest
from pydantic import SecretStr

from server import cli
from server.settings import Settings, is_loopback


def test_defaults(monkeypatch: pytest.MonkeyPatch) -> None:
    for name in ("PA10_SERVO_DATA", "PA10_SERVO_DATA_DIR", "PA10_SERVO_TOKEN", "PA10_SERVO_HOST"):
        monkeypatch.delenv(name, raising=False)
    s = Settings()
    assert (s.host, s.port, s.data_dir) == ("127.0.0.1", 8000, Path("data"))
    assert s.db_path == Path("data") / "runs.sqlite3"
    assert s.token is None and s.cors_origins == [] and s.view_host == "127.0.0.1"
    assert s.bind_problem() is None


def test_environment_overrides_with_the_prefix(monkeypatch: pytest.MonkeyPatch) -> None:
    monkeypatch.setenv("PA10_SERVO_DATA", "elsewhere")
    monkeypatch.setenv("PA10_SERVO_PORT", "9001")
    monkeypatch.setenv("PA10_SERVO_TOKEN", "t0ken")
    monkeypatch.setenv("PA10_SERVO_CORS_ORIGINS", '["http://lab.example"]')
    monkeypatch.setenv("DATA_DIR", "not-this")  # unprefixed names are ignored
    s = Settings()
    assert (s.data_dir, s.port, s.cors_origins) == (
        Path("elsewhere"),
        9001,
        ["http://lab.example"],
    )
    assert s.token is not None and s.token.get_secret_value() == "t0ken"
    assert "t0ken" not in repr(s)
    assert Settings(data_dir=Path("given")).data_dir == Path("given")  # arguments win


@pytest.mark.parametrize(
    ("host", "loopback"),
    [("127.0.0.1", True), ("::1", True), ("localhost", True), ("0.0.0.0", False),
     ("192.168.1.5", False), ("example.org", False)],
)  # fmt: skip
def test_loopback_hosts(host: str, loopback: bool) -> None:
    assert is_loopback(host) is loopback


def test_a_public_host_needs_a_token_or_force(monkeypatch: pytest.MonkeyPatch) -> None:
    monkeypatch.delenv("PA10_SERVO_TOKEN", raising=False)
    assert "PA10_SERVO_TOKEN" in str(Settings(host="0.0.0.0").bind_problem())
    assert Settings(host="0.0.0.0", token=SecretStr("x")).bind_problem() is None
    assert Settings(host="0.0.0.0", allow_remote_without_token=True).bind_problem() is None


def test_serve_refuses_a_public_host_without_a_token(
    monkeypatch: pytest.MonkeyPatch, capsys: pytest.CaptureFixture[str], tmp_path: Path
) -> None:
    monkeypatch.delenv("PA10_SERVO_TOKEN", raising=False)
    code = cli.main(["serve", "--host", "0.0.0.0", "--data", str(tmp_path)])
    assert code == 2 and "refusing to listen" in capsys.readouterr().err
    assert cli.main(["serve", "--port", "99999", "--data", str(tmp_path)]) == 2
    assert "port" in capsys.readouterr().err


def test_serve_parses_its_options() -> None:
    args = cli.make_parser().parse_args(["serve", "--port", "8123", "--data", "d", "--no-view"])
    assert (args.host, args.port, args.data, args.no_view) == (None, 8123, "d", True)
    assert args.func is cli.cmd_serve


def test_a_public_live_view_needs_a_token() -> None:
    s = Settings(host="127.0.0.1", view_host="0.0.0.0")
    problem = s.bind_problem()
    assert problem is not None and "live view" in problem and "0.0.0.0" in problem
    assert "PA10_SERVO_TOKEN" in problem
    # with a token the view's controls are locked per browser: it may listen beyond loopback
    assert Settings(view_host="0.0.0.0", token="secret").bind_problem() is None
    assert Settings(view_host="0.0.0.0", view_enabled=False).bind_problem() is None
    forced = Settings(view_host="0.0.0.0", allow_remote_without_token=True)
    assert forced.bind_problem() is None


def test_the_readme_names_every_setting() -> None:
    """README.md's Configuration section lists every setting (it said "every" and lacked ten).

    The data directory is named by its environment name, ``DATA``; the web directory with
    the models directory, a line below.
    """
    readme = (Path(__file__).resolve().parents[2] / "README.md").read_text(encoding="utf-8")
    section = readme.split("## Configuration", 1)[1].split("\n## ", 1)[0]
    named = set(re.findall(r"`(?:PA10_SERVO_)?([A-Z][A-Z0-9_]+)`", section))
    env_names = {"DATA" if n == "data_dir" else n.upper() for n in Settings.model_fields}
    assert sorted(env_names - named) == []
