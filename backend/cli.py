"""The ``gantry-lab`` command."""

from __future__ import annotations

import argparse
from pathlib import Path

import uvicorn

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

    uvicorn.run(create_app(settings), host=settings.host, port=settings.port, log_level="info")


if __name__ == "__main__":
    main()
