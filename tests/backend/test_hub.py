"""The fan-out's rule for a client that stops reading, on a writer whose backlog the test sets (no socket, no clock)."""

from __future__ import annotations

import json

from backend.lab.hub import SLOW_BYTES, SLOW_EVERY, STALLED_BYTES, Subscriber, text_frame


class Backlog:
    """A client's socket as the hub sees it: the frames written, and the bytes the test says wait unsent."""

    def __init__(self) -> None:
        self.frames: list[dict[str, object]] = []
        self.unsent = 0

    def write_frame(self, frame: bytes) -> bool:
        self.frames.append(json.loads(frame[2:] if frame[1] < 126 else frame[4:]))  # a server's unmasked frame
        return True

    def unsent_bytes(self) -> int:
        return self.unsent


def send(sub: Subscriber, msg: dict[str, object]) -> None:
    sub.deliver(text_frame(json.dumps(msg)), msg["type"] == "samples")


def test_a_stalled_client_misses_samples_but_gets_the_trip_it_missed_before_anything_else():
    w = Backlog()
    sub = Subscriber(64, w)
    w.unsent = STALLED_BYTES + 1  # stopped reading
    send(sub, {"type": "samples", "n": 1})
    send(sub, {"type": "event", "kind": "x_limit"})
    send(sub, {"type": "state", "state": "tripped"})
    send(sub, {"type": "samples", "n": 2})
    assert w.frames == [] and sub.dropped == 2  # nothing written while it is stalled; the two samples frames lost
    w.unsent = 0  # it reads again
    send(sub, {"type": "samples", "n": 3})
    kinds = [f["type"] for f in w.frames]
    # the trip and the state first, in order, then what it lost said, then the newest samples
    assert kinds == ["event", "state", "dropped", "samples"], kinds
    assert w.frames[1]["state"] == "tripped" and w.frames[2]["frames"] == 2 and w.frames[3]["n"] == 3


def test_a_slow_client_gets_one_samples_frame_in_five_and_every_state():
    w = Backlog()
    sub = Subscriber(64, w)
    w.unsent = SLOW_BYTES + 1
    for n in range(2 * SLOW_EVERY):
        send(sub, {"type": "samples", "n": n})
        send(sub, {"type": "state", "n": n})
    samples = [f for f in w.frames if f["type"] == "samples"]
    assert len(samples) == 2 and sub.slow  # one in five
    assert [f["n"] for f in w.frames if f["type"] == "state"] == list(range(2 * SLOW_EVERY))  # every state
