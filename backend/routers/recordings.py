"""Recordings: labelled windows of a session's samples, as JSON, CSV or MATLAB files."""

from __future__ import annotations

import json
from typing import Annotated, Any, Literal

from fastapi import APIRouter, HTTPException, Path, Request
from fastapi.responses import Response

from ..export import file_name, to_csv, to_mat
from ..lab import Lab
from ..schemas.common import ErrorOut

router = APIRouter(prefix="/api/recordings", tags=["recordings"],
                   responses={404: {"model": ErrorOut, "description": "no such recording"}})


def lab_of(request: Request) -> Lab:
    return request.app.state.lab


@router.get("")
def list_recordings(request: Request, session_id: str | None = None) -> list[dict[str, Any]]:
    """Every recording (or one session's), oldest first."""
    storage = lab_of(request).storage
    assert storage is not None
    return storage.recordings(session_id)


@router.get("/{rid}")
def get_recording(rid: Annotated[str, Path(max_length=64)], request: Request,
                  format: Literal["json", "csv", "mat"] = "json") -> Response:
    """The samples at the full loop rate: t (s), x_c (m), alpha (rad), v (V)."""
    storage = lab_of(request).storage
    assert storage is not None
    rec = storage.recording(rid)
    if rec is None:
        raise HTTPException(404, detail=f"no recording {rid}")
    data = storage.recording_samples(rec)
    name = file_name(rec)
    if format == "csv":
        return Response(to_csv(rec, data), media_type="text/csv",
                        headers={"Content-Disposition": f'attachment; filename="{name}.csv"'})
    if format == "mat":
        return Response(to_mat(rec, data), media_type="application/x-matlab-data",
                        headers={"Content-Disposition": f'attachment; filename="{name}.mat"'})
    body = rec | {"t_s": data[:, 0].tolist(), "x_m": data[:, 1].tolist(), "alpha_rad": data[:, 2].tolist(),
                  "v": data[:, 3].tolist()}
    return Response(json.dumps(body), media_type="application/json")
