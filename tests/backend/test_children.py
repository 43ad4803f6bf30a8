"""How a server's children start (Settings.start_method): spawned, a fresh interpreter each, or forked from one
warm parent (the forkserver, which imported and warmed backend.preload); read from /proc, as the OS sees them."""

from __future__ import annotations

import os
from pathlib import Path

import pydantic
import pytest

from backend.children import context
from backend.rig.worker import WorkerConfig
from backend.settings import Settings

from ..conftest import running_server, warm


def children(pid: int) -> dict[int, str]:
    """pid → command line of every process whose parent is ``pid`` (not zombies)."""
    found = {}
    for entry in Path("/proc").iterdir():
        if not entry.name.isdigit():
            continue
        try:
            stat = (entry / "stat").read_text().rsplit(")", 1)[1].split()
            cmd = (entry / "cmdline").read_bytes().replace(b"\0", b" ").decode()
        except OSError:
            continue
        if int(stat[1]) == pid and stat[0] not in "ZX":
            found[int(entry.name)] = cmd
    return found


@pytest.mark.parametrize("method", ["spawn", "forkserver"])
def test_a_servers_twin_rig_and_design_worker_start_as_its_setting_says(tmp_path, method):
    before = set(children(os.getpid()))
    with running_server(tmp_path, start_method=method) as base:
        health = warm(base)
        assert health["warm_up"] == {"ready": 2, "total": 2}
        new = {p: c for p, c in children(os.getpid()).items() if p not in before}
        spawned = [p for p, c in new.items() if "multiprocessing.spawn" in c]
        if method == "spawn":  # the rig process and the design worker: fresh interpreters, children of the server
            assert len(spawned) == 2, new
        else:  # none spawned: both are forks of the tests' forkserver (started once, before this server)
            assert spawned == [], new
            servers = [p for p, c in children(os.getpid()).items() if "multiprocessing.forkserver" in c]
            assert len(servers) == 1, children(os.getpid())
            forks = children(servers[0])
            assert len(forks) >= 2, forks  # this server's two (and any other server's of this process)
            assert all(c == next(iter(forks.values())) for c in forks.values())  # forks: the parent's command line


def test_an_unknown_start_method_is_refused_by_name():
    with pytest.raises(ValueError, match="start method 'fork': expected one of spawn, forkserver"):
        context("fork")
    with pytest.raises(pydantic.ValidationError, match="start_method"):
        Settings(start_method="fork")  # type: ignore[arg-type]


def nice(pid: int) -> int:
    return int(Path(f"/proc/{pid}/stat").read_text().rsplit(")", 1)[1].split()[16])


@pytest.mark.parametrize(("priority", "rig_nice"), [("rig", -10), ("normal", 0)])
def test_a_twins_rig_process_is_ahead_of_the_machine_unless_the_setting_says_normal(tmp_path, priority, rig_nice):
    """The design worker always yields (nice 10); the twin's rig process is at the rig's -10 (the product's
    default) or, with twin_priority="normal", at the machine's own 0. (A board's is always ahead: Settings.
    worker_config, checked below without a board.)"""
    servers = [p for p, c in children(os.getpid()).items() if "multiprocessing.forkserver" in c]
    assert len(servers) == 1, children(os.getpid())
    before = set(children(servers[0]))
    with running_server(tmp_path, twin_priority=priority) as base:
        warm(base)
        new = [p for p in children(servers[0]) if p not in before]
        assert sorted(nice(p) for p in new) == sorted([rig_nice, 10]), {p: nice(p) for p in new}
    s = Settings(twin_priority=priority)  # type: ignore[arg-type]
    assert s.worker_config("sim", None).ahead is (priority == "rig")
    assert s.worker_config("quanser", None).ahead is True
    assert WorkerConfig(kind="quanser", twin_ahead=False).ahead is True  # whoever builds a board's configuration


def test_a_killed_design_worker_is_a_503_and_a_new_pool_takes_the_next_request(tmp_path):
    """A design worker killed (the OOM killer, a stray kill): the request it broke is a 503 that says to try again,
    never a 500, and the server does not stay broken: a new pool warms up and answers (gains as the report's)."""
    import signal

    import httpx

    servers = [p for p, c in children(os.getpid()).items() if "multiprocessing.forkserver" in c]
    before = set(children(servers[0]))
    body = {"controller": "regulator", "poles": ["-1.8182+1.9067j", "-1.8182-1.9067j", -10, -20]}
    with running_server(tmp_path) as base, httpx.Client(base_url=base, timeout=60) as c:
        warm(base)
        assert c.post("/api/gains", json=body).status_code == 200
        worker = next(p for p in children(servers[0]) if p not in before and nice(p) == 10)
        os.kill(worker, signal.SIGKILL)
        broken = c.post("/api/gains", json=body)
        assert broken.status_code == 503 and "try again" in broken.json()["detail"], broken.text
        assert int(broken.headers["Retry-After"]) >= 1
        assert warm(base)["warm_up"] == {"ready": 2, "total": 2}  # the new worker warmed up
        again = c.post("/api/gains", json=body)
        assert again.status_code == 200, again.text
        assert again.json()["K"] == pytest.approx([40.13, -63.95, 19.30, 2.166], abs=0.01)  # the report's Table 5
