"""The house's layers (issue #28), read from the source with ``ast``: HTTP only in ``backend/web``, SQL only in
``backend/store``, and no import cycle, among backend's packages or among its modules. Beside
tests/core/test_purity.py, which keeps gantry_core free of the server."""

from __future__ import annotations

import ast
import re
from pathlib import Path

import pytest

BACKEND = Path(__file__).resolve().parents[2] / "backend"
HTTP = {"fastapi", "fastapi_offline", "starlette", "uvicorn"}
SQL_DRIVERS = {"sqlite3", "asyncpg", "psycopg", "psycopg_pool", "psycopg2"}
SQL = re.compile(r"^\s*(SELECT|INSERT|UPDATE|DELETE|CREATE|DROP|ALTER|PRAGMA|REPLACE)\b", re.IGNORECASE)


def modules(root: Path) -> dict[str, tuple[Path, ast.Module]]:
    """Each module under root by its dotted name (a package by its own name), parsed."""
    out = {}
    for p in sorted(root.rglob("*.py")):
        parts = list(p.relative_to(root.parent).with_suffix("").parts)
        if parts[-1] == "__init__":
            parts = parts[:-1]
        out[".".join(parts)] = (p, ast.parse(p.read_text(), str(p)))
    return out


def imports(name: str, path: Path, tree: ast.Module, known: set[str]) -> set[str]:
    """Every module this one imports, anywhere in it (functions and TYPE_CHECKING blocks too: a cycle hidden
    under TYPE_CHECKING is still a cycle), relative imports resolved; ``from pkg import mod`` names mod."""
    package = name.split(".") if path.name == "__init__.py" else name.split(".")[:-1]
    out: set[str] = set()
    for node in ast.walk(tree):
        if isinstance(node, ast.Import):
            out |= {a.name for a in node.names}
        elif isinstance(node, ast.ImportFrom):
            base = node.module or ""
            if node.level:
                base = ".".join(package[: len(package) - node.level + 1] + ([node.module] if node.module else []))
            for a in node.names:
                out.add(f"{base}.{a.name}" if f"{base}.{a.name}" in known else base)
    return out


def layer(module: str) -> str:
    """The package a module belongs to: backend's first level (a top-level module is a layer of its own)."""
    return ".".join(module.split(".")[:2])


def cycles(graph: dict[str, set[str]]) -> list[list[str]]:
    """The strongly connected components of more than one node (Tarjan's algorithm), each sorted."""
    index: dict[str, int] = {}
    low: dict[str, int] = {}
    stack: list[str] = []
    on: set[str] = set()
    found: list[list[str]] = []

    def visit(v: str) -> None:
        index[v] = low[v] = len(index)
        stack.append(v)
        on.add(v)
        for w in sorted(graph.get(v, ())):
            if w not in index:
                visit(w)
                low[v] = min(low[v], low[w])
            elif w in on:
                low[v] = min(low[v], index[w])
        if low[v] == index[v]:
            comp = []
            while True:
                w = stack.pop()
                on.discard(w)
                comp.append(w)
                if w == v:
                    break
            if len(comp) > 1:
                found.append(sorted(comp))

    for v in sorted(graph):
        if v not in index:
            visit(v)
    return found


def sql_calls(tree: ast.Module) -> list[int]:
    """Lines that hand an SQL string to an ``execute`` (or ``executemany``/``executescript``)."""
    lines = []
    for node in ast.walk(tree):
        if (isinstance(node, ast.Call) and isinstance(node.func, ast.Attribute)
                and node.func.attr in ("execute", "executemany", "executescript") and node.args):
            first = node.args[0]
            text = "".join(s.value for s in ast.walk(first) if isinstance(s, ast.Constant) and isinstance(s.value, str))
            if SQL.match(text):
                lines.append(node.lineno)
    return lines


def violations(root: Path) -> dict[str, list[str]]:
    mods = modules(root)
    known = set(mods)
    graph = {m: imports(m, *mods[m], known) for m in mods}
    out: dict[str, list[str]] = {"http": [], "sql": [], "module cycles": [], "package cycles": []}
    for m, deps in sorted(graph.items()):
        tops = {d.split(".")[0] for d in deps}
        if layer(m) != f"{root.name}.web" and tops & HTTP:
            out["http"].append(f"{m} imports {', '.join(sorted(tops & HTTP))}")
        if layer(m) != f"{root.name}.store":
            if tops & SQL_DRIVERS:
                out["sql"].append(f"{m} imports {', '.join(sorted(tops & SQL_DRIVERS))}")
            out["sql"] += [f"{m}:{line} executes SQL" for line in sql_calls(mods[m][1])]
    inner = {m: {d for d in deps if d in known and d != m} for m, deps in graph.items()}
    out["module cycles"] = [" <-> ".join(c) for c in cycles(inner)]
    packages: dict[str, set[str]] = {}
    for m, deps in inner.items():
        packages.setdefault(layer(m), set()).update(layer(d) for d in deps if layer(d) != layer(m))
    out["package cycles"] = [" <-> ".join(c) for c in cycles(packages)]
    return out


@pytest.mark.parametrize("kind", ["http", "sql", "module cycles", "package cycles"])
def test_the_backend_keeps_its_layers(kind):
    assert violations(BACKEND)[kind] == []


def test_the_layer_check_finds_what_it_looks_for(tmp_path):
    """The check on a small tree that breaks each rule once: every breach is found, and nothing else."""
    pkg = tmp_path / "app"
    files = {
        "__init__.py": "",
        "web/__init__.py": "",
        "web/routes.py": "from fastapi import APIRouter\nfrom ..lab import rules\n",
        "lab/__init__.py": "",
        "lab/rules.py": "from starlette.requests import Request\nfrom . import queue\n",
        "lab/queue.py": "from typing import TYPE_CHECKING\nif TYPE_CHECKING:\n    from .rules import x\n",
        "lab/people.py": "def f(db):\n    db.execute('SELECT name FROM students WHERE id = ?', (1,))\n"
                         "    db.execute('not sql')\n",
        "store/__init__.py": "",
        "store/db.py": "import sqlite3\nfrom ..runs import plan\n\ndef f(db):\n    db.execute('CREATE TABLE t (x)')\n",
        "runs/__init__.py": "",
        "runs/plan.py": "import psycopg\nfrom ..store import db\n",
    }
    for name, text in files.items():
        (pkg / name).parent.mkdir(parents=True, exist_ok=True)
        (pkg / name).write_text(text)
    found = violations(pkg)
    assert found["http"] == ["app.lab.rules imports starlette"]
    assert found["sql"] == ["app.lab.people:2 executes SQL", "app.runs.plan imports psycopg"]
    assert found["module cycles"] == ["app.lab.queue <-> app.lab.rules", "app.runs.plan <-> app.store.db"]
    assert found["package cycles"] == ["app.runs <-> app.store"]


@pytest.mark.parametrize("package", ["backend.lab", "backend.store", "backend.broker", "backend.web", "backend.plants"])
def test_each_layers_public_names_are_its_inits_and_resolve(package):
    import importlib

    mod = importlib.import_module(package)
    assert mod.__all__ == sorted(mod.__all__, key=lambda n: (0 if n.isupper() else 1 if n[0].isupper() else 2, n))
    for name in mod.__all__:
        assert getattr(mod, name).__module__.startswith(package + "."), name
    with pytest.raises(AttributeError, match="no attribute 'nothing'"):
        _ = mod.nothing
