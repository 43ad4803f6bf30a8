"""A Redis client that fails fast: while Redis does not answer, a call is refused at once instead of waiting.

A Redis that is stopped (``SIGSTOP``), cut off or overloaded does not refuse a
connection, it just does not answer: every call would wait its socket timeout,
and a call made on the event loop would hold every request of the replica
(health, the twins) that long. So one thread of its own pings Redis every
``PROBE_S`` on a connection of its own; a ping unanswered for ``SLOW_S`` (its
answer not even waiting on the socket: a process too busy to read it is not a
Redis that does not answer), or one that failed, shuts the gate, and the next
answered ping opens it. Every call
through ``Gate.client`` checks the gate before it writes (one comparison), and
waits at most ``CALL_TIMEOUT_S`` when it is the one that finds Redis gone.
"""

from __future__ import annotations

import select
import threading
from typing import Any

import redis
from redis.backoff import NoBackoff
from redis.retry import Retry

from ..clock import REAL, Clock

PROBE_S = 0.05
SLOW_S = 0.5  # a loopback or LAN ping takes well under a millisecond; a loaded machine can pause Redis a while
CALL_TIMEOUT_S = 0.3  # the longest one call waits (no retries): a 503 within 0.5 s, not 4 x 5 s


class _Gated(redis.Connection):
    gate: Gate

    def send_packed_command(self, command: Any, check_health: bool = True) -> None:
        if not self.gate.open:
            raise redis.ConnectionError(f"Redis does not answer ({self.gate.why})")
        super().send_packed_command(command, check_health)


class Gate:
    """Whether Redis answers now, from a probe thread; and a client whose calls are refused while it does not."""

    def __init__(self, url: str, clock: Clock = REAL) -> None:
        self._clock = clock
        kw = redis.connection.parse_url(url)
        self._probe = redis.Connection(host=kw.get("host", "localhost"), port=int(kw.get("port", 6379)),
                                       password=kw.get("password"), username=kw.get("username"),
                                       socket_timeout=5.0, socket_connect_timeout=1.0, retry=Retry(NoBackoff(), 0))
        self._sent_s: float | None = None  # when the ping in flight was sent (clock.now())
        self._failed = ""
        self._stop = threading.Event()
        conn = type("GatedConnection", (_Gated,), {"gate": self})
        # a connection that Redis closed (a restart, a cut healed) is made again once, at once; a call that
        # times out is not tried again (that Redis does not answer: the gate shuts)
        self.client = redis.Redis.from_url(url, socket_timeout=CALL_TIMEOUT_S, socket_connect_timeout=CALL_TIMEOUT_S,
                                           retry=Retry(NoBackoff(), 1, supported_errors=(redis.ConnectionError,)),
                                           health_check_interval=10, connection_class=conn)
        threading.Thread(target=self._run, name="gantry-broker-probe", daemon=True).start()

    @property
    def why(self) -> str:
        """Why the gate is shut ("" while it is open)."""
        sent = self._sent_s
        if sent is not None and self._clock.now() - sent > SLOW_S and not self._answered():
            return f"no answer to a ping for {self._clock.now() - sent:.1f} s"
        return self._failed

    def _answered(self) -> bool:
        """The ping's answer is on the socket, not read yet (the probe thread is waiting for the CPU)."""
        sock = getattr(self._probe, "_sock", None)
        try:
            return sock is not None and bool(select.select([sock], [], [], 0)[0])
        except (OSError, ValueError):
            return False

    @property
    def open(self) -> bool:
        return not self.why

    def _run(self) -> None:
        while not self._stop.is_set():
            self._sent_s = self._clock.now()
            try:
                self._probe.send_command("PING")
                self._probe.read_response()
                self._failed = ""
            except redis.RedisError as exc:
                self._failed = str(exc) or type(exc).__name__
                self._probe.disconnect()
            except (AttributeError, OSError, ValueError):
                # close() disconnects the probe from another thread, under a read in flight: redis-py's reader
                # then finds its buffer gone (CI saw the AttributeError escape the thread at a server's stop)
                if not self._stop.is_set():
                    raise
                return
            finally:
                self._sent_s = None
            self._stop.wait(PROBE_S)

    def close(self) -> None:
        self._stop.set()  # before the disconnect: the probe thread then ends quietly on what that does to its read
        self._probe.disconnect()
        self.client.close()
