"""A real uvicorn server on a free port, started and stopped in-process."""

from __future__ import annotations

import itertools
import os
import shutil
import subprocess
import tempfile
import threading
import time
from collections import deque
from collections.abc import Iterator
from contextlib import contextmanager
from pathlib import Path
from typing import Any

import httpx
import pytest

from backend.clock import REAL, Clock
from backend.settings import Settings
from backend.web.app import create_app
from backend.web.serve import make_server

# numba's compile cache is the package's (gantry_core/twin/__pycache__, backend.cli.numba_cache_dir), whatever
# the data directory: every server the tests start, in-process or with the installed command, and every rig
# process they spawn share it, so one compiles and the rest load (a server compiling at start also loads the
# machine while a board session's loop starts). A test that wants a fresh compile gives NUMBA_CACHE_DIR itself.


_STARTED = time.monotonic()  # as the tests' collection begins (pytest imports this file first)
_TEST_START = pytest.StashKey[float]()


def pytest_configure(config: pytest.Config) -> None:
    """The servers the tests start in-process fork their twin rigs and design workers from one warm parent
    (``start_method="forkserver"``, backend/children.py): that parent starts now, beside the collection, in every
    process that runs tests (not xdist's controller)."""
    if hasattr(config, "workerinput") or not getattr(config.option, "numprocesses", None):
        threading.Thread(target=_warm_forkserver, name="forkserver-warm-up", daemon=True).start()


def _warm_forkserver() -> None:
    from backend.children import context

    child = context("forkserver").Process(target=int)
    child.start()  # returns once the forkserver has imported and warmed backend.preload
    child.join()


@pytest.hookimpl(tryfirst=True)
def pytest_runtest_setup(item: pytest.Item) -> None:
    item.stash[_TEST_START] = time.monotonic()


@pytest.hookimpl(hookwrapper=True)
def pytest_runtest_makereport(item: pytest.Item, call: pytest.CallInfo[None]) -> Iterator[Any]:
    """A failed browser test's report has what its pages said while it ran (CspBypassing's log)."""
    outcome: Any = yield
    report = outcome.get_result()
    b = getattr(item, "funcargs", {}).get("browser")
    if report.failed and call.when in ("setup", "call") and isinstance(b, CspBypassing):
        t0 = item.stash.get(_TEST_START, 0.0)
        lines = [f"{t - t0:8.2f} s  {line}" for t, line in b.log if t >= t0]
        if len(lines) > 80:  # the first lines (often the first error) and the last
            lines[20:-60] = [f"   ... {len(lines) - 80} lines ..."]
        report.sections.append(("what the browser's pages said", "\n".join(lines) or "nothing"))


def pytest_terminal_summary(terminalreporter: pytest.TerminalReporter, config: pytest.Config) -> None:
    """The tier this run was (scripts/check: the default tier; --realtime, --deep: those tiers), its time, and its
    workers (the default tier runs a file a worker, pytest-xdist)."""
    expr = config.getoption("markexpr") or ""
    tier = {"not realtime and not deep": "default", "realtime": "realtime", "deep": "deep", "": "all"}.get(
        expr.strip(), f"-m {expr!r}")
    counts = ", ".join(f"{len(terminalreporter.stats[k])} {k}" for k in ("passed", "failed", "error", "skipped")
                       if terminalreporter.stats.get(k))
    order = "in file order"
    if config.pluginmanager.hasplugin("randomly") and config.getoption("randomly_reorganize", True):
        order = f"in a random order (again: --randomly-seed={config.getoption('randomly_seed')})"
    workers = getattr(config.option, "numprocesses", None)
    where = f", {config.getoption('dist')} on {workers} workers" if workers else ""
    terminalreporter.write_line(f"tier {tier}: {counts or 'nothing run'} in {time.monotonic() - _STARTED:.1f} s, "
                                f"{order}{where}")


# the instructor's key of every server the tests start (a board is operated by a student or the instructor)
INSTRUCTOR_KEY = "tests-instructor-key-0123456789"
INSTRUCTOR = {"Authorization": f"Bearer {INSTRUCTOR_KEY}"}


def cli_env(**extra: str) -> dict[str, str]:
    return {**os.environ, "GANTRY_INSTRUCTOR_KEY": INSTRUCTOR_KEY, **extra}


def ended(proc: subprocess.Popen[str], timeout_s: float = 20.0) -> str:
    """The rest of a server's output once it has exited; killed (and its pipe closed) if it has not in time."""
    try:
        return proc.communicate(timeout=timeout_s)[0] or ""
    except subprocess.TimeoutExpired:
        proc.kill()
        proc.communicate()
        raise


def warm(base: str, timeout_s: float = 90.0) -> dict[str, object]:
    """/api/health once the server says it is warm: its rig and design processes have imported and loaded their
    kernels. A board session opened before then shares both cores with those imports, and a saturated VM here
    loses its vCPUs to the host for 100 ms at a time (benchmarks/machine.py: a SCHED_FIFO canary in a process of
    its own stalls with it, and the steal counter jumps), long enough for the board's watchdog to cut the motor."""
    deadline = time.monotonic() + timeout_s
    while True:
        try:
            health = httpx.get(base + "/api/health", timeout=5).json()
            if health["warm"]:
                return health
        except httpx.TransportError:
            pass
        assert time.monotonic() < deadline, "the server never said it was warm"
        time.sleep(0.1)


@contextmanager
def running_server(data_dir: Path, clock: Clock = REAL, **settings: object) -> Iterator[str]:
    """The app on a real uvicorn, started exactly as ``gantry-lab serve`` starts it, on a free port; ``clock``: its
    lab's time (a ``JumpClock`` a test moves past a slot's or a call's end instead of waiting for it)."""
    settings.setdefault("instructor_key", INSTRUCTOR_KEY)
    # this server shares the test process (and its GIL) with pytest, its collector and the tests' own clients: a
    # stall of that process is not the product's web server going silent (CI saw a sweep's rig cut at 1 s of it).
    # The rig's 1 s promise is tested on real `gantry-lab serve` processes (test_safety's dead or frozen server).
    settings.setdefault("server_timeout_s", 5.0)
    # the twin's rig processes and the design workers forked from the tests' warm parent (pytest_configure):
    # milliseconds each instead of a fresh interpreter's seconds; `gantry-lab serve` in test_cli spawns them
    settings.setdefault("start_method", "forkserver")
    server, sock = make_server(create_app(Settings(data_dir=data_dir, **settings), clock),  # type: ignore[arg-type]
                               "127.0.0.1", 0, log_level="warning")
    port = sock.getsockname()[1]
    thread = threading.Thread(target=server.run, kwargs={"sockets": [sock]}, daemon=True)
    thread.start()
    base = f"http://127.0.0.1:{port}"
    deadline = time.monotonic() + 30
    while not server.started:
        if time.monotonic() > deadline or not thread.is_alive():
            raise RuntimeError("uvicorn did not start")
        time.sleep(0.05)
    try:
        if settings.get("backend") == "quanser":  # a board's loop must not start beside the rigs' imports
            warm(base)
        yield base
    finally:
        server.should_exit = True
        thread.join(timeout=15)


@contextmanager
def browser_page(browser: Any, **context_args: Any) -> Iterator[tuple[Any, list[str]]]:
    """A page in a browser context of its own, and the list its uncaught errors go to; the context closed after."""
    context = browser.new_context(**context_args)
    pg = context.new_page()
    errors: list[str] = []
    pg.on("pageerror", lambda e: errors.append(str(e)))
    try:
        yield pg, errors
    finally:
        context.close()


@pytest.fixture(scope="module")
def server(tmp_path_factory: pytest.TempPathFactory) -> Iterator[str]:
    # warm before the module's first test: its first design request (30 s client timeouts) must not also wait for
    # the design workers' spawn and imports on a loaded machine (CI once saw a 5 s simulation time out so)
    with running_server(tmp_path_factory.mktemp("data")) as base:
        warm(base)
        yield base


@pytest.fixture(scope="module")
def client(server: str) -> Iterator[httpx.Client]:
    with httpx.Client(base_url=server, timeout=30) as c:
        yield c


CHROMIUM = os.environ.get("GANTRY_CHROMIUM", "/usr/bin/chromium")
ARGS = ["--no-sandbox", "--headless=new", "--disable-gpu", "--disable-background-networking",
        "--disable-component-update", "--no-first-run", "--disable-sync", "--disable-quic"]


@pytest.fixture(scope="module")
def browser() -> Iterator[object]:
    if not shutil.which(CHROMIUM):
        pytest.fail(f"Chromium is not at {CHROMIUM}: run the README's test command (bash scripts/check) to install it")
    from playwright.sync_api import sync_playwright

    with sync_playwright() as p:
        b = p.chromium.launch(executable_path=CHROMIUM, args=ARGS)
        yield CspBypassing(b)
        b.close()


WAIT_MS = 90_000  # Playwright's own default is 30 s


class CspBypassing:
    """The browser, its contexts bypassing the server's Content-Security-Policy unless asked not to: Playwright
    polls wait_for_function's expressions with eval, which the policy refuses (tooling, not the page;
    tests/frontend/test_csp.py checks the pages under their real policy, bypass_csp=False).

    What each page says (its console, its uncaught errors, its answers of 400 and more, its failed requests
    and closed websockets) is written down as it happens (``log``), for a failed test's report: the page
    is usually closed by then, and a wait that timed out says nothing of why."""

    def __init__(self, browser: object) -> None:
        self._browser = browser
        self.log: deque[tuple[float, str]] = deque(maxlen=20_000)  # a module's pages; bounded all the same
        self._pages = itertools.count(1)

    def new_context(self, **options: object) -> object:
        options.setdefault("bypass_csp", True)
        # a reader who asked for less motion: the live view draws 4 frames a second, not 60 (36 % of a core for
        # Chromium with a live session, 21 % so); test_layout checks both rates, and benchmarks/page.py the 60 fps
        options.setdefault("reduced_motion", "reduce")
        context = self._browser.new_context(**options)  # type: ignore[attr-defined]
        # a wait's bound sized for a machine at a third of its CPU (two CPU hogs beside the suite: a page's first
        # load took over Playwright's 30 s there); every wait is for an event, so a quiet machine waits no longer
        context.set_default_timeout(WAIT_MS)
        context.on("page", self._watch)
        return context

    def _watch(self, pg: Any) -> None:
        n = next(self._pages)
        note = lambda what: self.log.append((time.monotonic(), f"page {n}: {what}"))  # noqa: E731
        note("opened")
        pg.on("console", lambda m: note(f"console.{m.type}: {m.text}"))
        pg.on("pageerror", lambda e: note(f"uncaught: {e}"))
        pg.on("response", lambda r: r.status >= 400 and note(f"{r.request.method} {r.url} -> {r.status}"))
        pg.on("requestfailed", lambda r: note(f"{r.method} {r.url} failed: {r.failure}"))
        pg.on("websocket", lambda ws: ws.on("close", lambda _: note(f"websocket closed: {ws.url}")))

    def __getattr__(self, name: str) -> object:
        return getattr(self._browser, name)


def free_port() -> int:
    """A loopback port nobody listens on now (for the servers the tests start: Redis, PostgreSQL)."""
    import socket

    with socket.socket() as s:
        s.bind(("127.0.0.1", 0))
        return int(s.getsockname()[1])


@pytest.fixture(scope="session")
def postgres() -> Iterator[str]:
    """A real PostgreSQL server of the tests' own: the URL of its server; ``new_database`` makes an empty
    database on it per test."""
    with postgres_server() as url:
        yield url


@contextmanager
def postgres_server() -> Iterator[str]:
    """A real PostgreSQL server of its own (Debian's, which scripts/check installs) on a free port: the URL of
    its server. It refuses to run as root: as root it runs as the ``postgres`` user the Debian package made."""
    import glob

    bins = sorted(glob.glob("/usr/lib/postgresql/*/bin/postgres"))
    if not bins:
        raise RuntimeError("PostgreSQL is not installed: run the README's test command (bash scripts/check) to "
                           "install it")
    bindir = Path(bins[-1]).parent
    where = Path(tempfile.mkdtemp(prefix="gantry-tests-pg-"))  # not under pytest's root-only (0700) folders
    data = where / "data"
    as_user: list[str] = []
    if os.geteuid() == 0:
        shutil.chown(where, "postgres")
        as_user = ["runuser", "-u", "postgres", "--"]
    subprocess.run([*as_user, str(bindir / "initdb"), "-D", str(data), "-A", "trust", "-U", "gantry", "--no-sync"],
                   check=True, stdout=subprocess.DEVNULL, stderr=subprocess.DEVNULL)
    port = free_port()
    proc = subprocess.Popen([*as_user, str(bindir / "postgres"), "-D", str(data), "-p", str(port), "-k", str(where),
                             "-c", "listen_addresses=127.0.0.1", "-c", "fsync=off", "-c", "synchronous_commit=off",
                             "-c", "full_page_writes=off", "-c", "max_connections=200"],
                            stdout=subprocess.DEVNULL, stderr=subprocess.DEVNULL)
    import psycopg

    url = f"postgresql://gantry@127.0.0.1:{port}"
    deadline = time.monotonic() + 30
    while True:
        try:
            psycopg.connect(url + "/postgres").close()
            break
        except psycopg.OperationalError:
            assert proc.poll() is None and time.monotonic() < deadline, "PostgreSQL did not start"
            time.sleep(0.1)
    try:
        yield url
    finally:
        proc.terminate()
        proc.wait(20)
        shutil.rmtree(where, ignore_errors=True)


def new_database(server: str) -> str:
    """An empty database on the tests' PostgreSQL: its URL."""
    import uuid

    import psycopg

    name = f"t_{uuid.uuid4().hex[:12]}"
    with psycopg.connect(server + "/postgres", autocommit=True) as con:
        con.execute(f"CREATE DATABASE {name}")
    return f"{server}/{name}"
