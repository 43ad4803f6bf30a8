"""The ``gantry-lab`` command.

A configuration mistake (a busy port, a data directory that cannot be used, a
bad setting, a missing Quanser SDK) is one line naming the flag or variable
and the fix, and exit code 2: never a traceback. ``--help`` and ``--version``
import nothing heavy; the server's parts are imported only to serve.
"""

from __future__ import annotations

import argparse
import contextlib
import errno
import os
import re
import socket
import sys
import tempfile
from collections.abc import Mapping
from importlib.util import find_spec
from pathlib import Path
from typing import TYPE_CHECKING, NoReturn

from . import __version__

if TYPE_CHECKING:
    from .settings import Settings

FLAGS = {"host": "--host", "port": "--port", "backend": "--backend", "data_dir": "--data-dir", "broker": "--broker",
         "database": "--database"}


def fail(message: str) -> NoReturn:
    print(f"gantry-lab: {message}", file=sys.stderr, flush=True)
    raise SystemExit(2)


def _where(field: str) -> str:
    env = f"GANTRY_{field.upper()}"
    return f"{FLAGS[field]} or {env}" if field in FLAGS else env


def settings_or_fail(overrides: dict[str, object]) -> Settings:
    from pydantic import ValidationError

    from .settings import Settings

    try:
        return Settings(**overrides)  # type: ignore[arg-type]
    except ValidationError as exc:
        err = exc.errors()[0]
        field = str(err["loc"][0]) if err["loc"] else "?"
        given = overrides.get(field, os.environ.get(f"GANTRY_{field.upper()}", err.get("input")))
        fail(f"{_where(field)}: {err['msg'].lower()} (got {given!r})")


def check_data_dir(path: Path) -> None:
    """The directory exists or can be made (its parent exists), and the SQLite file in it can be written."""
    hint = "choose another with --data-dir (or GANTRY_DATA_DIR)"
    if path.exists() and not path.is_dir():
        fail(f"--data-dir {path}: is a file, not a directory; {hint}")
    if not path.exists():
        if not path.parent.exists():
            fail(f"--data-dir {path}: its parent {path.parent} does not exist; create it, or {hint}")
        try:
            path.mkdir()
        except OSError as exc:
            fail(f"--data-dir {path}: cannot be created ({exc.strerror}); {hint}")
    db = path / "gantry.sqlite3"
    from .store.probe import unwritable

    if (why := unwritable(db)) is not None:
        fail(f"--data-dir {path}: its database {db.name} cannot be opened for writing ({why}); {hint}")


def _writable(where: Path) -> bool:
    """numba's own test of a cache directory (numba.core.caching._CacheLocator.ensure_cache_path)."""
    try:
        where.mkdir(parents=True, exist_ok=True)
        tempfile.TemporaryFile(dir=where).close()
        return True
    except OSError:
        return False


def numba_cache_dir(env: Mapping[str, str], kernels: Path, last: Path | None = None) -> Path | None:
    """Where the twin's compiled kernels are kept, once per user and machine (not per data directory): an explicit
    ``NUMBA_CACHE_DIR``; else None, numba's own default for ``cache=True`` (``__pycache__`` beside the kernels'
    source, ``kernels``) when it can be written there; else the user's cache directory when it can be; else
    ``last`` (the server's data directory's, which it has checked) or the temporary directory's. Without one
    that can be written, numba refuses to decorate the kernels ("no locator available") and nothing starts."""
    if env.get("NUMBA_CACHE_DIR"):
        return Path(env["NUMBA_CACHE_DIR"])
    if _writable(kernels / "__pycache__"):
        return None
    home = env.get("HOME") or (str(Path.home()) if Path.home().is_absolute() else "")
    cache = env.get("XDG_CACHE_HOME") or (home and str(Path(home) / ".cache"))
    user = Path(cache) / "gantry-lab" / "numba" if cache else None
    if user is not None and user.is_absolute() and _writable(user):
        return user
    return last if last is not None else Path(tempfile.gettempdir()) / "gantry-lab-numba"


def use_numba_cache(data_dir: Path | None = None) -> None:
    """For this process and the ones it spawns (rig processes, design workers: they inherit the environment)."""
    spec = find_spec("gantry_core")  # the package's location, without importing it (nor numba)
    assert spec is not None and spec.origin is not None
    where = numba_cache_dir(os.environ, Path(spec.origin).parent / "twin",
                            data_dir / "numba-cache" if data_dir is not None else None)
    if where is not None:
        os.environ["NUMBA_CACHE_DIR"] = str(where.resolve())


def check_backend(backend: str, sdk: str = "installed") -> None:
    if backend != "quanser" or sdk == "emulated":
        return
    try:
        import quanser.hardware  # noqa: F401
    except ImportError:
        fail("--backend quanser: the Quanser SDK (its Python package quanser.hardware) is not installed on this "
             "computer; install it from Quanser, or serve the digital twin with --backend sim")


def check_broker(url: str) -> None:
    import redis

    try:
        redis.Redis.from_url(url, socket_connect_timeout=2.0, socket_timeout=2.0).ping()
    except (redis.RedisError, ValueError) as exc:
        fail(f"--broker {url}: no Redis answers there ({exc}); start redis-server, or check the address")


def check_database(url: str) -> None:
    from .store.probe import unreachable

    if (first := unreachable(url)) is not None:
        fail(f"--database: PostgreSQL at {re.sub(r'//[^@/]*@', '//…@', url)} cannot be reached ({first}); start it, "
             "or leave --database out for SQLite in --data-dir")


def run_rig(args: argparse.Namespace) -> NoReturn:
    """``gantry-lab rig``: the rig agent (backend/broker/agent.py), until SIGTERM or Ctrl+C (motors off first)."""
    if not re.fullmatch(r"[A-Za-z0-9_-]{1,40}", args.id):
        fail(f"--id {args.id!r}: use 1 to 40 letters, digits, _ or -")
    overrides: dict[str, object] = {"broker": args.broker, "backend": "sim" if args.backend == "replay" else args.backend}
    if args.backend == "quanser-emulated":
        overrides.update(backend="quanser", quanser_sdk="emulated")
    s = settings_or_fail(overrides)
    check_backend(s.backend, s.quanser_sdk)
    assert s.broker is not None
    check_broker(s.broker)
    use_numba_cache()

    from .broker.agent import serve_rig
    from .rig.replay import RecordingError, load
    try:  # a recording's CSV, or a stored recording's id (in GANTRY_DATA_DIR's SQLite or GANTRY_DATABASE)
        replay = load(args.recording, s.database or s.db_path) if args.backend == "replay" else None
    except RecordingError as exc:
        fail(f"--recording {exc}")
    cfg = s.worker_config(s.backend, server_pid=os.getpid())
    print(f"gantry-lab: rig {args.id} ({args.backend}) on {s.broker}; Ctrl+C stops it (motor off first)", flush=True)
    serve_rig(args.id, args.name or args.id, cfg, s.broker, s.slot_s, replay)  # its queue's slot: this rig's own
    raise SystemExit(0)


def free_port_near(host: str, port: int) -> int | None:
    for p in range(port + 1, port + 50):
        with socket.socket(socket.AF_INET6 if ":" in host else socket.AF_INET) as s:
            try:
                s.bind((host, p))
                return p
            except OSError:
                continue
    return None


def main(argv: list[str] | None = None) -> None:
    parser = argparse.ArgumentParser(prog="gantry-lab", description="The IP02 gantry lab in a browser.")
    parser.add_argument("--version", action="version", version=f"gantry-lab {__version__}")
    sub = parser.add_subparsers(dest="command", required=True)
    serve = sub.add_parser("serve", help="serve the dashboard and the API")
    serve.add_argument("--host", default=None, help="address to listen on (default 127.0.0.1)")
    serve.add_argument("--port", type=int, default=None, help="port (default 8000)")
    serve.add_argument("--backend", choices=["sim", "quanser", "quanser-emulated"], default=None, metavar="BACKEND",
                       help="rig: sim (the digital twin, default), quanser (a Quanser board), or quanser-emulated "
                            "(the hardware path on an emulated board: Quanser's API over the twin)")
    serve.add_argument("--data-dir", type=Path, default=None,
                       help="where recordings, runs, notebooks and the compiled twin are kept (SQLite)")
    serve.add_argument("--broker", default=None, metavar="URL",
                       help="redis://HOST:PORT: reach rig agents on other machines, and share sessions with other "
                            "replicas of this server")
    serve.add_argument("--database", default=None, metavar="URL",
                       help="postgresql://USER@HOST/DB: runs, notebooks, recordings and the class kept there, shared "
                            "by replicas (default: SQLite in --data-dir)")
    agent = sub.add_parser("rig", help="run a rig next to its board (or a twin rig), for servers on a broker")
    agent.add_argument("--id", required=True, help="the rig's id, as GET /api/rigs lists it (letters, digits, _ and -)")
    agent.add_argument("--name", default=None, help="its name for people (default: the id)")
    agent.add_argument("--backend", choices=["sim", "quanser", "quanser-emulated", "replay"], default="sim",
                       metavar="BACKEND", help="sim (a twin rig, default), quanser (the board on this computer), "
                       "quanser-emulated, or replay (plays --recording; drives nothing)")
    agent.add_argument("--recording", default=None, metavar="FILE|ID", help="for --backend replay: a recording's CSV, "
                       "or its id in GANTRY_DATA_DIR or GANTRY_DATABASE; it loops")
    agent.add_argument("--broker", required=True, metavar="URL", help="redis://HOST:PORT, the servers' broker")
    args = parser.parse_args(argv)
    if args.command == "rig" and (args.backend == "replay") != (args.recording is not None):
        parser.error("--backend replay plays --recording FILE|ID (and --recording is for --backend replay only)")
    if args.command == "rig":
        run_rig(args)
    # a Ctrl+C before uvicorn listens for it (while the server's parts import) is a normal end as well; uvicorn
    # re-raises the one it caught after its clean shutdown
    with contextlib.suppress(KeyboardInterrupt):
        run_serve(args)
    raise SystemExit(0)


def run_serve(args: argparse.Namespace) -> None:
    """``gantry-lab serve``, until Ctrl+C or SIGTERM."""
    overrides = {k: v for k, v in {"host": args.host, "port": args.port, "backend": args.backend,
                                   "data_dir": args.data_dir, "broker": args.broker,
                                   "database": args.database}.items() if v is not None}
    if overrides.get("backend") == "quanser-emulated":
        overrides.update(backend="quanser", quanser_sdk="emulated")
    settings = settings_or_fail(overrides)
    check_data_dir(settings.data_dir)
    check_backend(settings.backend, settings.quanser_sdk)
    if settings.broker:
        check_broker(settings.broker)
    if settings.database:
        check_database(settings.database)
    use_numba_cache(settings.data_dir)

    from .web.app import create_app
    from .web.serve import make_server

    try:
        server, sock = make_server(create_app(settings), settings.host, settings.port)
    except OSError as exc:
        if exc.errno == errno.EADDRINUSE:
            near = free_port_near(settings.host, settings.port)
            fail(f"--port {settings.port}: the port is in use on {settings.host} (another gantry-lab?); "
                 + (f"try --port {near}" if near else "choose another with --port") + " (or GANTRY_PORT)")
        fail(f"--host {settings.host} --port {settings.port}: cannot listen there ({exc.strerror}); "
             "choose another address with --host or a port with --port")
    host = f"[{settings.host}]" if ":" in settings.host else settings.host
    rig = "emulated Quanser" if settings.backend == "quanser" and settings.quanser_sdk == "emulated" else settings.backend
    print(f"gantry-lab: the dashboard is on http://{host}:{sock.getsockname()[1]}/ ({rig} rig, "
          f"data in {settings.data_dir.resolve()}); Ctrl+C stops it", flush=True)
    with contextlib.suppress(KeyboardInterrupt):  # uvicorn re-raises the Ctrl+C it caught, after its clean shutdown
        server.run(sockets=[sock])
    exit_now()


def exit_now() -> NoReturn:
    """Exit 0 after the server's clean shutdown (every motor off, every child process gone, the database closed),
    without the interpreter's own teardown of numpy, numba, scipy and python-control's modules: it took 4-7 s
    on this 2-core machine under load (0.1 s with it skipped), and Ctrl+C is to be done within 2 s."""
    import atexit
    import logging
    import multiprocessing

    # the design pool's workers are not daemonic: stopped here, in case the lifespan's shutdown did not reach them
    # (a second Ctrl+C forces uvicorn's exit without it), else multiprocessing's exit function joins them forever
    # (os._exit skips the threading shutdown that would have told them to stop)
    left = [p for p in multiprocessing.active_children() if not p.daemon]
    for p in left:
        p.terminate()
    for p in left:
        p.join(1.0)
    atexit._run_exitfuncs()  # what the interpreter would run at exit (multiprocessing's finalizers, logging's)
    logging.shutdown()
    sys.stdout.flush()
    sys.stderr.flush()
    os._exit(0)


if __name__ == "__main__":
    main()
