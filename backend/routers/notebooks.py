"""Lab notebooks: a student's (or group's) record of the lab, its tables filled from its runs, and reports."""

from __future__ import annotations

import asyncio
import uuid
from typing import Annotated, Any, Literal

from fastapi import APIRouter, Body, Header, HTTPException, Path, Request
from fastapi.responses import HTMLResponse, Response

from gantry_core.notebook import notebook_tables

from ..errors import finite
from ..lab import Lab
from ..runs.jupyter import notebook_json
from ..runs.report import html_report, zip_report
from ..schemas.common import ErrorOut
from ..schemas.runs import NotebookIn
from .sessions import person

router = APIRouter(prefix="/api/notebooks", tags=["notebooks"], responses={
    401: {"model": ErrorOut, "description": "a student's notebook, asked without signing in"},
    403: {"model": ErrorOut, "description": "another student's notebook (or, for the list, not the instructor)"},
    404: {"model": ErrorOut, "description": "no such notebook"}})
Id = Annotated[str, Path(min_length=1, max_length=40)]


def lab_of(request: Request) -> Lab:
    return request.app.state.lab


@router.post("", status_code=201)
async def create(request: Request, body: Annotated[NotebookIn | None, Body()] = None,
                 authorization: Annotated[str | None, Header()] = None) -> dict[str, Any]:
    """A new, empty notebook; give its id as ``notebook_id`` when you start runs. A student's notebook (their
    token or the page's cookie) is theirs and the instructor's; anyone else's is anyone's who has its id."""
    who = await person(lab_of(request), authorization, request)
    nb = await asyncio.to_thread(lab_of(request).runs.store.create_notebook, uuid.uuid4().hex[:12],
                                 (body or NotebookIn()).title, who.owner if who.kind == "student" else "")
    return nb


@router.get("")
async def every(request: Request, authorization: Annotated[str | None, Header()] = None) -> list[dict[str, Any]]:
    """Every notebook of the lab, with its owner (instructor)."""
    from .people import instructor

    lab = lab_of(request)
    await instructor(lab, authorization)
    return await asyncio.to_thread(lab.runs.store.notebooks)


async def readable(request: Request, nid: str, authorization: str | None) -> dict[str, Any]:
    """The notebook, if the asker may read (or write into) it: a student's is theirs and the instructor's."""
    nb = await asyncio.to_thread(lab_of(request).runs.store.notebook, nid)
    if nb is None:
        raise HTTPException(404, detail=f"no notebook {nid!r}")
    await may_use(request, nb, authorization)
    return nb


async def may_use(request: Request, nb: dict[str, Any], authorization: str | None) -> None:
    """401 (not signed in) or 403 (another student) for a student's notebook; anyone may use an unowned one."""
    if nb.get("owner"):
        who = await person(lab_of(request), authorization, request)
        if who.kind == "anyone":
            raise HTTPException(401, detail="this notebook is a student's: sign in as them (join the class on the "
                                            "page) or send their token", headers={"WWW-Authenticate": "Bearer"})
        if who.kind != "instructor" and who.owner != nb["owner"]:
            raise HTTPException(403, detail="this notebook is another student's")


async def _load(request: Request, nid: str, authorization: str | None) -> tuple[dict[str, Any], list[dict[str, Any]]]:
    nb = await readable(request, nid, authorization)
    return nb, await lab_of(request).runs.list(None, nid)


@router.get("/{nid}")
async def get_notebook(nid: Id, request: Request,
                       authorization: Annotated[str | None, Header()] = None) -> dict[str, Any]:
    """The notebook, its runs (oldest first), the session of its latest run, and the lab's tables."""
    nb, runs = await _load(request, nid, authorization)
    tables = await asyncio.to_thread(notebook_tables, runs)
    return finite(nb | {"session_id": runs[-1]["session_id"] if runs else None, "runs": runs, "tables": tables})


@router.get("/{nid}/report", response_model=None)
async def report(nid: Id, request: Request, format: Literal["html", "ipynb", "zip"] = "html",
                 authorization: Annotated[str | None, Header()] = None) -> Response:
    """The report: self-contained HTML (tables and plots), a Jupyter notebook that recomputes the tables
    with gantry_core, or a zip of both with every run's data (CSV and MAT)."""
    nb, runs = await _load(request, nid, authorization)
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
