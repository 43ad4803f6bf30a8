"""Lab notebooks: a student's (or group's) record of the lab, its tables filled from its runs, and reports."""

from __future__ import annotations

import asyncio
import uuid
from typing import Annotated, Any, Literal

from fastapi import APIRouter, Body, Header, HTTPException, Path, Query, Request
from fastapi.responses import HTMLResponse, Response

from gantry_core.notebook import notebook_tables

from ...errors import finite
from ...runs import typeset
from ...runs.jupyter import notebook_json
from ...runs.report import contents, html_report, zip_report
from ...schemas.common import ErrorOut
from ...schemas.runs import NotebookIn, NotebookPatch, PartnerIn
from ..auth import lab_of, person
from ..errors import unprocessable

router = APIRouter(prefix="/api/notebooks", tags=["notebooks"], responses={
    401: {"model": ErrorOut, "description": "a student's notebook, asked without signing in"},
    403: {"model": ErrorOut, "description": "another student's notebook (or, for the list, not the instructor)"},
    404: {"model": ErrorOut, "description": "no such notebook"}})
Id = Annotated[str, Path(min_length=1, max_length=40)]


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
    from ..auth import instructor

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
    """The notebook (with its report's authors, section, discussion and the runs it leaves out), its runs
    (oldest first), the session of its latest run, and the lab's tables."""
    nb, runs = await _load(request, nid, authorization)
    tables = await asyncio.to_thread(notebook_tables, runs)
    return finite(nb | {"authors": await authors(request, nb), "session_id": runs[-1]["session_id"] if runs else None,
                        "runs": runs, "tables": tables})


@router.patch("/{nid}")
async def update(nid: Id, body: NotebookPatch, request: Request,
                 authorization: Annotated[str | None, Header()] = None) -> dict[str, Any]:
    """Change the title, the section, a part's discussion, where failed runs go (``failed_runs``: "appendix"
    or "drop") and which runs the report leaves out (``left_out``: run ids of this notebook)."""
    await readable(request, nid, authorization)
    changes = body.model_dump(exclude_none=True)
    if "left_out" in changes:
        ours = {r["id"] for r in await lab_of(request).runs.list(None, nid)}
        stray = [x for x in changes["left_out"] if x not in ours]
        if stray:
            raise unprocessable("left_out", f"not runs of this notebook: {', '.join(stray[:5])}")
        changes["left_out"] = list(dict.fromkeys(changes["left_out"]))
    nb = await asyncio.to_thread(lab_of(request).runs.store.update_notebook, nid, changes)
    if nb is None:
        raise HTTPException(404, detail=f"no notebook {nid!r}")
    return nb


@router.post("/{nid}/partners", status_code=201)
async def add_partner(nid: Id, body: PartnerIn, request: Request,
                      authorization: Annotated[str | None, Header()] = None) -> dict[str, Any]:
    """Add a lab partner, by the name they joined the owner's class with: the report names them beside the
    owner. A notebook made without signing in has no class to take partners from (409)."""
    lab = lab_of(request)
    nb = await readable(request, nid, authorization)
    if not nb.get("owner", "").startswith("student:"):
        raise HTTPException(409, detail="this notebook has no class to take partners from: join the class on the "
                                        "page and start a notebook signed in")
    found = await asyncio.to_thread(lab.people.classmates, nb["owner"], body.name)
    if not found:
        raise unprocessable("name", f"nobody named {body.name.strip()!r} has joined your class (other than you)")
    sid, name = found[0]
    partners = [p for p in nb["partners"] if p["id"] != sid] + [{"id": sid, "name": name}]
    return await asyncio.to_thread(lab.runs.store.update_notebook, nid, {"partners": partners}) or nb


@router.delete("/{nid}/partners/{student_id}")
async def remove_partner(nid: Id, student_id: Annotated[str, Path(min_length=1, max_length=40)], request: Request,
                         authorization: Annotated[str | None, Header()] = None) -> dict[str, Any]:
    """Take a lab partner off the notebook (404 if they are not on it)."""
    nb = await readable(request, nid, authorization)
    partners = [p for p in nb["partners"] if p["id"] != student_id]
    if len(partners) == len(nb["partners"]):
        raise HTTPException(404, detail=f"no partner {student_id!r} on this notebook")
    return await asyncio.to_thread(lab_of(request).runs.store.update_notebook, nid, {"partners": partners}) or nb


async def authors(request: Request, nb: dict[str, Any]) -> list[str]:
    """The report's authors: the notebook's owner, then the partners they added."""
    owner = await asyncio.to_thread(lab_of(request).people.name_of, nb.get("owner") or "")
    return [n for n in [owner if owner != "instructor" else "", *(p["name"] for p in nb["partners"])] if n]


@router.get("/{nid}/report", response_model=None)
async def report(nid: Id, request: Request, format: Literal["pdf", "html", "ipynb", "zip"] = "html",
                 failed_runs: Annotated[Literal["appendix", "drop"] | None, Query(
                     description="failed and interrupted runs in an appendix or left out (default: the "
                                 "notebook's setting)")] = None,
                 authorization: Annotated[str | None, Header()] = None) -> Response:
    """The report: a typeset PDF to hand in, the same as self-contained HTML, a Jupyter notebook that recomputes
    the tables with gantry_core, or a zip of all three with every run's data (CSV and MAT)."""
    nb, runs = await _load(request, nid, authorization)
    storage = lab_of(request).storage
    assert storage is not None
    base = str(request.base_url).rstrip("/")
    tables = await asyncio.to_thread(notebook_tables, runs)
    names = await authors(request, nb)
    name = f"gantry-notebook-{nid}"
    if format == "html":
        c = await asyncio.to_thread(contents, nb, runs, storage, names, failed_runs)
        return HTMLResponse(html_report(c))
    if format == "pdf":
        c = await asyncio.to_thread(contents, nb, runs, storage, names, failed_runs)
        return Response(await asyncio.to_thread(typeset.pdf, c), media_type="application/pdf",
                        headers={"Content-Disposition": f'inline; filename="{name}.pdf"'})
    if format == "ipynb":
        text = await asyncio.to_thread(notebook_json, nb, runs, base, tables)
        return Response(text, media_type="application/x-ipynb+json",
                        headers={"Content-Disposition": f'attachment; filename="{name}.ipynb"'})

    def both() -> tuple[str, bytes]:
        c = contents(nb, runs, storage, names, failed_runs)
        return html_report(c), typeset.pdf(c)

    page, printed = await asyncio.to_thread(both)
    data = await asyncio.to_thread(zip_report, nb, runs, tables, storage, base, page, printed)
    return Response(data, media_type="application/zip",
                    headers={"Content-Disposition": f'attachment; filename="{name}.zip"'})
