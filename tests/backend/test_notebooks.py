"""A lab notebook filled by runs on a real server: its tables, its HTML report in Chromium, its Jupyter
notebook executed headless, its zip."""

from __future__ import annotations

import io
import json
import math
import zipfile
from collections.abc import Iterator
from pathlib import Path

import httpx
import nbformat
import numpy as np
import pytest
from nbclient import NotebookClient
from scipy.io import loadmat

from gantry_core import LinearModel, frequency_response

from ..conftest import running_server
from .test_runs import K5, K8, Op

pytestmark = pytest.mark.slow


@pytest.fixture(scope="module")
def lab(tmp_path_factory: pytest.TempPathFactory) -> Iterator[tuple[httpx.Client, dict, list[dict]]]:
    """A notebook with one run of each part, made on a twin running 16 times faster than real time."""
    with running_server(tmp_path_factory.mktemp("nb"), twin_speed=16.0) as base, \
            httpx.Client(base_url=base, timeout=60) as c:
        r = c.post("/api/notebooks", json={"title": "group 7, Tuesday"})
        assert r.status_code == 201, r.text
        nid = r.json()["id"]
        op = Op(c, base, unattended=True)
        plans = [{"plan": "free_swing", "alpha0_deg": 8, "duration_s": 10},
                 {"plan": "sine_test", "amplitude_v": 0.5, "omega_rad_s": 3.0},
                 {"plan": "tap_response", "K": K5},
                 {"plan": "step_response", "K": K8, "target_m": 0.5, "start_m": 0.0}]
        runs = []
        for plan in plans:
            runs.append(op.finish(op.run(plan | {"notebook_id": nid}).json()["id"]))
            assert runs[-1]["state"] == "done", runs[-1]["reason"]
        op.close()
        c.base = base  # type: ignore[attr-defined]
        yield c, c.get(f"/api/notebooks/{nid}").json(), runs


def table(nb: dict, tid: str) -> dict:
    return next(t for t in nb["tables"] if t["id"] == tid)


def test_the_notebook_fills_the_labs_tables_from_its_runs(lab):
    c, nb, runs = lab
    assert nb["title"] == "group 7, Tuesday" and [r["id"] for r in nb["runs"]] == [r["id"] for r in runs]
    assert nb["session_id"] == runs[-1]["session_id"]
    t1 = table(nb, "table1")["rows"]
    assert t1[0][1] == pytest.approx(4.7543, abs=2e-4)  # eq. (11), the report's Table 1
    assert t1[1][1] == pytest.approx(runs[0]["result"]["omega_p_rad_s"]) and t1[1][3] == runs[0]["id"]
    t2 = table(nb, "table2")["rows"]
    assert t2[0][1] == pytest.approx(4.8065, abs=1e-3) and t2[1][1] == pytest.approx(0.0352, abs=2e-4)
    assert t2[2][1] == pytest.approx(4.8, abs=0.05)  # Table 3: the Bode plot's peak
    (row4,) = table(nb, "table4")["rows"]
    assert row4[0] == 3.0 and row4[2] == pytest.approx(0.064, abs=0.001)  # Table 4's Bode |G| at 3 rad/s
    assert row4[3] == pytest.approx(float(frequency_response(LinearModel.from_params(), [3.0]).magnitude[0]), rel=0.05)
    (row56,) = table(nb, "table5_6")["rows"]
    assert row56[0] == pytest.approx(math.pi / 2, abs=0.02)
    assert "-1.82+1.91i" in row56[1] and row56[3] == pytest.approx(row56[4], rel=0.02)
    (row78,) = table(nb, "table7_8")["rows"]
    assert row78[3] == pytest.approx(2.19, abs=0.15) and row78[8] == pytest.approx(0.5, abs=0.005)
    assert c.get("/api/notebooks/nope").status_code == 404
    assert c.get("/api/runs", params={"notebook_id": nb["id"]}).json()[0]["id"] == runs[0]["id"]


def test_the_html_report_opens_offline_in_chromium_with_every_table_and_plot(lab, browser, tmp_path):
    c, nb, _ = lab
    r = c.get(f"/api/notebooks/{nb['id']}/report", params={"format": "html"})
    assert r.status_code == 200 and r.headers["content-type"].startswith("text/html")
    path = tmp_path / "report.html"
    path.write_text(r.text)
    ctx = browser.new_context()
    page = ctx.new_page()
    requests: list[str] = []
    page.on("request", lambda q: requests.append(q.url))
    page.goto(path.as_uri())
    assert requests == [path.as_uri()], "the report fetches nothing"
    ids = page.eval_on_selector_all("table", "ts => ts.map(t => t.id)")
    assert ids == ["table1", "table2", "table4", "table5_6", "table7_8"]
    assert page.locator("figure svg").count() == 4  # free swing, sine test, tap and step: measured (and predicted)
    assert page.locator("#table5_6 tbody tr").count() == 1
    assert "group 7, Tuesday" in page.title()
    ctx.close()


def _execute(book: nbformat.NotebookNode, cwd: Path) -> dict:
    NotebookClient(book, timeout=120, kernel_name="python3", resources={"metadata": {"path": str(cwd)}}).execute()
    out = book.cells[-1].outputs[0]["text"]
    return json.loads(out)


def test_the_jupyter_notebook_executes_and_reproduces_the_tables(lab, tmp_path):
    c, nb, _ = lab
    r = c.get(f"/api/notebooks/{nb['id']}/report", params={"format": "ipynb"})
    assert r.status_code == 200
    got = _execute(nbformat.reads(r.text, as_version=4), tmp_path)  # no data/ here: it fetches from the server
    assert max(got["worst_relative_difference"].values()) < 1e-6
    assert [t["id"] for t in got["tables"]] == [t["id"] for t in nb["tables"]]


def test_the_zip_holds_the_report_the_notebook_and_every_runs_data(lab, tmp_path):
    c, nb, runs = lab
    r = c.get(f"/api/notebooks/{nb['id']}/report", params={"format": "zip"})
    assert r.status_code == 200 and r.headers["content-type"] == "application/zip"
    z = zipfile.ZipFile(io.BytesIO(r.content))
    recs = [run["recording_id"] for run in runs]
    assert set(z.namelist()) == {"report.html", "report.ipynb", "runs.json", "README.txt",
                                 *(f"data/{x}.csv" for x in recs), *(f"data/{x}.mat" for x in recs)}
    z.extractall(tmp_path)
    stored = json.loads((tmp_path / "runs.json").read_text())
    assert [x["id"] for x in stored["runs"]] == [x["id"] for x in runs]
    for x in recs:
        csv = np.loadtxt((tmp_path / f"data/{x}.csv").read_text().splitlines()[2:], delimiter=",")
        mat = loadmat(tmp_path / f"data/{x}.mat")
        assert mat["t"].shape[0] == csv.shape[0] and np.allclose(mat["alpha"][:, 0], csv[:, 2])
        assert np.all(np.diff(csv[:, 0]) < 1.5e-3), "full rate, no gap"
    book = nbformat.read(tmp_path / "report.ipynb", as_version=4)
    book.cells[1].source = book.cells[1].source.replace(c.base, "http://127.0.0.1:9")  # type: ignore[attr-defined]
    got = _execute(book, tmp_path)  # the server out of reach: the notebook reads data/
    assert max(got["worst_relative_difference"].values()) < 1e-6
