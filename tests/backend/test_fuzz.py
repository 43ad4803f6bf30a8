"""Schema fuzzing with schemathesis over every operation of a real server: no server error, no response that
breaks the OpenAPI document (status, content type, headers, body), no hang."""

from __future__ import annotations

import subprocess
import sys
from pathlib import Path

import httpx
import pytest

from ..conftest import INSTRUCTOR, INSTRUCTOR_KEY, running_server, warm

ST = Path(sys.executable).with_name("st")
CHECKS = ("not_a_server_error,status_code_conformance,content_type_conformance,response_headers_conformance,"
          "response_schema_conformance")


# two depths: the default tier's quick pass (every operation's examples and boundary cases, and a few generated
# ones) and the deep tier's (40 generated cases a phase and operation: about 3 min a role on 2 cores, which the
# default tier cannot afford). One fixed seed (it once found a ragged Q giving 500, now a 422), so every machine
# fuzzes the same cases; a second seed doubled the suite's longest test for no find since
DEPTHS = {"quick": 8, "deep": 40}
# the coverage phase (every schema's boundary values: 4,225 requests, 25 s of the quick pass's 35) once in the
# default tier, as the instructor: the one role every operation's handler answers, where a body's boundary values
# reach the code; anyone and a student are refused most operations at the door, which their examples and
# generated cases test. The deep tier runs every phase as every role.
PHASES = {(depth, who): "examples,coverage,fuzzing" if depth == "deep" or who == "instructor" else "examples,fuzzing"
          for depth in DEPTHS for who in ("anyone", "instructor", "student")}


@pytest.mark.slow
@pytest.mark.parametrize("seed", [3])
@pytest.mark.parametrize("depth", ["quick", pytest.param("deep", marks=pytest.mark.deep)])
# as anyone, as the instructor and as a student of a class (their token from POST /api/auth/join): each sees
# operations the others are refused at the door (the instructor's lists, a student's own data)
@pytest.mark.parametrize("who", ["anyone", "instructor", "student"])
def test_schemathesis_finds_no_server_error_and_no_nonconforming_response(tmp_path, seed, who, depth):
    # a small CPU budget (25 twin runs of 8 s a request): the fuzzer still reaches every operation's happy path
    # with small requests, and a 2,500-cell map or an auto-tune (seconds each) is a quick 422
    with running_server(tmp_path, max_sessions=64, max_sessions_per_client=64, cpu_budget_steps=200_000) as base:
        warm(base)  # its rig and design processes up: a loaded machine once took 10 s over the first openapi.json
        headers: list[str] = []
        if who == "instructor":
            headers = ["-H", f"Authorization: Bearer {INSTRUCTOR_KEY}"]
        elif who == "student":
            code = httpx.post(f"{base}/api/classes", headers=INSTRUCTOR, timeout=30).json()["code"]
            token = httpx.post(f"{base}/api/auth/join", json={"code": code, "name": "Fuzz"}, timeout=30).json()["token"]
            headers = ["-H", f"Authorization: Bearer {token}"]
        run = subprocess.run(
            [str(ST), "run", f"{base}/openapi.json", "--checks", CHECKS, "--max-examples", str(DEPTHS[depth]),
             "--phases", PHASES[depth, who], "--request-timeout", "10", "--workers", "2", "--seed", str(seed),
             "--generation-database", "none", "--no-color", *headers],  # no example database: the same cases everywhere
            capture_output=True, text=True, timeout=900)
    tail = run.stdout[-6000:]
    assert run.returncode == 0, tail
    assert "No issues found" in run.stdout or " passed" in run.stdout, tail
