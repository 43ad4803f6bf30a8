"""The ``gantry-lab`` console command, as the README's run command starts it."""

from __future__ import annotations

import re
import signal
import subprocess
import sys
import time
from pathlib import Path

import httpx
import pytest

from backend.cli import main

COMMAND = Path(sys.executable).with_name("gantry-lab")  # the installed console script, beside this interpreter


def test_serve_answers_health_and_the_page_and_stops_on_ctrl_c(tmp_path):
    proc = subprocess.Popen([str(COMMAND), "serve", "--port", "0", "--data-dir", str(tmp_path / "data")],
                            stdout=subprocess.PIPE, stderr=subprocess.STDOUT, text=True)
    try:
        assert proc.stdout is not None
        first = proc.stdout.readline()
        m = re.search(r"http://127\.0\.0\.1:(\d+)/ \(sim rig", first)
        assert m, first
        base = f"http://127.0.0.1:{m.group(1)}"
        deadline = time.monotonic() + 30
        while True:
            try:
                health = httpx.get(base + "/api/health", timeout=2)
                break
            except httpx.TransportError:
                assert time.monotonic() < deadline, "the server did not answer"
                time.sleep(0.1)
        assert health.status_code == 200 and health.json()["status"] == "ok"
        page = httpx.get(base + "/")
        assert page.status_code == 200 and "<title>gantry-lab" in page.text
        assert (tmp_path / "data" / "gantry.sqlite3").exists()  # the embedded default: SQLite in the data dir
    finally:
        proc.send_signal(signal.SIGINT)
        rest, _ = proc.communicate(timeout=20)
    # uvicorn shuts down gracefully (lifespan: every session's motor off), then re-raises the signal
    assert proc.returncode in (0, -signal.SIGINT)
    assert "Application shutdown complete" in rest


@pytest.mark.parametrize("argv", [["serve", "--backend", "gpu"], ["serve", "--port", "eighty"], []])
def test_bad_arguments_exit_with_a_usage_message(argv, capsys):
    with pytest.raises(SystemExit) as exc:
        main(argv)
    assert exc.value.code == 2
    assert "usage: gantry-lab" in capsys.readouterr().err
