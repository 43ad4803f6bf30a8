"""The dashboard's files, Plotly's bundle and the API docs' assets, all served from this machine (nothing from
the internet), gzip-compressed and with cache headers.

Hand-written rather than StaticFiles behind Starlette's GZipMiddleware: the middleware would compress every
response again at every request (Plotly's 4.8 MB bundle costs ~0.2 s of CPU each time) and would buffer the
explorer's streamed NDJSON map. Here each file is compressed once, kept in memory with its ETag, and served
as is; the API's own responses are untouched."""

from __future__ import annotations

import gzip
import hashlib
import mimetypes
import threading
from dataclasses import dataclass
from pathlib import Path

import fastapi_offline
import plotly
from fastapi import FastAPI, HTTPException, Request
from fastapi.openapi.docs import get_redoc_html, get_swagger_ui_html
from fastapi.responses import HTMLResponse, Response

# our own files revalidate at every load (a 304 costs nothing) so an upgrade shows at once; the vendored
# bundles change only with the installed package, whose version is in their ETag
OWN_CACHE = "no-cache"
VENDOR_CACHE = "public, max-age=86400"


def frontend_dir() -> Path:
    """The installed copy (backend/frontend in a wheel), else the repository's frontend/."""
    backend = Path(__file__).resolve().parent.parent
    for candidate in (backend / "frontend", backend.parent / "frontend"):
        if (candidate / "index.html").is_file():
            return candidate
    raise RuntimeError("the dashboard's files (frontend/index.html) are missing from this installation")


def plotly_js() -> Path:
    return Path(plotly.__file__).resolve().parent / "package_data" / "plotly.min.js"


def vendor_files() -> dict[str, Path]:
    """Served under /vendor/: Plotly's bundle (the Python package's own copy), Swagger UI and ReDoc (the
    fastapi-offline package's copies, for /docs and /redoc without a CDN)."""
    docs = Path(fastapi_offline.__file__).resolve().parent / "static"
    return {"plotly.min.js": plotly_js(), "swagger-ui-bundle.js": docs / "swagger-ui-bundle.js",
            "swagger-ui.css": docs / "swagger-ui.css", "redoc.standalone.js": docs / "redoc.standalone.js",
            "favicon.png": docs / "favicon.png"}


@dataclass(frozen=True)
class Entry:
    mtime_ns: int
    etag: str
    raw: bytes
    gz: bytes
    media_type: str


class Files:
    """Files read and compressed once (again only when a file changes on disk), then served from memory."""

    def __init__(self) -> None:
        self._cache: dict[Path, Entry] = {}
        self._lock = threading.Lock()

    def entry(self, path: Path) -> Entry:
        mtime = path.stat().st_mtime_ns
        with self._lock:
            hit = self._cache.get(path)
            if hit is not None and hit.mtime_ns == mtime:
                return hit
            raw = path.read_bytes()
            media = mimetypes.guess_type(path.name)[0] or "application/octet-stream"
            if path.suffix in (".js", ".mjs"):
                media = "text/javascript"
            entry = Entry(mtime, '"' + hashlib.sha256(raw).hexdigest()[:20] + '"', raw,
                          gzip.compress(raw, compresslevel=6, mtime=0), media)
            self._cache[path] = entry
            return entry

    def response(self, request: Request, path: Path, cache: str) -> Response:
        e = self.entry(path)
        headers = {"Cache-Control": cache, "ETag": e.etag, "Vary": "Accept-Encoding"}
        if e.etag in request.headers.get("if-none-match", ""):
            return Response(status_code=304, headers=headers)
        media = e.media_type + ("; charset=utf-8" if e.media_type.startswith("text/") else "")
        if "gzip" in request.headers.get("accept-encoding", "") and len(e.gz) < len(e.raw):
            return Response(e.gz, media_type=media, headers={**headers, "Content-Encoding": "gzip"})
        return Response(e.raw, media_type=media, headers=headers)


def mount(app: FastAPI) -> None:
    root = frontend_dir()
    vendor = vendor_files()
    files = Files()

    @app.api_route("/vendor/{name}", methods=["GET", "HEAD"], include_in_schema=False)
    def _vendor(name: str, request: Request) -> Response:
        if name not in vendor:
            raise HTTPException(404, f"no vendored file {name!r}")
        return files.response(request, vendor[name], VENDOR_CACHE)

    @app.api_route("/static/{name:path}", methods=["GET", "HEAD"], include_in_schema=False)
    def _static(name: str, request: Request) -> Response:
        path = (root / name).resolve()
        if not path.is_relative_to(root) or not path.is_file():
            raise HTTPException(404, f"no file {name!r} in the dashboard")
        return files.response(request, path, OWN_CACHE)

    @app.api_route("/", methods=["GET", "HEAD"], include_in_schema=False)
    def _index(request: Request) -> Response:
        return files.response(request, root / "index.html", OWN_CACHE)

    @app.api_route("/instructor", methods=["GET", "HEAD"], include_in_schema=False)
    def _instructor(request: Request) -> Response:
        return files.response(request, root / "instructor.html", OWN_CACHE)

    @app.get("/docs", include_in_schema=False)
    def _docs() -> HTMLResponse:
        return get_swagger_ui_html(openapi_url="/openapi.json", title="gantry-lab API",
                                   swagger_js_url="/vendor/swagger-ui-bundle.js",
                                   swagger_css_url="/vendor/swagger-ui.css", swagger_favicon_url="/vendor/favicon.png")

    @app.get("/redoc", include_in_schema=False)
    def _redoc() -> HTMLResponse:
        return get_redoc_html(openapi_url="/openapi.json", title="gantry-lab API",
                              redoc_js_url="/vendor/redoc.standalone.js", redoc_favicon_url="/vendor/favicon.png",
                              with_google_fonts=False)
