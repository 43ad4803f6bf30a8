"""The ``gantry-lab`` command."""

from __future__ import annotations

import argparse
from pathlib import Path

from .settings import Settings


def main(argv: list[str] | None = None) -> None:
    parser = argparse.ArgumentParser(prog="gantry-lab", description="The IP02 gantry lab in a browser.")
    sub = parser.add_subparsers(dest="command", required=True)
    serve = sub.add_parser("serve", help="serve the dashboard and the API")
    serve.add_argument("--host", default=None, help="address to listen on (default 127.0.0.1)")
    serve.add_argument("--port", type=int, default=None, help="port (default 8000)")
    serve.add_argument("--backend", choices=["sim", "quanser"], default=None,
                       help="rig: the digital twin (sim, default) or a Quanser board")
    serve.add_argument("--data-dir", type=Path, default=None, help="where recordings are stored (SQLite)")
    args = parser.parse_args(argv)
    overrides = {k: v for k, v in {"host": args.host, "port": args.port, "backend": args.backend,
                                   "data_dir": args.data_dir}.items() if v is not None}
    settings = Settings(**overrides)
    from .app import create_app
    from .serve import make_server

    server, sock = make_server(create_app(settings), settings.host, settings.port)
    host = f"[{settings.host}]" if ":" in settings.host else settings.host
    print(f"gantry-lab: the dashboard is on http://{host}:{sock.getsockname()[1]}/ ({settings.backend} rig, "
          f"data in {settings.data_dir.resolve()}); Ctrl+C stops it", flush=True)
    server.run(sockets=[sock])


if __name__ == "__main__":
    main()
