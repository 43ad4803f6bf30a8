"""The stream's fan-out: one frame for every watcher, and a client that stops reading dropped to the slow rate."""

from __future__ import annotations

import json
import socket
import time
from urllib.parse import urlparse

import httpx
import numpy as np
import pytest
from numpy.testing import assert_allclose
from websockets.sync.client import connect as ws_connect

from backend.lab.hub import SLOW_EVERY, text_frame
from tests.backend.lab_procs import until
from tests.backend.streams import Stream


def test_a_frame_is_one_unmasked_text_frame_any_client_reads():
    assert text_frame('{"a": 1}') == b"\x81\x08" + b'{"a": 1}'
    assert text_frame("x" * 300)[:4] == b"\x81\x7e\x01\x2c"  # 126: a 16-bit length follows


# the realtime tier: real sockets filling over 10-15 s of the wall's, with a sleep of a second at the slow rate;
# the rule itself (slow, stalled, what is kept) is the default tier's, on a backlog the test sets (test_hub.py)
@pytest.mark.realtime
def test_a_client_that_stops_reading_is_dropped_to_the_slow_rate_and_the_other_gets_every_frame(client, server):
    made = client.post("/api/sessions", json={"backend": "sim"})
    assert made.status_code == 201, made.text
    sid = made.json()["id"]
    fast = Stream(server, sid)
    sock = socket.socket()
    sock.setsockopt(socket.SOL_SOCKET, socket.SO_RCVBUF, 2048)  # a tiny window: the server sees it within seconds
    u = urlparse(server)
    sock.connect((u.hostname, u.port))
    try:
        # max_queue=1: the client's reader stops once it holds a message nobody takes (it stops reading)
        with ws_connect(server.replace("http", "ws", 1) + f"/api/sessions/{sid}/stream", sock=sock, max_queue=1,
                        compression=None, ping_interval=None, open_timeout=10) as slow:
            until(lambda: httpx.get(f"{server}/api/sessions/{sid}").json()["observers_slow"] == 1, 30, step_s=0.1)
            n_slow = len(fast.of("samples"))
            time.sleep(1.0)  # a second at the slow rate (25 frames for the other watcher)
            n_after = len(fast.of("samples"))
            # it reads again: what it was sent, in order, and the notes of what it was not
            got: list[dict] = []
            while sum(m["type"] == "dropped" for m in got) < 3 or got[-1]["type"] == "dropped":
                got.append(json.loads(slow.recv(timeout=10)))
        notes = [k for k, m in enumerate(got) if m["type"] == "dropped"]
        assert [got[k]["every"] for k in notes] == [SLOW_EVERY] * len(notes)
        assert [got[k]["frames"] for k in notes] == [SLOW_EVERY - 1] * len(notes)  # the slow rate: one in five
        # each note just ahead of the samples frame it was sent with, 0.2 s of the rig's samples apart
        t_after = [got[k + 1]["t_s"][0] for k in notes]
        assert_allclose(np.diff(t_after), SLOW_EVERY * 0.04, rtol=0, atol=1e-6)
        # the other watcher was never held back: every frame, every sample, 25 frames a second meanwhile
        assert not fast.of("dropped")
        with fast._lock:
            t = np.array(fast.t)
        assert_allclose(np.diff(t), 0.004, rtol=0, atol=1e-9)
        assert n_after - n_slow >= 15, f"the reading watcher got {n_after - n_slow} frames in a second"
    finally:
        fast.close()
        client.delete(f"/api/sessions/{sid}", headers={"Authorization": f"Bearer {made.json()['operator_token']}"})
