"""An operator in a process of its own (the page, as a script): auth, then a heartbeat every 0.2 s, forever.

Run as ``python operator_client.py WS_URL TOKEN``; a test freezes it (SIGSTOP) or kills it as a real laptop
or page would freeze or die. It prints "ready" once authenticated.
"""

from __future__ import annotations

import json
import sys
import time

from websockets.sync.client import connect


def main() -> None:
    url, token = sys.argv[1], sys.argv[2]
    with connect(url, open_timeout=10) as ws:
        ws.send(json.dumps({"type": "auth", "token": token}))
        while json.loads(ws.recv(timeout=10)).get("role") != "operator":
            pass
        print("ready", flush=True)
        while True:
            ws.send('{"type": "heartbeat"}')
            time.sleep(0.2)


if __name__ == "__main__":
    main()
