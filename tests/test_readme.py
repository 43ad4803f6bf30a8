"""The README's examples, run as a reader would run them: its curl commands against a real server, its Python."""

from __future__ import annotations

import ast
import json
import re
import shutil
import subprocess
import sys
import time
from pathlib import Path

import httpx
import pytest

from .conftest import running_server

README = (Path(__file__).resolve().parents[1] / "README.md").read_text()


def blocks(lang: str) -> list[str]:
    return re.findall(rf"```{lang}\n(.*?)```", README, flags=re.S)


@pytest.mark.skipif(shutil.which("curl") is None, reason="curl is not installed")
def test_the_curl_examples_answer_as_the_readme_says(tmp_path):
    gains, simulation, sine_run, explore = (b for b in blocks("bash") if "curl" in b)
    with running_server(tmp_path, twin_speed=4.0) as base:  # 8x once starved the server's keep-alive
        run = lambda cmd: subprocess.run(["bash", "-c", cmd.replace("http://127.0.0.1:8000", base)],  # noqa: E731
                                         capture_output=True, text=True, timeout=60, check=True).stdout
        got = json.loads(run(gains))
        promised = json.loads(re.search(r'"K":(\[.*?\])', gains).group(1))  # the comment under the command
        assert got["K"] == pytest.approx(promised, abs=0.006)
        metrics = ast.literal_eval(run(simulation).strip())
        started = json.loads(run(sine_run))  # no heartbeat from this script: the run is unattended
        assert started["state"] == "queued"
        with httpx.Client(base_url=base) as c:
            deadline = time.monotonic() + 60
            while (done := c.get(f"/api/runs/{started['id']}").json())["state"] in ("queued", "running"):
                assert time.monotonic() < deadline
                time.sleep(0.2)
            notebook = c.get(f"/api/notebooks/{done['notebook_id']}").json()
        lines = [json.loads(line) for line in run(explore).splitlines()]
    head, *cells, last = lines
    assert head["cells"] == 400 and last["type"] == "done" and sum(len(c["cells"]) for c in cells) == 400
    pins = {p["name"]: p["feasible"] for p in head["pins"]}
    assert pins == {"table 7": False, "table 8": True}  # the map of part (iv): Table 7 chattered on the rig
    assert done["state"] == "done", done["reason"]
    assert done["result"]["gain_rad_per_v"] == pytest.approx(0.0635, rel=0.05)  # Table 4's Bode |G| at 3 rad/s
    assert notebook["title"] == "group 7" and len(notebook["tables"][2]["rows"]) == 1
    assert metrics["x_final_m"] == pytest.approx(0.5, abs=0.002)
    assert metrics["alpha_settling_time_s"] == pytest.approx(2.19, rel=0.05)  # Table 8 (simulated)


def test_the_python_example_runs_and_prints_the_reports_numbers():
    (example,) = blocks("python")
    out = subprocess.run([sys.executable, "-c", example], capture_output=True, text=True, timeout=120,
                         check=True).stdout
    assert out.startswith("4.754")  # omega_p, eq. (11)
    assert "112.42" in out and "-134.13" in out  # Table 8's K
    assert out.rstrip().endswith("[]")  # no events: no saturation, no X_MAX trip
