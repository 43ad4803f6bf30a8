"""A lab notebook filled by runs on a real server: its tables, its HTML report in Chromium, its Jupyter
notebook executed headless, its zip."""

from __future__ import annotations

import io
import json
import math
import re
import subprocess
import zipfile
from collections.abc import Iterator
from pathlib import Path

import httpx
import nbformat
import numpy as np
import pytest
from nbclient import NotebookClient
from scipy.io import loadmat

from backend.web.routers.sessions import COOKIE
from gantry_core import LinearModel, frequency_response

from ..conftest import INSTRUCTOR, running_server
from .test_runs import K5, K8, Op, auth

pytestmark = pytest.mark.slow


@pytest.fixture(scope="module")
def lab(tmp_path_factory: pytest.TempPathFactory) -> Iterator[tuple[httpx.Client, dict, list[dict]]]:
    """Ada's notebook (Grace is in her class) with one run of each part and a tap run aborted at once, made on a
    twin running 16 times faster than real time."""
    with running_server(tmp_path_factory.mktemp("nb"), twin_speed=16.0) as base:
        code = httpx.post(base + "/api/classes", headers=INSTRUCTOR, timeout=30).json()["code"]
        ada, grace = (httpx.post(base + "/api/auth/join", json={"code": code, "name": n}, timeout=30).json()
                      for n in ("Ada Lovelace", "Grace Hopper"))
        with httpx.Client(base_url=base, timeout=60, headers=auth(ada["token"])) as c:
            r = c.post("/api/notebooks", json={"title": "group 7, Tuesday"})
            assert r.status_code == 201, r.text
            nid = r.json()["id"]
            op = Op(c, base, unattended=True)
            op.token = ada["token"]  # her own token operates her session and writes in her notebook
            plans = [{"plan": "free_swing", "alpha0_deg": 8, "duration_s": 10},
                     {"plan": "sine_test", "amplitude_v": 0.5, "omega_rad_s": 3.0},
                     {"plan": "tap_response", "K": K5},
                     {"plan": "step_response", "K": K8, "target_m": 0.5, "start_m": 0.0}]
            runs = []
            for plan in plans:
                runs.append(op.finish(op.run(plan | {"notebook_id": nid}).json()["id"]))
                assert runs[-1]["state"] == "done", runs[-1]["reason"]
            aborted = op.run({"plan": "tap_response", "K": K5, "notebook_id": nid}).json()["id"]
            r = c.delete(f"/api/runs/{aborted}", headers=auth(op.token))
            assert r.status_code == 200, r.text
            assert op.finish(aborted)["state"] == "interrupted"
            op.close()
            c.base = base  # type: ignore[attr-defined]
            c.people = {"ada": ada, "grace": grace, "code": code}  # type: ignore[attr-defined]
            c.aborted = aborted  # type: ignore[attr-defined]
            yield c, c.get(f"/api/notebooks/{nid}").json(), runs


def table(nb: dict, tid: str) -> dict:
    return next(t for t in nb["tables"] if t["id"] == tid)


def test_the_notebook_fills_the_labs_tables_from_its_runs(lab):
    c, nb, runs = lab
    assert nb["title"] == "group 7, Tuesday" and [r["id"] for r in nb["runs"]][:4] == [r["id"] for r in runs]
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
    ids = page.eval_on_selector_all("table:not(.matrix)", "ts => ts.map(t => t.id)")
    assert ids == [f"table-{n}" for n in range(1, 9)]
    assert page.locator("figure svg").count() == 4  # free swing, sine test, tap and step: measured (and predicted)
    assert page.locator("#table-6 tbody tr").count() == 6
    assert "group 7, Tuesday" in page.title()
    ctx.close()


def _execute(book: nbformat.NotebookNode, cwd: Path) -> dict:
    NotebookClient(book, timeout=120, kernel_name="python3", resources={"metadata": {"path": str(cwd)}}).execute()
    out = book.cells[-1].outputs[0]["text"]
    return json.loads(out)


def test_the_jupyter_notebook_executes_and_reproduces_the_tables(lab, tmp_path, monkeypatch):
    c, nb, _ = lab
    r = c.get(f"/api/notebooks/{nb['id']}/report", params={"format": "ipynb"})
    assert r.status_code == 200
    assert c.headers["authorization"].split()[1] not in r.text  # the student's token is never in the file
    # no data/ here: it fetches from the server, with the student's token from the environment (their
    # recordings are private: without it the server answers 401)
    monkeypatch.setenv("GANTRY_TOKEN", c.headers["authorization"].split()[1])
    got = _execute(nbformat.reads(r.text, as_version=4), tmp_path)
    assert max(got["worst_relative_difference"].values()) < 1e-6
    assert [t["id"] for t in got["tables"]] == [t["id"] for t in nb["tables"]]


def test_the_zip_holds_the_report_the_notebook_and_every_runs_data(lab, tmp_path):
    c, nb, _ = lab
    r = c.get(f"/api/notebooks/{nb['id']}/report", params={"format": "zip"})
    assert r.status_code == 200 and r.headers["content-type"] == "application/zip"
    z = zipfile.ZipFile(io.BytesIO(r.content))
    recs = [run["recording_id"] for run in nb["runs"] if run["recording_id"]]
    assert set(z.namelist()) == {"report.html", "report.pdf", "report.ipynb", "runs.json", "README.txt",
                                 *(f"data/{x}.csv" for x in recs), *(f"data/{x}.mat" for x in recs)}
    z.extractall(tmp_path)
    stored = json.loads((tmp_path / "runs.json").read_text())
    assert [x["id"] for x in stored["runs"]] == [x["id"] for x in nb["runs"]]
    for x in recs:
        csv = np.loadtxt((tmp_path / f"data/{x}.csv").read_text().splitlines()[2:], delimiter=",")
        mat = loadmat(tmp_path / f"data/{x}.mat")
        assert mat["t"].shape[0] == csv.shape[0] and np.allclose(mat["alpha"][:, 0], csv[:, 2])
        assert np.all(np.diff(csv[:, 0]) < 1.5e-3), "full rate, no gap"
    book = nbformat.read(tmp_path / "report.ipynb", as_version=4)
    book.cells[1].source = book.cells[1].source.replace(c.base, "http://127.0.0.1:9")  # type: ignore[attr-defined]
    got = _execute(book, tmp_path)  # the server out of reach: the notebook reads data/
    assert max(got["worst_relative_difference"].values()) < 1e-6


# ---- the report to hand in -------------------------------------------------------------------------------------

def pdf_text(pdf: bytes, tmp_path: Path) -> tuple[dict[str, str], str]:
    """pdfinfo's fields and pdftotext's text (in reading order, U+2212 minus read as '-')."""
    path = tmp_path / "report.pdf"
    path.write_bytes(pdf)
    info = subprocess.run(["pdfinfo", str(path)], capture_output=True, text=True, check=True).stdout
    text = subprocess.run(["pdftotext", "-layout", str(path), "-"], capture_output=True, text=True, check=True).stdout
    fields = dict(line.split(":", 1) for line in info.splitlines() if ":" in line)
    return {k.strip(): v.strip() for k, v in fields.items()}, text.replace("\u2212", "-")


def test_partners_are_added_by_name_from_the_owners_class(lab):
    c, nb, _ = lab
    grace = c.people["grace"]  # type: ignore[attr-defined]
    r = c.post(f"/api/notebooks/{nb['id']}/partners", json={"name": " grace hopper "})
    assert r.status_code == 201, r.text
    assert r.json()["partners"] == [{"id": grace["student_id"], "name": "Grace Hopper"}]
    r = c.post(f"/api/notebooks/{nb['id']}/partners", json={"name": "Grace Hopper"})  # twice: still once
    assert [p["name"] for p in r.json()["partners"]] == ["Grace Hopper"]
    r = c.post(f"/api/notebooks/{nb['id']}/partners", json={"name": "Alan Turing"})
    assert r.status_code == 422 and r.json()["detail"][0]["loc"] == ["body", "name"], r.text
    assert c.post(f"/api/notebooks/{nb['id']}/partners", json={"name": "Ada Lovelace"}).status_code == 422  # herself
    other = httpx.post(c.base + "/api/classes", headers=INSTRUCTOR).json()["code"]  # type: ignore[attr-defined]
    httpx.post(c.base + "/api/auth/join", json={"code": other, "name": "Edsger Dijkstra"})  # type: ignore[attr-defined]
    assert c.post(f"/api/notebooks/{nb['id']}/partners", json={"name": "Edsger Dijkstra"}).status_code == 422
    as_grace = httpx.post(f"{c.base}/api/notebooks/{nb['id']}/partners", json={"name": "Grace Hopper"},  # type: ignore[attr-defined]
                          headers=auth(grace["token"]))
    assert as_grace.status_code == 403, "only the owner (or the instructor) edits the notebook"
    unowned = httpx.post(c.base + "/api/notebooks", json={"title": "practice"}).json()["id"]  # type: ignore[attr-defined]
    r = httpx.post(f"{c.base}/api/notebooks/{unowned}/partners", json={"name": "Grace Hopper"})  # type: ignore[attr-defined]
    assert r.status_code == 409 and "class" in r.json()["detail"]
    assert c.delete(f"/api/notebooks/{nb['id']}/partners/nobody").status_code == 404
    r = c.post(f"/api/notebooks/{nb['id']}/partners", json={"name": "Grace Hopper"})
    assert r.status_code == 201


def test_the_notebook_keeps_section_discussion_and_the_runs_left_out(lab):
    c, nb, _ = lab
    r = c.patch(f"/api/notebooks/{nb['id']}", json={"section": "Tuesday 2 pm, bench 3",
                                                     "discussion": {"iii": "The tap settles in about 2 s."}})
    assert r.status_code == 200, r.text
    r = c.patch(f"/api/notebooks/{nb['id']}", json={"discussion": {"i": "ω_p within 1 % of eq. (11)."}})
    got = c.get(f"/api/notebooks/{nb['id']}").json()
    assert got["section"] == "Tuesday 2 pm, bench 3" and got["failed_runs"] == "appendix" and got["left_out"] == []
    # the fixture's notebook is the module's: another test may have written another part's discussion
    assert got["discussion"]["i"] == "ω_p within 1 % of eq. (11)."
    assert got["discussion"]["iii"] == "The tap settles in about 2 s."
    for body, field in [({"left_out": ["not-a-run"]}, "left_out"), ({"discussion": {"v": "x"}}, "discussion"),
                        ({"failed_runs": "hide"}, "failed_runs"), ({"section": "x" * 101}, "section")]:
        r = c.patch(f"/api/notebooks/{nb['id']}", json=body)
        assert r.status_code == 422 and field in r.json()["detail"][0]["loc"], (body, r.text)


def test_the_pdf_report_names_the_students_and_holds_the_model_and_every_table(lab, tmp_path):
    c, nb, runs = lab
    c.post(f"/api/notebooks/{nb['id']}/partners", json={"name": "Grace Hopper"})
    c.patch(f"/api/notebooks/{nb['id']}", json={"section": "Tuesday 2 pm, bench 3", "failed_runs": "appendix",
                                                 "left_out": [], "discussion": {"iii": "The tap settles in about 2 s."}})
    r = c.get(f"/api/notebooks/{nb['id']}/report", params={"format": "pdf"})
    assert r.status_code == 200 and r.headers["content-type"] == "application/pdf", r.text[:300]
    info, text = pdf_text(r.content, tmp_path)
    assert int(info["Pages"]) >= 3 and info["Title"] == "group 7, Tuesday"
    assert "Ada Lovelace" in info["Author"] and "Grace Hopper" in info["Author"]
    head = text[:text.index("The model")]
    assert "Ada Lovelace, Grace Hopper" in head and "Tuesday 2 pm, bench 3" in head
    A = LinearModel.from_params().A
    for v in (A[2, 1], A[2, 2], A[3, 1], A[3, 2]):  # the model's A, as the report prints it (eq. 7)
        assert f"{v:.4f}" in text, f"{v:.4f}"
    line = next(x for x in text.splitlines() if "Eigenvalues of A" in x)  # eq. (13): 0, -0.17 ± 4.8i, -11.4
    printed = [float(v) for v in re.findall(r"-?\d+\.?\d*", line.split(":", 1)[1])]
    eig = np.linalg.eigvals(A)
    assert sorted(printed) == pytest.approx(sorted([*eig.real, *np.abs(eig.imag[np.abs(eig.imag) > 1e-9])]),
                                            abs=0.006)
    for n in range(1, 9):
        assert f"Table {n}:" in text
    assert "ω" in text and "ζ" in text and "α" in text and "τ" in text
    assert "tau_s" not in text and "alphadot" not in text
    k = runs[2]["result"]["K"]
    assert f"{k[0]:.2f}" in text and f"{k[0]:.5f}" not in text  # K to 4 significant figures: 40.13
    ts = runs[2]["result"]["metrics"]["alpha_settling_time_s"]["measured"]
    assert f"{ts:.3f}" in text  # times to the millisecond
    part3 = text[text.index("Part (iii)"):text.index("Part (iv)")]
    assert "V (V)" in part3 and "α (deg)" in part3, "part (iii) has its α, x_c and V plot"
    assert "The tap settles in about 2 s." in part3
    aborted = c.aborted  # type: ignore[attr-defined]
    appendix = text.index("Appendix: failed and interrupted runs")
    assert aborted not in text[:appendix] and aborted in text[appendix:] and "interrupted" in text[appendix:]

    dropped = c.get(f"/api/notebooks/{nb['id']}/report", params={"format": "pdf", "failed_runs": "drop"})
    _, text = pdf_text(dropped.content, tmp_path)
    assert aborted not in text and "Appendix" not in text
    c.patch(f"/api/notebooks/{nb['id']}", json={"left_out": [runs[2]["id"]]})  # the student leaves the tap out
    try:
        _, text = pdf_text(c.get(f"/api/notebooks/{nb['id']}/report", params={"format": "pdf"}).content, tmp_path)
        assert runs[2]["id"] not in text and "No tap response kept." in text and runs[3]["id"] in text
    finally:
        c.patch(f"/api/notebooks/{nb['id']}", json={"left_out": []})


def test_the_exported_report_opens_in_chromium_and_shows_the_names(lab, browser, tmp_path):
    """On the page (signed in as the owner): the discussion is written there and saved in the notebook, and the
    report exported then opens, as PDF and as HTML, with the students' names."""
    c, nb, _ = lab
    c.post(f"/api/notebooks/{nb['id']}/partners", json={"name": "Grace Hopper"})
    base = c.base  # type: ignore[attr-defined]
    ctx = browser.new_context()
    ctx.add_cookies([{"name": COOKIE, "value": c.people["ada"]["token"], "url": base,  # type: ignore[attr-defined]
                      "httpOnly": True, "sameSite": "Strict"}])
    page = ctx.new_page()
    page.goto(f"{base}/#notebook={nb['id']}")
    page.wait_for_function(f"window.gantry.notebook.id === {nb['id']!r} && window.gantry.notebook.data !== null")
    assert "Ada Lovelace" in page.locator("#report-authors").inner_text()
    assert "Grace Hopper" in page.locator("#report-authors").inner_text()
    page.locator("#report-details summary").click()
    with page.expect_response(lambda q: q.request.method == "PATCH") as patched:
        page.locator("#report-section").fill("Thursday lab, bench 2")
        page.locator("#report-section").blur()
    assert patched.value.status == 200 and patched.value.json()["section"] == "Thursday lab, bench 2"
    page.locator("#tab-part2").click()
    page.locator("#discussion-ii").fill("Near ω_n the swing leaves the linear range.")
    page.locator("#discussion-ii").blur()
    page.wait_for_function("document.getElementById('discussion-ii-saved').textContent.startsWith('saved')")
    assert c.get(f"/api/notebooks/{nb['id']}").json()["discussion"]["ii"] == "Near ω_n the swing leaves the linear range."
    href = page.get_attribute("#report-pdf", "href")
    pdf = page.request.get(base + href if href.startswith("/") else href)
    assert pdf.status == 200 and pdf.headers["content-type"] == "application/pdf"
    _, text = pdf_text(pdf.body(), tmp_path)
    assert "Ada Lovelace, Grace Hopper" in text and "Near ω_n the swing leaves the linear range." in text
    assert "Thursday lab, bench 2" in text
    report = ctx.new_page()
    report.goto(base + page.get_attribute("#report-html", "href"))
    assert report.locator("#authors").inner_text() == "Ada Lovelace, Grace Hopper"
    assert "Near ω_n" in report.locator("#discussion-ii").inner_text()
    assert report.locator("#part-iii figure svg text", has_text="V (V)").count() >= 1
    ctx.close()


def test_a_notebook_with_crane_moves_reports_them_in_a_crane_part_of_their_own(lab, browser, tmp_path, monkeypatch):
    """The crane's moves (a step and a ZV move) get a part after the course's four: Table C, measured beside the
    twin, and each move's figure; the four parts are as an empty notebook's."""
    c, _, _ = lab
    nid = c.post("/api/notebooks", json={"title": "crane, group 7"}).json()["id"]
    op = Op(c, c.base, unattended=True)  # type: ignore[attr-defined]
    op.token = c.headers["authorization"].split()[1]
    try:
        moves = [op.finish(op.run({"plan": "shaped_move", "shaper": k, "notebook_id": nid}).json()["id"])
                 for k in ("none", "zv")]
    finally:
        op.close()
    assert [m["state"] for m in moves] == ["done", "done"], [m["reason"] for m in moves]
    c.patch(f"/api/notebooks/{nid}", json={"discussion": {"crane": "ZV leaves a hundredth of the sway."}})
    r = c.get(f"/api/notebooks/{nid}/report", params={"format": "html"})
    assert r.status_code == 200, r.text[:300]
    path = tmp_path / "crane.html"
    path.write_text(r.text)
    ctx = browser.new_context()
    page = ctx.new_page()
    page.goto(path.as_uri())
    ids = page.eval_on_selector_all("table:not(.matrix)", "ts => ts.map(t => t.id)")
    assert ids == ["table-1", "table-2", "table-3", "table-4", "table-5-6", "table-7-8", "table-C"]
    assert page.locator("figure svg").count() == 2  # each move: measured and predicted
    rows = page.eval_on_selector_all("#table-C tbody tr", "rs => rs.map(r => Array.from(r.cells).map(c => c.innerText))")
    ctx.close()
    assert len(rows) == 6 and rows[0][0].startswith("residual sway, unshaped step, 0.500 m")
    assert rows[3][0].startswith("residual sway, ZV, 0.500 m, steps at 0.000, ")
    for i, m in ((0, moves[0]), (3, moves[1])):
        sway = m["result"]["metrics"]["residual_sway_deg"]
        assert rows[i][1:] == [f"{sway['predicted']:.2f}", f"{sway['measured']:.2f}", "deg"]
    assert float(rows[3][2]) <= float(rows[0][2]) / 10
    _, text = pdf_text(c.get(f"/api/notebooks/{nid}/report", params={"format": "pdf"}).content, tmp_path)
    crane = text[text.index("Crane anti-sway"):]
    assert "Table C:" in crane and "ZV leaves a hundredth of the sway." in crane and "V (V)" in crane
    # the notebook's Table C, and a Jupyter notebook that measures and predicts each move again, to 1e-6
    tc = next(t for t in c.get(f"/api/notebooks/{nid}").json()["tables"] if t["id"] == "tableC")
    assert [row[0] for row in tc["rows"]] == ["none", "zv"] and tc["rows"][1][7] == moves[1]["id"]
    book = c.get(f"/api/notebooks/{nid}/report", params={"format": "ipynb"})
    assert book.status_code == 200 and "ZV leaves a hundredth of the sway." in book.text
    monkeypatch.setenv("GANTRY_TOKEN", c.headers["authorization"].split()[1])
    got = _execute(nbformat.reads(book.text, as_version=4), tmp_path)
    assert got["worst_relative_difference"]["tableC"] < 1e-6 and max(got["worst_relative_difference"].values()) < 1e-6
    assert c.get(f"/api/notebooks/{nid}/report", params={"format": "zip"}).status_code == 200


def test_a_notebook_with_a_balance_run_reports_the_inverted_pendulum_in_a_part_of_its_own(lab, browser, tmp_path,
                                                                                           monkeypatch):
    """The inverted pendulum's balance_tap run (a twin of kind ip02_sip) gets its part after the course's four:
    Table S, measured beside the twin, in the HTML and the PDF; the Jupyter notebook measures and predicts it
    again to 1e-6."""
    from gantry_core.sip import balance_gains

    c, _, _ = lab
    nid = c.post("/api/notebooks", json={"title": "balance, group 3"}).json()["id"]
    r = c.post("/api/sessions", json={"backend": "sim", "imperfect": False, "kind": "ip02_sip", "alpha0_deg": 3.0})
    assert r.status_code == 201, r.text
    sid, token = r.json()["id"], c.headers["authorization"].split()[1]  # Ada's session: her token operates it
    try:
        rid = c.post(f"/api/sessions/{sid}/runs", headers=auth(token),
                     json={"plan": "balance_tap", "K": [float(k) for k in balance_gains()], "notebook_id": nid,
                           "unattended": True}).json()["id"]
        run = Op.finish(type("O", (), {"c": c, "id": sid})(), rid)  # type: ignore[arg-type]
    finally:
        c.delete(f"/api/sessions/{sid}", headers=auth(token))
    assert run["state"] == "done", run["reason"]
    c.patch(f"/api/notebooks/{nid}", json={"discussion": {"balance": "The cart ran 0.32 m to catch the tap."}})
    r = c.get(f"/api/notebooks/{nid}/report", params={"format": "html"})
    assert r.status_code == 200, r.text[:300]
    path = tmp_path / "balance.html"
    path.write_text(r.text)
    ctx = browser.new_context()
    page = ctx.new_page()
    page.goto(path.as_uri())
    ids = page.eval_on_selector_all("table:not(.matrix)", "ts => ts.map(t => t.id)")
    rows = page.eval_on_selector_all("#table-S tbody tr", "rs => rs.map(r => Array.from(r.cells).map(c => c.innerText))")
    figures = page.locator("#part-balance figure svg").count()
    ctx.close()
    assert ids[-1] == "table-S" and figures == 1
    peak = run["result"]["metrics"]["peak_alpha_deg"]
    assert rows[0][0].startswith("peak |α| from upright, a 1.571 rad/s tap")
    assert rows[0][1:] == [f"{peak['predicted']:.2f}", f"{peak['measured']:.2f}", "deg"]
    _, text = pdf_text(c.get(f"/api/notebooks/{nid}/report", params={"format": "pdf"}).content, tmp_path)
    part = text[text.index("Balance: the inverted pendulum"):]
    assert "Table S:" in part and "The cart ran 0.32 m to catch the tap." in part
    ts = next(t for t in c.get(f"/api/notebooks/{nid}").json()["tables"] if t["id"] == "tableS")
    assert ts["rows"][0][-1] == rid and ts["rows"][0][3] == pytest.approx(peak["measured"])
    book = c.get(f"/api/notebooks/{nid}/report", params={"format": "ipynb"})
    monkeypatch.setenv("GANTRY_TOKEN", c.headers["authorization"].split()[1])
    got = _execute(nbformat.reads(book.text, as_version=4), tmp_path)
    assert got["worst_relative_difference"]["tableS"] < 1e-6 and max(got["worst_relative_difference"].values()) < 1e-6
