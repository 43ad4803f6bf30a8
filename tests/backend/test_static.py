"""The page's files, Plotly and the API docs: served from this machine, compressed, cached, nothing from a CDN."""

from __future__ import annotations

import gzip
import re

import httpx
import pytest

from backend.web.static import plotly_js, vendor_files


def raw(client: httpx.Client, path: str, **headers: str) -> httpx.Response:
    """The response as sent (httpx would otherwise decompress it)."""
    with client.stream("GET", path, headers=headers) as r:
        r.body = b"".join(r.iter_raw())  # type: ignore[attr-defined]
        return r


def test_plotly_goes_gzipped_a_third_of_its_size_with_an_etag_and_a_304_after(client):
    r = raw(client, "/vendor/plotly.min.js", **{"accept-encoding": "gzip"})
    assert r.status_code == 200 and r.headers["content-encoding"] == "gzip"
    size = plotly_js().stat().st_size
    assert len(r.body) < 0.4 * size  # type: ignore[attr-defined]
    assert gzip.decompress(r.body) == plotly_js().read_bytes()  # type: ignore[attr-defined]
    assert r.headers["cache-control"] == "public, max-age=86400" and r.headers["vary"] == "Accept-Encoding"
    again = client.get("/vendor/plotly.min.js", headers={"if-none-match": r.headers["etag"]})
    assert again.status_code == 304 and again.content == b""
    plain = raw(client, "/vendor/plotly.min.js", **{"accept-encoding": "identity"})
    assert "content-encoding" not in plain.headers and len(plain.body) == size  # type: ignore[attr-defined]


def test_the_pages_own_files_revalidate_and_unknown_paths_are_404(client):
    r = client.get("/static/app.js")
    assert r.status_code == 200 and r.headers["cache-control"] == "no-cache"
    assert r.headers["content-type"].startswith("text/javascript")
    assert client.get("/static/app.js", headers={"if-none-match": r.headers["etag"]}).status_code == 304
    assert client.head("/").status_code == 200
    for path in ("/static/../backend/web/app.py", "/static/%2e%2e/pyproject.toml", "/static/nope.js", "/vendor/nope.js"):
        assert client.get(path).status_code == 404, path


@pytest.mark.parametrize("path", ["/docs", "/redoc"])
def test_the_api_docs_load_only_from_this_server(client, path):
    r = client.get(path)
    assert r.status_code == 200
    urls = re.findall(r"""(?:src|href)=["']([^"']+)["']""", r.text)
    assert urls and all(u.startswith("/") and not u.startswith("//") for u in urls), urls
    assert "fonts.googleapis" not in r.text and "cdn" not in r.text.lower()
    for u in urls:
        asset = client.get(u)
        assert asset.status_code == 200 and len(asset.content) > 1000, u
    assert set(vendor_files()) >= {u.removeprefix("/vendor/") for u in urls if u.startswith("/vendor/")}


def test_limits_are_the_rigs(client):
    lim = client.get("/api/limits").json()
    assert lim == {"v_max": 10.0, "x_max_m": 0.6, "window_m": pytest.approx([-0.05, 0.6]),
                   "stops_m": pytest.approx([-0.1, 0.714]), "tap_max_rad_s": 5.0}
