"""A keyless rogue client that floods a mission's netsim as fast as one client can send.

``python tests/security/_flooder.py ENDPOINT MISSION N --count K [--config FILE]`` publishes,
round-robin over the keys only the netsim subscribes to (``radio/tx/<i>`` and ``telemetry/<i>``
for each of the N agents, and ``netsim/stage``), at most K
messages: random bytes and well-formed unsigned or wrongly signed messages, with BLOCK
congestion control so that each one reaches the router. It stops early when its stdin closes,
and prints one JSON line: ``{"sent": ..., "seconds": ...}``. Used by the flood test and by
``make bench`` (section ``flood``).
"""

from __future__ import annotations

import argparse
import json
import os
import sys
import threading
import time

import numpy as np
import zenoh

from netsim import keys
from netsim import messages as m
from netsim.zenoh_transport import client_config


def _payloads(mission: str, n: int, rng: np.random.Generator) -> list[bytes]:
    """A pool of what a keyless rogue can make: garbage, unsigned and wrongly signed messages."""
    wrong = bytes(rng.integers(0, 256, 32, dtype=np.uint8))
    out = [bytes(rng.integers(0, 256, int(size), dtype=np.uint8)) for size in rng.integers(16, 400, 32)]
    for i in range(max(n, 1)):
        ack = m.Ack(mission=mission, sender=i, recipient=(i + 1) % max(n, 2), stage=0, seq=i, acked_seq=0)
        tele = m.Telemetry(mission=mission, sender=i, position=np.array([float(i)]))
        out += [m.encode(ack), m.encode(ack, wrong), m.encode(tele, wrong)]
    return out


def _open(conf: zenoh.Config, within_s: float = 60.0) -> zenoh.Session:
    """A session, as soon as the router is up (it may start after this process)."""
    deadline = time.monotonic() + within_s
    while True:
        try:
            return zenoh.open(conf)
        except zenoh.ZError:
            if time.monotonic() > deadline:
                raise
            time.sleep(0.05)


def main(argv: list[str] | None = None) -> int:
    p = argparse.ArgumentParser(description=__doc__)
    p.add_argument("endpoint")
    p.add_argument("mission")
    p.add_argument("agents", type=int)
    p.add_argument("--count", type=int, required=True, help="messages at most")
    p.add_argument("--config", help="Zenoh JSON5 client config")
    args = p.parse_args(argv)
    stop = threading.Event()

    def watch_stdin() -> None:
        while os.read(sys.stdin.fileno(), 1024):
            pass
        stop.set()

    threading.Thread(target=watch_stdin, daemon=True).start()
    rng = np.random.default_rng(0xF100D)
    pool = _payloads(args.mission, args.agents, rng)
    mission, n = args.mission, args.agents
    targets = [keys.radio_tx(mission, i) for i in range(n)] + [keys.telemetry(mission, i) for i in range(n)]
    targets.append(keys.netsim_stage(mission))
    session = _open(client_config(args.endpoint, config_file=args.config))
    sent, t0 = 0, time.monotonic()
    try:
        pubs = [session.declare_publisher(k, congestion_control=zenoh.CongestionControl.BLOCK) for k in targets]
        print("FLOODING", flush=True)
        while sent < args.count and not stop.is_set():
            for pub in pubs:
                pub.put(pool[sent % len(pool)])
                sent += 1
    finally:
        session.close()
    print(json.dumps({"sent": sent, "seconds": time.monotonic() - t0}), flush=True)
    return 0


if __name__ == "__main__":
    sys.exit(main())
