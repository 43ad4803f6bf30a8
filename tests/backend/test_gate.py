"""The broker's gate (backend.broker.gate): its probe thread on a real redis-server, stopped with its server."""

from __future__ import annotations

import threading
from pathlib import Path
from typing import Any

from backend.broker.gate import Gate

from .lab_procs import start_redis, until


def test_a_gate_closed_between_its_ping_and_the_answer_ends_its_probe_quietly(tmp_path: Path) -> None:
    """A server's stop closes its gate from another thread, whatever the probe is doing: closed between the
    ping and the read of its answer (CI saw this at an in-process replica's stop), the probe ends, and nothing
    escapes its thread (redis-py's reader finds its buffer gone: an AttributeError)."""
    proc, url = start_redis(tmp_path)
    escaped: list[BaseException | None] = []
    hook = threading.excepthook
    threading.excepthook = lambda args: escaped.append(args.exc_value)
    before = set(threading.enumerate())
    try:
        gate = Gate(url)
        probe = next(t for t in threading.enumerate() if t not in before and t.name == "gantry-broker-probe")
        until(lambda: gate.open, 5, step_s=0.01)
        closing = threading.Event()
        send = gate._probe.send_command

        def sent_then_closed(*args: Any, **kwargs: Any) -> None:  # the server stops right after this ping went
            send(*args, **kwargs)
            if closing.is_set():
                gate.close()

        gate._probe.send_command = sent_then_closed  # type: ignore[method-assign]
        closing.set()
        probe.join(5)
        assert not probe.is_alive()
        assert escaped == []
    finally:
        threading.excepthook = hook
        proc.kill()
        proc.wait()
