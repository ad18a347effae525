"""A Zenoh peer that subscribes to ``**`` on given endpoints and reads slowly or not at all.

Run as its own process (``python -m tests.stuck_reader passive|slow ENDPOINT...``), as a hostile or
merely careless peer would be: Zenoh's runtime is per process, so a reader stuck in the test's own
process would also stall the orchestrator's session there. It prints ``subscribed`` once its
subscriber is declared, then counts what it reads until stdin closes.
"""

from __future__ import annotations

import json
import sys
import threading

SLOW_CALLBACK_S = 0.05  # [s] the slow reader's sleep per sample: 20 samples/s against thousands sent
PASSIVE_CHANNEL = 16  # samples the passive reader's channel holds before Zenoh must wait for it


def main(argv: list[str]) -> int:
    import zenoh

    kind, endpoints = argv[0], argv[1:]
    conf = zenoh.Config()
    conf.insert_json5("mode", '"peer"')
    conf.insert_json5("scouting/multicast/enabled", "false")
    conf.insert_json5("connect/endpoints", json.dumps(endpoints))
    conf.insert_json5("listen/endpoints", "[]")
    received = [0]
    closing = threading.Event()  # set when stdin closes: the run is over, and the reader drains at once

    def slowly(_sample) -> None:
        received[0] += 1
        closing.wait(SLOW_CALLBACK_S)  # slow while the run goes on (the samples it holds back then)

    session = zenoh.open(conf)
    if kind == "passive":
        channel = session.declare_subscriber("**", zenoh.handlers.FifoChannel(PASSIVE_CHANNEL))
    else:
        channel = None
        session.declare_subscriber("**", slowly)
    print("subscribed", flush=True)
    sys.stdin.read()  # until the test closes our stdin
    closing.set()  # a session whose callback is still sleeping on its backlog cannot close sooner
    if channel is not None:  # read again: a session whose handler is blocked cannot close
        threading.Thread(target=lambda: [received.__setitem__(0, received[0] + 1) for _ in channel],
                         daemon=True).start()
    session.close()
    print(f"received {received[0]}", flush=True)
    return 0


if __name__ == "__main__":
    sys.exit(main(sys.argv[1:]))
