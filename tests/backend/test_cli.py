"""The ``gantry-lab`` console command, as the README's run command starts it."""

from __future__ import annotations

import contextlib
import importlib.metadata
import os
import pty
import re
import signal
import socket
import subprocess
import sys
import tempfile
import threading
import time
from pathlib import Path

import httpx
import pytest

from backend.cli import main, numba_cache_dir

from ..conftest import INSTRUCTOR, cli_env, ended, warm

COMMAND = Path(sys.executable).with_name("gantry-lab")  # the installed console script, beside this interpreter
TABLE5_POLES = ["-1.8182+1.9067j", "-1.8182-1.9067j", -10, -20]


@pytest.fixture(scope="module")
def numba_cache() -> dict[str, str]:
    """The environment of the servers these tests start (numba's cache the package's: the first compiles, the rest load)."""
    return cli_env()


def answering(proc: subprocess.Popen[str], rig: str) -> tuple[str, httpx.Response]:
    """The base URL the server's first line names (with its rig), once /api/health answers."""
    assert proc.stdout is not None
    first = proc.stdout.readline()
    m = re.search(rf"http://127\.0\.0\.1:(\d+)/ \({rig} rig", first)
    assert m, first
    base = f"http://127.0.0.1:{m.group(1)}"
    deadline = time.monotonic() + 30
    while True:
        try:
            return base, httpx.get(base + "/api/health", timeout=2)
        except httpx.TransportError:
            assert time.monotonic() < deadline, "the server did not answer"
            time.sleep(0.1)


def test_serve_answers_health_and_the_page_and_stops_on_ctrl_c(tmp_path, numba_cache):
    proc = subprocess.Popen([str(COMMAND), "serve", "--port", "0", "--data-dir", str(tmp_path / "data")],
                            stdout=subprocess.PIPE, stderr=subprocess.STDOUT, text=True, env=numba_cache)
    try:
        base, health = answering(proc, "sim")
        assert health.status_code == 200 and health.json()["status"] == "ok"
        page = httpx.get(base + "/")
        assert page.status_code == 200 and "<title>gantry-lab" in page.text
        assert (tmp_path / "data" / "gantry.sqlite3").exists()  # the embedded default: SQLite in the data dir
    finally:
        proc.send_signal(signal.SIGINT)
        rest = ended(proc)
    # uvicorn shuts down gracefully (lifespan: every session's motor off); Ctrl+C is a normal end
    assert proc.returncode == 0, rest
    assert "Application shutdown complete" in rest and "Traceback" not in rest


def test_the_kernels_are_cached_once_per_user_and_machine_not_per_data_directory(tmp_path):
    kernels = tmp_path / "site-packages" / "gantry_core" / "twin"
    kernels.mkdir(parents=True)
    home = {"HOME": str(tmp_path / "home"), "XDG_CACHE_HOME": str(tmp_path / "xdg")}
    # beside the installed package when it can be written there: numba's own default (None: left to numba)
    assert numba_cache_dir(home, kernels) is None and (kernels / "__pycache__").is_dir()
    # an explicit NUMBA_CACHE_DIR wins, writable or not
    assert numba_cache_dir({**home, "NUMBA_CACHE_DIR": "/elsewhere"}, kernels) == Path("/elsewhere")
    # a package the user cannot write to (here its __pycache__ is a file, which even root cannot write into):
    # the user's cache directory, $XDG_CACHE_HOME's or ~/.cache's
    (kernels / "__pycache__").rmdir()
    (kernels / "__pycache__").write_text("not a directory")
    assert numba_cache_dir(home, kernels) == tmp_path / "xdg" / "gantry-lab" / "numba"
    with pytest.MonkeyPatch.context() as mp:
        mp.setenv("HOME", str(tmp_path / "home"))
        assert numba_cache_dir({}, kernels) == tmp_path / "home" / ".cache" / "gantry-lab" / "numba"


def test_with_neither_the_package_nor_the_users_cache_writable_the_data_directorys_is_used(tmp_path):
    kernels = tmp_path / "twin"
    kernels.mkdir()
    (kernels / "__pycache__").write_text("not a directory")  # the package cannot be written (even by root)
    (tmp_path / "xdg").write_text("not a directory either")  # nor the user's cache (a home that is not there)
    env = {"XDG_CACHE_HOME": str(tmp_path / "xdg"), "HOME": str(tmp_path / "xdg")}
    # numba would refuse to decorate the kernels ("no locator available"): the server's checked data directory
    assert numba_cache_dir(env, kernels, tmp_path / "data" / "numba-cache") == tmp_path / "data" / "numba-cache"
    # and a rig agent, which has no data directory: the temporary directory's
    assert numba_cache_dir(env, kernels) == Path(tempfile.gettempdir()) / "gantry-lab-numba"


@pytest.mark.skipif(os.geteuid() == 0, reason="root writes into a read-only directory")
def test_a_read_only_package_caches_in_the_users_directory(tmp_path):
    kernels = tmp_path / "twin"
    kernels.mkdir()
    kernels.chmod(0o555)
    try:
        assert numba_cache_dir({"XDG_CACHE_HOME": str(tmp_path / "xdg")}, kernels) == tmp_path / "xdg" / "gantry-lab" / "numba"
    finally:
        kernels.chmod(0o755)


@pytest.mark.parametrize("argv", [["serve", "--backend", "gpu"], ["serve", "--port", "eighty"], [],
                                  ["rig", "--id", "r1", "--backend", "replay", "--broker", "redis://h"],  # no recording
                                  ["rig", "--id", "r1", "--recording", "run.csv", "--broker", "redis://h"]])  # no replay
def test_bad_arguments_exit_with_a_usage_message(argv, capsys):
    with pytest.raises(SystemExit) as exc:
        main(argv)
    assert exc.value.code == 2
    assert "usage: gantry-lab" in capsys.readouterr().err


def mistake(tmp_path: Path, *args: str, **env: str) -> list[str]:
    """Run the installed command with a configuration mistake: exit 2, at most three lines, no traceback."""
    run = subprocess.run([str(COMMAND), *args], capture_output=True, text=True, timeout=60,
                         env={**os.environ, "GANTRY_DATA_DIR": str(tmp_path / "data"), **env})
    lines = (run.stdout + run.stderr).strip().splitlines()
    assert run.returncode == 2, lines
    assert "Traceback" not in run.stderr and 1 <= len(lines) <= 3, lines
    return lines


def test_a_busy_port_names_the_flag_and_a_free_one(tmp_path):
    with socket.socket() as busy:
        busy.bind(("127.0.0.1", 0))
        busy.listen()
        port = busy.getsockname()[1]
        (line,) = mistake(tmp_path, "serve", "--port", str(port))
    assert f"--port {port}: the port is in use" in line
    suggested = int(re.search(r"try --port (\d+)", line).group(1))
    with socket.socket() as s:
        s.bind(("127.0.0.1", suggested))  # the suggestion is free


@pytest.mark.parametrize("case", ["missing parent", "a file", "unopenable database"])
def test_an_unusable_data_directory_names_the_flag_and_the_fix(tmp_path, case):
    target = tmp_path / "d"
    if case == "missing parent":
        target = tmp_path / "nope" / "d"
    elif case == "a file":
        target.write_text("not a directory")
    else:
        (target / "gantry.sqlite3").mkdir(parents=True)  # a directory where the database file should be
    (line,) = mistake(tmp_path, "serve", "--data-dir", str(target))
    assert line.startswith(f"gantry-lab: --data-dir {target}") and "GANTRY_DATA_DIR" in line
    assert {"missing parent": "does not exist", "a file": "is a file",
            "unopenable database": "cannot be opened"}[case] in line


@pytest.mark.parametrize(("env", "named"), [({"GANTRY_PORT": "abc"}, "--port or GANTRY_PORT"),
                                            ({"GANTRY_BACKEND": "gpu"}, "--backend or GANTRY_BACKEND"),
                                            ({"GANTRY_V_MAX": "50"}, "GANTRY_V_MAX"),
                                            ({"GANTRY_QUANSER_MOTOR_SIGN": "2"}, "GANTRY_QUANSER_MOTOR_SIGN")],
                         ids=["port", "backend", "v_max", "motor sign"])
def test_a_bad_setting_names_its_variable(tmp_path, env, named):
    (line,) = mistake(tmp_path, "serve", **env)
    assert named in line and repr(next(iter(env.values()))) in line


def test_the_wiring_settings_commissioning_names_are_read_from_the_environment(monkeypatch):
    from backend.settings import Settings

    for name, value in (("MOTOR_SIGN", "-1"), ("CART_ENCODER_SIGN", "-1"), ("PENDULUM_ENCODER_SIGN", "-1"),
                        ("K_EC", "45.5e-6"), ("AMPLIFIER_GAIN", "0.5")):
        monkeypatch.setenv(f"GANTRY_QUANSER_{name}", value)
    s = Settings()
    assert (s.quanser_motor_sign, s.quanser_cart_encoder_sign, s.quanser_pendulum_encoder_sign) == (-1, -1, -1)
    assert (s.quanser_k_ec, s.quanser_amplifier_gain) == (45.5e-6, 0.5)


def test_quanser_without_its_sdk_is_refused_at_start(tmp_path):
    (line,) = mistake(tmp_path, "serve", "--backend", "quanser")
    assert "Quanser SDK" in line and "--backend sim" in line


def test_an_unknown_backend_flag_is_a_usage_error(tmp_path):
    lines = mistake(tmp_path, "serve", "--backend", "gpu")
    assert "invalid choice: 'gpu'" in lines[-1]


def test_version_and_help_are_quick_and_light():
    out = subprocess.run([str(COMMAND), "--version"], capture_output=True, text=True, timeout=30, check=True).stdout
    assert out.strip() == f"gantry-lab {importlib.metadata.version('gantry-lab')}"
    # --help must not import the server's heavy parts (python-control, numba, FastAPI): timed in benchmarks/cli.py
    probe = ("import sys, runpy; sys.argv = ['gantry-lab', '--help']\n"
             "try: runpy.run_module('backend.cli', run_name='__main__')\n"
             "except SystemExit: pass\n"
             "print(sorted(m for m in ('control', 'numba', 'fastapi', 'scipy') if m in sys.modules))")
    loaded = subprocess.run([sys.executable, "-c", probe], capture_output=True, text=True, timeout=30).stdout
    assert loaded.strip().endswith("[]"), loaded


@pytest.mark.realtime
def test_ctrl_c_in_a_terminal_exits_0_without_a_traceback(tmp_path, numba_cache):
    pid, fd = pty.fork()
    if pid == 0:  # the child: the command on a real pseudo-terminal
        os.execve(str(COMMAND), [str(COMMAND), "serve", "--port", "0", "--data-dir", str(tmp_path / "data")],
                  numba_cache)
    out = b""
    deadline = time.monotonic() + 60
    while b"Ctrl+C stops it" not in out and b"Application startup complete" not in out:
        assert time.monotonic() < deadline, out
        out += os.read(fd, 4096)
    time.sleep(1.0)
    os.write(fd, b"\x03")  # the terminal turns it into SIGINT for the foreground process
    while True:
        try:
            chunk = os.read(fd, 4096)
        except OSError:  # the child closed the terminal
            break
        if not chunk:
            break
        out += chunk
    _, status = os.waitpid(pid, 0)
    text = out.decode(errors="replace")
    assert os.waitstatus_to_exitcode(status) == 0, text
    assert "Traceback" not in text and "KeyboardInterrupt" not in text


def children_of(pid: int) -> set[int]:
    """A process's children (Linux /proc): a server's rig process and design workers."""
    out: set[int] = set()
    for task in Path(f"/proc/{pid}/task").glob("*"):
        with contextlib.suppress(OSError):
            out |= {int(c) for c in (task / "children").read_text().split()}
    return out


def running(pid: int) -> bool:
    """The process exists and has not exited (a zombie, ended but not yet reaped by whoever adopted it, has)."""
    try:
        return Path(f"/proc/{pid}/stat").read_text().rsplit(")", 1)[1].split()[0] != "Z"
    except OSError:
        return False


@pytest.mark.realtime  # a wall-clock promise (and a fresh numba compile of every kernel)
def test_ctrl_c_during_the_warm_up_exits_within_2_s_and_answers_what_waits_503(tmp_path):
    """A fresh compile cache: the rig process and the design worker are compiling (tens of seconds here) when
    Ctrl+C comes, a session and a design request waiting for them. The server is gone within 2 s, with its
    children, and both requests are told why."""
    proc = subprocess.Popen([str(COMMAND), "serve", "--port", "0", "--data-dir", str(tmp_path / "data")],
                            stdout=subprocess.PIPE, stderr=subprocess.STDOUT, text=True,
                            env=cli_env(NUMBA_CACHE_DIR=str(tmp_path / "numba-cache")))
    answers: list[tuple[str, int, str]] = []

    def ask(path: str, body: dict[str, object]) -> None:
        r = httpx.post(base + path, json=body, timeout=60)
        answers.append((path, r.status_code, r.text))

    try:
        base, health = answering(proc, "sim")
        assert health.json()["warm"] is False, health.json()
        askers = [threading.Thread(target=ask, args=("/api/sessions", {"backend": "sim"})),
                  threading.Thread(target=ask, args=("/api/gains", {"controller": "regulator", "poles": TABLE5_POLES}))]
        for t in askers:
            t.start()
        time.sleep(1.0)  # both in hand, waiting
        assert httpx.get(base + "/api/health", timeout=5).json()["warm"] is False  # still warming up
        # the rig process and the design worker (multiprocessing's resource tracker, also a child, goes after them)
        kids = {k for k in children_of(proc.pid) if b"spawn_main" in Path(f"/proc/{k}/cmdline").read_bytes()}
        assert len(kids) == 2, kids
        t0 = time.monotonic()
        proc.send_signal(signal.SIGINT)
        proc.wait(30)
        took = time.monotonic() - t0
        for t in askers:
            t.join(10)
    finally:
        rest = ended(proc)
    assert proc.returncode == 0 and "Traceback" not in rest, rest
    assert took <= 2.0, f"Ctrl+C took {took:.2f} s to exit"
    assert sorted(answers) == [("/api/gains", 503, '{"detail":"the server is stopping"}'),
                               ("/api/sessions", 503, '{"detail":"the server is stopping"}')], answers
    assert not [k for k in kids if running(k)], "its rig process or design worker outlived the server"


@pytest.mark.realtime  # a wall-clock promise (and a fresh numba compile of every kernel)
def test_the_first_design_request_after_warm_is_fast_on_a_fresh_compile_cache(tmp_path):
    cache = tmp_path / "numba-cache"
    proc = subprocess.Popen([str(COMMAND), "serve", "--port", "0", "--data-dir", str(tmp_path / "data")],
                            stdout=subprocess.PIPE, stderr=subprocess.STDOUT, text=True,
                            env={**os.environ, "NUMBA_CACHE_DIR": str(cache)})
    try:
        assert proc.stdout is not None
        base = "http://127.0.0.1:" + re.search(r"127\.0\.0\.1:(\d+)/", proc.stdout.readline()).group(1)
        warm(base, 120)
        def gains() -> float:
            t0 = time.perf_counter()
            r = httpx.post(base + "/api/gains", json={"controller": "integral",
                                                      "poles": ["-2+2j", "-2-2j", "-7+3j", "-7-3j", -10]}, timeout=30)
            assert r.status_code == 200 and r.json()["K"][0] == pytest.approx(112.4, abs=0.1)
            return time.perf_counter() - t0

        first = gains()
        later = sorted(gains() for _ in range(3))[1]
        # under 0.5 s, or (on a machine whose cores something else keeps busy) no slower than any other request
        assert first < 0.5 or first < 1.5 * later + 0.05, f"first {first:.2f} s, then {later:.2f} s"
        assert any(cache.rglob("*.nbi")), "numba compiled into the given cache"
    finally:
        proc.send_signal(signal.SIGINT)
        ended(proc)


def test_quanser_emulated_serves_the_hardware_path_on_the_packaged_double(tmp_path, numba_cache):
    """No SDK on this machine (the tests' fake one is not on the path here): the emulated board opens in its rig
    process, and a board session is the hardware path (uncommissioned: it takes pulses, not laws)."""
    env = {k: v for k, v in numba_cache.items() if k != "PYTHONPATH"}
    # the double in lockstep (no stall of this VM can expire its watchdog: the session opens once)
    env.update(GANTRY_HIL_DOUBLE_LOCKSTEP="1", GANTRY_HIL_DOUBLE_SPEED="8")
    proc = subprocess.Popen([str(COMMAND), "serve", "--port", "0", "--data-dir", str(tmp_path / "data"),
                             "--backend", "quanser-emulated"], stdout=subprocess.PIPE, stderr=subprocess.STDOUT,
                            text=True, env=env)
    try:
        base, _ = answering(proc, "emulated Quanser")
        health = warm(base)  # a board's loop must not start beside the rigs' imports (conftest.warm)
        assert health["backend"] == "quanser" and health["quanser_sdk"] == "emulated"
        s = httpx.post(base + "/api/sessions", json={"backend": "quanser"}, headers=INSTRUCTOR, timeout=60).json()
        h = {"Authorization": f"Bearer {s['operator_token']}"}
        assert s["backend"] == "quanser" and s["session"]["commissioned"] is False
        r = httpx.post(f"{base}/api/sessions/{s['id']}/commands", json={"type": "centre"}, headers=h, timeout=10)
        assert r.status_code == 409 and "commissioning" in r.json()["detail"], \
            (r.text, httpx.get(f"{base}/api/sessions/{s['id']}").json().get("events"))
        r = httpx.post(f"{base}/api/sessions/{s['id']}/commands", json={"type": "pulse", "voltage_v": 0.5,
                                                                         "duration_s": 0.05}, headers=h, timeout=10)
        assert r.status_code == 200, (r.text, httpx.get(f"{base}/api/sessions/{s['id']}").json().get("events"))
        assert httpx.get(base + "/api/rig/commissioning").json()["board"] == "q2_usb:0 (emulated)"
        httpx.delete(f"{base}/api/sessions/{s['id']}", headers=h, timeout=10)
    finally:
        proc.send_signal(signal.SIGINT)
        rest = ended(proc)
    assert proc.returncode == 0 and "Traceback" not in rest, rest
