"""What closing a Zenoh session does to samples still queued for a subscriber that is behind.

    .venv/bin/python bench/zenoh_close.py [--n 3000] [--linger-s 0 6] [--consumer-ms 3]

A router on loopback, a subscriber process whose callback takes ``--consumer-ms`` per sample (a
recorder starved of CPU), and a publisher process that puts ``--n`` samples at 1 kHz (express,
congestion control BLOCK, as the services' control streams) and then waits ``--linger-s`` before
closing its session. Prints how many samples the subscriber got, for each linger. Why the services
keep their session open until the recorder acknowledges their end-of-stream counts
(``recorder/ack``, docs/recorder.md): with no linger the publisher's close throws away what is
still queued.
"""

from __future__ import annotations

import argparse
import subprocess
import sys
import time
from pathlib import Path

ROOT = Path(__file__).resolve().parents[1]
if str(ROOT) not in sys.path:
    sys.path.insert(0, str(ROOT))

import zenoh  # noqa: E402

from ddteleop.ports import free_port  # noqa: E402
from services.common.zenoh_config import zenoh_config  # noqa: E402

KEY = "bench/zenoh_close/data"


def publisher(endpoint: str, n: int, linger_s: float) -> None:
    s = zenoh.open(zenoh_config(mode="peer", connect=[endpoint]))
    p = s.declare_publisher(KEY, congestion_control=zenoh.CongestionControl.BLOCK, express=True)
    time.sleep(1.0)  # the subscriber's declaration reaches us
    for i in range(n):
        p.put(i.to_bytes(8, "little") + b"\0" * 400)
        time.sleep(0.001)
    time.sleep(linger_s)
    s.close()


def subscriber(endpoint: str, consumer_ms: float, listen_s: float) -> None:
    s = zenoh.open(zenoh_config(mode="peer", connect=[endpoint]))
    got = []

    def on_sample(sample):
        got.append(int.from_bytes(sample.payload.to_bytes()[:8], "little"))
        time.sleep(consumer_ms / 1e3)

    sub = s.declare_subscriber(KEY, on_sample)
    time.sleep(listen_s)
    sub.undeclare()
    print(len(got), flush=True)
    s.close()


def main(argv=None) -> int:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--n", type=int, default=3000)
    ap.add_argument("--linger-s", type=float, nargs="+", default=[0.0, 6.0])
    ap.add_argument("--consumer-ms", type=float, default=3.0)
    ap.add_argument("--role", choices=("pub", "sub"), help=argparse.SUPPRESS)
    ap.add_argument("--endpoint", help=argparse.SUPPRESS)
    args = ap.parse_args(argv)
    if args.role == "pub":
        publisher(args.endpoint, args.n, args.linger_s[0])
        return 0
    if args.role == "sub":
        subscriber(args.endpoint, args.consumer_ms, args.n * args.consumer_ms / 1e3 + 5.0)
        return 0
    endpoint = f"tcp/127.0.0.1:{free_port()}"
    router = zenoh.open(zenoh_config(mode="router", listen=[endpoint]))
    try:
        for linger in args.linger_s:
            me = [sys.executable, __file__, "--endpoint", endpoint, "--n", str(args.n),
                  "--consumer-ms", str(args.consumer_ms)]
            sub = subprocess.Popen(me + ["--role", "sub"], stdout=subprocess.PIPE, text=True)
            time.sleep(0.5)
            pub = subprocess.Popen(me + ["--role", "pub", "--linger-s", str(linger)])
            pub.wait()
            out, _ = sub.communicate()
            print(f"publisher closed {linger:g} s after its last put: the subscriber got {out.strip()} of {args.n} "
                  f"(it takes {args.consumer_ms:g} ms per sample)", flush=True)
    finally:
        router.close()
    return 0


if __name__ == "__main__":
    sys.exit(main())
