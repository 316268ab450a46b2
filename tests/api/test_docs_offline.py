"""/docs works without the internet: every asset it loads is served by the app."""

from __future__ import annotations

import re
from pathlib import Path

import pytest
from fastapi.testclient import TestClient

from server.app import create_app
from server.settings import Settings

ROOT = Path(__file__).resolve().parents[2]


@pytest.fixture
def client(tmp_path: Path) -> TestClient:
    """The app as `serve` builds it, with the web client mounted at / (it must not shadow)."""
    return TestClient(create_app(Settings(data_dir=tmp_path / "data", web_dir=ROOT / "web")))


def referenced(html: str) -> list[str]:
    """The URLs a page loads: src/href attributes and quoted paths in its inline script."""
    attrs = re.findall(r"""(?:src|href)\s*=\s*["']([^"']+)["']""", html)
    scripts = re.findall(r"""(?:url|specUrl|spec-url)\s*[:=]\s*["']([^"']+)["']""", html)
    return attrs + scripts


def test_there_is_no_redoc_page_that_would_load_from_the_internet(client: TestClient) -> None:
    assert client.get("/redoc").status_code == 404


def test_the_docs_page_names_no_external_url(client: TestClient) -> None:
    r = client.get("/docs")
    assert r.status_code == 200 and r.headers["content-type"].startswith("text/html")
    assert not re.search(r"(https?:)?//[a-z0-9.-]+\.[a-z]{2,}", r.text, re.I), r.text
    urls = referenced(r.text)
    assert "/openapi.json" in urls
    assert any(u.endswith(".js") for u in urls), urls


def test_every_asset_of_the_docs_page_is_served(client: TestClient) -> None:
    assets = referenced(client.get("/docs").text)
    assert len(assets) >= 4  # the script, the style sheet, the icon, the schema
    for url in assets:
        r = client.get(url)
        assert r.status_code == 200, url
        assert len(r.content) > 100, url
        if url.endswith(".js"):
            assert "javascript" in r.headers["content-type"], url
        if url.endswith(".css"):
            assert r.headers["content-type"].startswith("text/css"), url


def test_swagger_ui_is_one_that_renders_openapi_3_1(client: TestClient) -> None:
    """FastAPI writes OpenAPI 3.1, which Swagger UI renders from major version 5 on."""
    assert client.get("/openapi.json").json()["openapi"].startswith("3.1")
    js = next(u for u in referenced(client.get("/docs").text) if "swagger-ui-bundle" in u)
    bundle = client.get(js).text
    assert "OpenAPI 3.1" in bundle or "openapi31" in bundle.lower()
