"""Lab notebooks: a student's (or group's) record of the lab, its tables filled from its runs, and reports."""

from __future__ import annotations

import asyncio
import uuid
from typing import Annotated, Any, Literal

from fastapi import APIRouter, Body, HTTPException, Path, Request
from fastapi.responses import HTMLResponse, Response

from gantry_core.notebook import notebook_tables

from ..errors import finite
from ..lab import Lab
from ..runs.jupyter import notebook_json
from ..runs.report import html_report, zip_report
from ..schemas.common import ErrorOut
from ..schemas.runs import NotebookIn

router = APIRouter(prefix="/api/notebooks", tags=["notebooks"],
                   responses={404: {"model": ErrorOut, "description": "no such notebook"}})
Id = Annotated[str, Path(min_length=1, max_length=40)]


def lab_of(request: Request) -> Lab:
    return request.app.state.lab


@router.post("", status_code=201)
async def create(request: Request, body: Annotated[NotebookIn | None, Body()] = None) -> dict[str, Any]:
    """A new, empty notebook; give its id as ``notebook_id`` when you start runs."""
    nb = await asyncio.to_thread(lab_of(request).runs.store.create_notebook, uuid.uuid4().hex[:12],
                                 (body or NotebookIn()).title)
    return nb


async def _load(request: Request, nid: str) -> tuple[dict[str, Any], list[dict[str, Any]]]:
    runs = lab_of(request).runs
    nb = await asyncio.to_thread(runs.store.notebook, nid)
    if nb is None:
        raise HTTPException(404, detail=f"no notebook {nid!r}")
    return nb, await runs.list(None, nid)


@router.get("/{nid}")
async def get_notebook(nid: Id, request: Request) -> dict[str, Any]:
    """The notebook, its runs (oldest first), the session of its latest run, and the lab's tables."""
    nb, runs = await _load(request, nid)
    tables = await asyncio.to_thread(notebook_tables, runs)
    return finite(nb | {"session_id": runs[-1]["session_id"] if runs else None, "runs": runs, "tables": tables})


@router.get("/{nid}/report", response_model=None)
async def report(nid: Id, request: Request, format: Literal["html", "ipynb", "zip"] = "html") -> Response:
    """The report: self-contained HTML (tables and plots), a Jupyter notebook that recomputes the tables
    with gantry_core, or a zip of both with every run's data (CSV and MAT)."""
    nb, runs = await _load(request, nid)
    storage = lab_of(request).storage
    assert storage is not None
    base = str(request.base_url).rstrip("/")
    tables = await asyncio.to_thread(notebook_tables, runs)
    name = f"gantry-notebook-{nid}"
    if format == "html":
        return HTMLResponse(await asyncio.to_thread(html_report, nb, runs, tables, storage))
    if format == "ipynb":
        text = await asyncio.to_thread(notebook_json, nb, runs, base, tables)
        return Response(text, media_type="application/x-ipynb+json",
                        headers={"Content-Disposition": f'attachment; filename="{name}.ipynb"'})
    data = await asyncio.to_thread(zip_report, nb, runs, tables, storage, base)
    return Response(data, media_type="application/zip",
                    headers={"Content-Disposition": f'attachment; filename="{name}.zip"'})
