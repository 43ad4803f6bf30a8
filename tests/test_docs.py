"""The docs as a reader meets them: the site builds with ``mkdocs build --strict``; every shell and Python block of
``docs/`` and the README is run (its curl commands and its Python against a real server) and its output checked,
or named with the reason it cannot run here; the configuration table lists every setting with its default; the
student's guide has each part's steps (from ``gantry_core.labs``, as the page) and the pictures the browser
tests take."""

from __future__ import annotations

import ast
import json
import os
import re
import shutil
import subprocess
import sys
import time
from collections.abc import Callable, Iterator
from html import unescape
from pathlib import Path
from typing import Any

import httpx
import pytest

from backend.settings import Settings
from gantry_core.labs import LABS

from .conftest import INSTRUCTOR_KEY, running_server
from .frontend.conftest import DOC_SHOTS

ROOT = Path(__file__).resolve().parents[1]
PAGES = [ROOT / "README.md", *sorted((ROOT / "docs").rglob("*.md"))]
FENCE = re.compile(r"^```(\w+)\n(.*?)^```", flags=re.S | re.M)
SERVER = "http://127.0.0.1:8000"


def blocks(lang: str) -> list[tuple[str, str]]:
    """(page, block) for every fenced block of that language, README first, then docs/ by name."""
    return [(str(p.relative_to(ROOT)), b) for p in PAGES for got, b in FENCE.findall(p.read_text()) if got == lang]


# the shell blocks that cannot run here, each with its reason: every other block is run and checked below
NOT_RUN = {
    "bash scripts/serve": "it serves until stopped (tests/backend/test_cli.py starts the same gantry-lab serve)",
    "bash scripts/check": "it is this suite (and its installs)",
    "docker compose up": "no Docker here (the image installs from the same constraints.txt)",
    "--backend quanser --host": "it needs Quanser's SDK and a board",
    "gantry-lab rig --id bench-3": "it needs the lab's Redis on labserver and a board (tests/backend run agents on a real Redis)",
    "benchmarks/twin.py": "benchmarks are not tests: minutes each, on a quiet machine",
    "GANTRY_DOCS_SCREENSHOTS=1": "it runs browser tests that this suite runs anyway",
}


def runnable() -> list[tuple[str, str, Callable[..., str]]]:
    """(the checker's key, the block, how to run it) for every block this file runs and checks."""
    got = [(lang, block) for lang in ("bash", "python") for _, block in blocks(lang)]
    return [(keys[0], block, run_python if lang == "python" else run_bash)
            for lang, block in got if (keys := owner(block, CHECKS))]


def owner(block: str, keys: dict[str, Any]) -> list[str]:
    return [k for k in keys if k in block]


def run_bash(cmd: str, base: str | None = None, timeout_s: float = 60) -> str:
    if base is not None:
        cmd = cmd.replace(SERVER, base)
    env = {**os.environ, "PYTHONPATH": str(ROOT), "GANTRY_INSTRUCTOR_KEY": INSTRUCTOR_KEY}
    return subprocess.run(["bash", "-c", cmd], capture_output=True, text=True, timeout=timeout_s, check=True,
                          cwd=ROOT, env=env).stdout


def run_python(code: str, base: str | None = None) -> str:
    if base is not None:
        code = code.replace(SERVER, base)
    return subprocess.run([sys.executable, "-c", code], capture_output=True, text=True, timeout=120, check=True,
                          cwd=ROOT, env={**os.environ, "PYTHONPATH": str(ROOT)}).stdout


# ---- the blocks that need a server: each checked against what its page says it answers ---------------------

def gains(out: str, block: str, base: str) -> None:
    promised = json.loads(re.search(r'"K":(\[.*?\])', block).group(1))  # the comment under the command
    assert json.loads(out)["K"] == pytest.approx(promised, abs=0.006)


def simulation(out: str, block: str, base: str) -> None:
    metrics = ast.literal_eval(out.strip())
    assert metrics["x_final_m"] == pytest.approx(0.5, abs=0.002)
    assert metrics["alpha_settling_time_s"] == pytest.approx(2.19, rel=0.05)  # Table 8 (simulated)


def sine_run(out: str, block: str, base: str) -> None:
    started = json.loads(out)  # no heartbeat from this script: the run is unattended
    assert started["state"] == "queued"
    with httpx.Client(base_url=base) as c:
        deadline = time.monotonic() + 60
        while (done := c.get(f"/api/runs/{started['id']}").json())["state"] in ("queued", "running"):
            assert time.monotonic() < deadline
            time.sleep(0.2)
        notebook = c.get(f"/api/notebooks/{done['notebook_id']}").json()
    assert done["state"] == "done", done["reason"]
    assert done["result"]["gain_rad_per_v"] == pytest.approx(0.0635, rel=0.05)  # Table 4's Bode |G| at 3 rad/s
    assert notebook["title"] == "group 7" and len(notebook["tables"][2]["rows"]) == 1


def explore(out: str, block: str, base: str) -> None:
    head, *cells, last = [json.loads(line) for line in out.splitlines()]
    assert head["cells"] == 400 and last["type"] == "done" and sum(len(c["cells"]) for c in cells) == 400
    assert head["type"] == "map" and {c["type"] for c in cells} == {"cells"}  # the line types the page names
    pins = {p["name"]: p["feasible"] for p in head["pins"]}
    assert pins == {"table 7": False, "table 8": True}  # the map of part (iv): Table 7 chattered on the rig


def labs_of_a_sip(out: str, block: str, base: str) -> None:
    assert out.strip() == "['balance']" and "# ['balance']" in block


def class_code(out: str, block: str, base: str) -> None:
    assert re.fullmatch(r"[0-9A-Z]{4}-[0-9A-Z]{4}-[0-9A-Z]{4}", json.loads(out)["code"]), out


def joined(out: str, block: str, base: str) -> None:
    assert f"# {out.strip()}" in block  # the keys of a student's answer, as the block's comment lists them


def websocket(out: str, block: str, base: str) -> None:
    promised = re.findall(r"^\s*print\(.*\)  # (.*)$", block, flags=re.M)  # each print's comment: what it prints
    assert len(promised) == 3 and out.splitlines() == promised


def library(out: str, block: str, base: str | None) -> None:
    assert out.startswith("4.754")  # omega_p, eq. (11)
    assert "112.42" in out and "-134.13" in out  # Table 8's K
    assert out.rstrip().endswith("[]")  # no events: no saturation, no X_MAX trip


# ---- the blocks that run on this machine alone ---------------------------------------------------------------

def version(out: str, block: str, base: str | None) -> None:
    assert re.fullmatch(r"gantry-lab \d+\.\d+\.\d+\n", out), out


def bad_setting(out: str, block: str, base: str | None) -> None:
    assert [f"# {line}" for line in out.splitlines()] == block.splitlines()[1:]  # the block's comments, exactly


def serve_help(out: str, block: str, base: str | None) -> None:
    for flag in ("--host", "--port", "--backend", "--data-dir", "--broker", "--database"):
        assert flag in out, flag


# a block is recognised by a string only it holds; each checker sees the block's output and the block
CHECKS: dict[str, Callable[[str, str, Any], None]] = {
    "/api/gains": gains, "/api/simulate": simulation, '"plan": "sine_test"': sine_run, "/api/explore": explore,
    "/api/labs?rig=ip02_sip": labs_of_a_sip, '# {"code":': class_code, "/api/auth/join": joined,
    "websockets.sync.client": websocket, "GantryParams.preset": library,
    "gantry-lab --version": version, "GANTRY_V_MAX=12": bad_setting, "serve --help": serve_help,
}
BUILD = "mkdocs build --strict"  # the maintainer's guide's build command: test_the_site_builds_strictly runs it


@pytest.fixture(scope="module")
def base(tmp_path_factory: pytest.TempPathFactory) -> Iterator[str]:
    with running_server(tmp_path_factory.mktemp("docs"), twin_speed=4.0) as url:  # 8x once starved keep-alive
        yield url


def test_every_block_is_run_and_checked_or_named_with_why_it_cannot_run_here():
    shell, python = blocks("bash"), blocks("python")
    assert len(shell) >= 15 and len(python) >= 2
    assert blocks("sh") == blocks("shell") == blocks("console") == blocks("py") == []  # one spelling each
    for page, block in shell + python:
        claims = owner(block, NOT_RUN) + owner(block, CHECKS) + ([BUILD] if BUILD in block else [])
        assert len(claims) == 1, f"{page}: this block is {claims or 'neither run nor named in NOT_RUN'}:\n{block}"
    for key in NOT_RUN:  # no stale entry
        assert any(key in b for _, b in shell), key
    for key in [*CHECKS, BUILD]:  # each check is of exactly one block
        assert sum(key in b for _, b in shell + python) == 1, key


@pytest.mark.skipif(shutil.which("curl") is None, reason="curl is not installed")
def test_the_blocks_against_a_server_answer_as_their_pages_say(base):
    ran = []
    for key, block, run in runnable():
        if SERVER not in block:
            continue
        CHECKS[key](run(block, base), block, base)
        ran.append(key)
    assert sorted(ran) == sorted(["/api/gains", "/api/simulate", '"plan": "sine_test"', "/api/explore",
                                  "/api/labs?rig=ip02_sip", '# {"code":', "/api/auth/join", "websockets.sync.client"])


def test_the_blocks_that_run_alone_print_what_their_pages_say():
    ran = []
    for key, block, run in runnable():
        if SERVER in block:
            continue
        CHECKS[key](run(block), block, None)
        ran.append(key)
    assert sorted(ran) == sorted(["GantryParams.preset", "gantry-lab --version", "GANTRY_V_MAX=12", "serve --help"])


def test_the_site_builds_strictly_with_each_parts_steps_and_pictures(tmp_path):
    (cmd,) = [b for _, b in blocks("bash") if BUILD in b]
    site = tmp_path / "site"
    run_bash(cmd.replace("/tmp/gantry-docs", str(site)), timeout_s=300)  # --strict: any warning fails it
    student = unescape(re.sub(r"<[^>]+>", "", (site / "student" / "index.html").read_text()))
    for lab in LABS.values():
        for part in lab.parts:
            assert part.steps, part.key
            assert part.text in student, part.key  # the hook wrote them in, from gantry_core.labs
            for step in part.steps:
                assert step.replace("**", "") in student, step
    assert "<!-- guide:" not in (site / "student" / "index.html").read_text()
    for html in site.rglob("*.html"):  # like the page, the site loads nothing from elsewhere (no web fonts, no CDN)
        assert not re.search(r'<(script|link)[^>]+(src|href)="https?://', html.read_text()), html
    reference = (site / "reference" / "index.html").read_text()
    for name in ("gantry_core.model.LinearModel", "gantry_core.design.place_gains", "gantry_core.twin.simulate.simulate",
                 "gantry_core.twin.simulate_batch"):
        assert f'id="{name}"' in reference, name  # mkdocstrings documented them


def test_each_part_has_its_guide_once_in_the_students_guide_under_its_title():
    text = (ROOT / "docs" / "student.md").read_text()
    found = re.findall(r"^## (.+)\n\n<!-- guide: (\w+) -->$", text, flags=re.M)
    assert found == [(p.title, p.key) for lab in LABS.values() for p in lab.parts]
    assert len(re.findall("<!-- guide:", text)) == len(found)


def test_the_pictures_are_the_ones_the_browser_tests_take():
    used = {m for p in PAGES for m in re.findall(r"\]\((?:docs/)?img/([\w-]+)\.png\)", p.read_text())}
    kept = {p.stem for p in (ROOT / "docs" / "img").glob("*")}
    assert used == kept == set(DOC_SHOTS)
    for name in DOC_SHOTS:
        png = (ROOT / "docs" / "img" / f"{name}.png").read_bytes()
        assert png[:8] == b"\x89PNG\r\n\x1a\n" and 20_000 < len(png) < 600_000, (name, len(png))


def default_text(name: str) -> str:
    d = Settings.model_fields[name].get_default(call_default_factory=True)
    if d is None:
        return "unset"
    if isinstance(d, bool | list | dict):
        return f"`{json.dumps(d)}`"
    return '`""`' if d == "" else f"`{d}`"


def test_the_configuration_table_lists_every_setting_with_its_default():
    rows = re.findall(r"^\| `GANTRY_(\w+)` \| ([^|]+) \| (.+) \|$", (ROOT / "docs" / "configuration.md").read_text(),
                      flags=re.M)
    table = {name.lower(): default.strip() for name, default, _ in rows}
    assert len(table) == len(rows)  # no setting twice
    missing = [f"GANTRY_{n.upper()}" for n in Settings.model_fields if n not in table]
    assert missing == [], "a row for each in docs/configuration.md's table, please"
    assert list(table) == list(Settings.model_fields)  # none that is not a setting, in the settings class's order
    assert table == {name: default_text(name) for name in Settings.model_fields}
    assert all(len(meaning) > 10 for _, _, meaning in rows)


def test_the_readme_is_short_and_links_into_the_docs():
    readme = (ROOT / "README.md").read_text()
    assert len(readme.splitlines()) <= 150
    for page in ("student", "instructor", "lab-manager", "deployment", "configuration", "api", "maintainer"):
        assert f"docs/{page}.md" in readme, page
    for cmd in ("bash scripts/serve", "bash scripts/check", "bash scripts/check --realtime", "bash scripts/check --deep"):
        assert cmd in readme, cmd
    ci = (ROOT / ".ci" / "run").read_text()
    for cmd in ("bash scripts/check\n", "bash scripts/check --realtime\n", "bash scripts/check --deep\n"):
        assert cmd in ci, cmd  # the README's tiers are the ones CI runs


def test_each_steps_bold_names_a_control_the_page_has():
    """The guide's **bold** are the page's own words for its buttons and fields (the page and its modules)."""
    page = " ".join(p.read_text() for p in (ROOT / "frontend").glob("*.*") if p.suffix in (".html", ".js"))
    controls = re.findall(r"<(?:button|label|summary)[^>]*>\s*([^<]+?)\s*(?:<|\$\{)", page)
    for chosen in re.findall(r"<button[^>]*>\$\{([^}]*)\}", page):  # a text the module picks: ${reg ? "A" : "B"}
        controls += re.findall(r'"([^"]+)"', chosen)
    named = [b for lab in LABS.values() for p in lab.parts for s in p.steps for b in s.split("**")[1::2]]
    assert len(named) >= 20
    missing = [b for b in named if not any(c == b or c.startswith(b + " ") for c in controls)]
    assert missing == []
