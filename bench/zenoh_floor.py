"""The latency floor of the transport: bare zenoh-python ping-pong between two processes.

    python bench/zenoh_floor.py --samples 2000 --json runs/zenoh_floor.json [--realtime-priority 10]

A router and a "pong" process are started on loopback; this process sends a ping (express, real-time
priority, the QoS of the control streams), the pong process stamps it and answers at once, and the
next ping goes out only after the answer (no queueing), paced at ``--rate-hz``. Both directions'
one-way latencies come from ``time.time_ns()`` of two processes on one host (one clock). No wire
codec, no bus loop: what any ddteleop latency is to be compared with. ``measure_floor(...)`` returns
the same dict for the loop benchmark.

``--subscribers N`` (default 1) adds N - 1 listener processes that subscribe to the ping as well and
only stamp it: the publisher then fans each ping out to N subscribers, as a trial's ``master/state``
goes to 4 (assist, operator, recorder, launcher). ``fanout`` in the result pools the ping's one-way
latency at all N; the ping-pong figures are the pong's as before.
"""

from __future__ import annotations

import argparse
import json
import os
import signal
import struct
import subprocess
import sys
import threading
import time
from pathlib import Path

import numpy as np
import zenoh

ROOT = Path(__file__).resolve().parents[1]
if str(ROOT) not in sys.path:
    sys.path.insert(0, str(ROOT))

from ddteleop.ports import free_port, wait_port  # noqa: E402
from services.common.orphans import stop_processes  # noqa: E402
from services.common.zenoh_bus import set_realtime  # noqa: E402
from services.common.zenoh_config import RUNTIME_DEFAULT, zenoh_config  # noqa: E402

BARE_RUNTIME = "()"  # ZENOH_RUNTIME for Zenoh's own defaults
_STAMP = struct.Struct("<qqq")  # ping send, pong receive, pong send (ns)


def _publisher(session, key):
    return session.declare_publisher(key, express=True, priority=zenoh.Priority.REAL_TIME,
                                     congestion_control=zenoh.CongestionControl.BLOCK)


def _serve_ping(endpoint: str, prefix: str, ready_key: str, realtime_priority: int | None, mode: str,
                make_callback) -> None:
    """A child process's life: a session, a subscriber of the ping whose callback is
    ``make_callback(session)`` (it may declare what it needs), a token at ``ready_key``, then
    serve until SIGINT/SIGTERM and close everything."""
    if realtime_priority:
        set_realtime(realtime_priority)
    session = zenoh.open(zenoh_config(mode=mode, connect=[endpoint]))
    done = threading.Event()
    for s in (signal.SIGINT, signal.SIGTERM):
        signal.signal(s, lambda *_: done.set())
    sub = session.declare_subscriber(f"{prefix}/ping", make_callback(session))
    token = session.liveliness().declare_token(ready_key)
    try:
        while not done.wait(0.2):
            pass
    finally:
        token.undeclare()
        sub.undeclare()
        session.close()


def _pong(endpoint: str, prefix: str, realtime_priority: int | None = None, mode: str = "client") -> int:
    """The echo side (a child process): answer every ping at once with its stamps."""
    def make_callback(session):
        pub = _publisher(session, f"{prefix}/pong")

        def on_ping(sample):
            t_recv = time.time_ns()
            payload = sample.payload.to_bytes()
            t_send, _, _ = _STAMP.unpack_from(payload)
            pub.put(_STAMP.pack(t_send, t_recv, time.time_ns()) + payload[_STAMP.size:])
        return on_ping

    _serve_ping(endpoint, prefix, f"{prefix}/ready/pong", realtime_priority, mode, make_callback)
    return 0


def _listen(endpoint: str, prefix: str, index: int, realtime_priority: int | None = None, mode: str = "client") -> int:
    """A passive subscriber of the ping (a child process): stamps each, prints the one-way
    latencies (us) as JSON on SIGTERM."""
    one_way: list[int] = []

    def make_callback(session):
        def on_ping(sample):
            t_recv = time.time_ns()
            one_way.append(t_recv - _STAMP.unpack_from(sample.payload.to_bytes())[0])
        return on_ping

    _serve_ping(endpoint, prefix, f"{prefix}/ready/listener{index}", realtime_priority, mode, make_callback)
    print(json.dumps([t / 1e3 for t in one_way]), flush=True)
    return 0


def _stats(us: np.ndarray) -> dict:
    if len(us) == 0:
        return {}
    return {"p50": float(np.percentile(us, 50)), "p90": float(np.percentile(us, 90)),
            "p99": float(np.percentile(us, 99)), "max": float(us.max()), "mean": float(us.mean())}


def measure_floor(samples: int = 1000, rate_hz: float = 1000.0, payload_bytes: int = 512,
                  router: str | None = None, warmup: int = 50, timeout_s: float = 1.0,
                  realtime_priority: int | None = None, mode: str = "client",
                  runtime: str | None = BARE_RUNTIME, subscribers: int = 1) -> dict:
    """Ping-pong ``samples`` times between two processes that meet at a router (started here
    unless ``router`` is given): ``mode="client"``, every sample through the router (the
    launcher's ``--zenoh-mode client``); ``"peer"``, directly between the two (``--zenoh-mode peer``).

    Returns one-way latencies in us (both directions pooled, and each), the round trip, and the
    count of pings that got no answer within ``timeout_s``. ``realtime_priority`` runs the ping
    (this process, for the call's duration) and pong processes under SCHED_FIFO, as the 1 kHz
    services can be run; the router stays at normal priority. ``runtime`` is the processes'
    ``ZENOH_RUNTIME``: ``"()"``, Zenoh's defaults (bare Zenoh), unless given; ``None``, ddteleop's
    (``zenoh_config.RUNTIME_DEFAULT``, or the environment's). This process reads it at its first
    Zenoh session only, so call it with one value per process. ``subscribers > 1`` adds that many
    minus one listeners of the ping (module docstring): ``fanout`` in the result.
    """
    if subscribers < 1:
        raise ValueError(f"subscribers must be >= 1, got {subscribers!r}")
    env = dict(os.environ)
    if runtime is not None:
        env["ZENOH_RUNTIME"] = runtime
    else:
        env.setdefault("ZENOH_RUNTIME", RUNTIME_DEFAULT)
    children = []
    listeners = []
    session = None
    old_policy = None
    if realtime_priority:
        old_policy = (os.sched_getscheduler(0), os.sched_getparam(0))
        realtime = set_realtime(realtime_priority)
    else:
        realtime = False
    try:
        if router is None:
            port = free_port()
            router = f"tcp/127.0.0.1:{port}"
            proc = subprocess.Popen([sys.executable, "-m", "ddteleop.cli", "router", "--listen", router],
                                    cwd=ROOT, stdout=subprocess.DEVNULL, env=env)
            children.append(proc)
            wait_port(port, proc, 10.0)
        prefix = f"bench/floor{os.getpid()}"
        children.append(subprocess.Popen([sys.executable, str(Path(__file__).resolve()), "--pong", router,
                                          "--prefix", prefix, "--realtime-priority", str(realtime_priority or 0),
                                          "--mode", mode], cwd=ROOT, env=env))
        for i in range(subscribers - 1):
            listeners.append(subprocess.Popen([sys.executable, str(Path(__file__).resolve()), "--listen", router,
                                               "--prefix", prefix, "--index", str(i), "--realtime-priority",
                                               str(realtime_priority or 0), "--mode", mode],
                                              cwd=ROOT, env=env, stdout=subprocess.PIPE, text=True))
        children.extend(listeners)
        saved = os.environ.get("ZENOH_RUNTIME")
        os.environ["ZENOH_RUNTIME"] = env["ZENOH_RUNTIME"]  # read by this process's first session only
        try:
            session = zenoh.open(zenoh_config(mode=mode, connect=[router]))
        finally:
            if saved is None:
                del os.environ["ZENOH_RUNTIME"]
            else:
                os.environ["ZENOH_RUNTIME"] = saved
        # the pong and every listener declare a token under {prefix}/ready/
        wanted = {"pong"} | {f"listener{i}" for i in range(subscribers - 1)}
        up: set = set()
        live = session.liveliness().declare_subscriber(
            f"{prefix}/ready/*", lambda s: up.add(str(s.key_expr).rsplit("/", 1)[-1]), history=True)
        deadline = time.monotonic() + 15.0
        while not wanted <= up and time.monotonic() < deadline:
            time.sleep(0.01)
        live.undeclare()
        if not wanted <= up:
            raise TimeoutError(f"did not come up: {', '.join(sorted(wanted - up))}")
        if mode == "peer":  # the direct links, not the router's path, are what a peer's floor is
            deadline = time.monotonic() + 10.0
            while len(list(session.info.peers_zid())) < subscribers and time.monotonic() < deadline:
                time.sleep(0.01)

        answer = threading.Event()
        got: list = []

        def on_pong(sample):
            t = time.time_ns()
            got.append((_STAMP.unpack_from(sample.payload.to_bytes()), t))
            answer.set()

        sub = session.declare_subscriber(f"{prefix}/pong", on_pong)
        pub = _publisher(session, f"{prefix}/ping")
        pad = bytes(max(0, payload_bytes - _STAMP.size))
        period = 1.0 / rate_hz
        rows, lost = [], 0
        next_t = time.perf_counter()
        for i in range(warmup + samples):
            answer.clear()
            got.clear()
            pub.put(_STAMP.pack(time.time_ns(), 0, 0) + pad)
            if not answer.wait(timeout_s):
                lost += i >= warmup
                continue
            (t_send, t_pong_recv, t_pong_send), t_back = got[0]
            if i >= warmup:
                rows.append((t_pong_recv - t_send, t_back - t_pong_send, t_back - t_send))
            next_t += period
            pause = next_t - time.perf_counter()
            if pause > 0:
                time.sleep(pause)
            else:
                next_t = time.perf_counter()
        sub.undeclare()
        pub.undeclare()
        for proc in listeners:
            proc.send_signal(signal.SIGTERM)
        heard = []
        for proc in listeners:
            out, _ = proc.communicate(timeout=10)
            heard.append(np.array(json.loads(out.strip().splitlines()[-1]), dtype=float)[warmup:])
    finally:
        if old_policy is not None and realtime:
            os.sched_setscheduler(0, *old_policy)
        if session is not None:
            session.close()
        stop_processes(reversed(children), signal.SIGTERM, 5.0)
    a = np.array(rows, dtype=float).reshape(-1, 3) / 1e3
    fanout = None
    if subscribers > 1:
        each = [a[:, 0]] + heard
        fanout = {"subscribers": subscribers, "ping_one_way_us": _stats(np.concatenate(each)),
                  "each_p50_us": [float(np.percentile(x, 50)) for x in each if len(x)]}
    return {
        "samples": len(rows), "lost": lost, "payload_bytes": payload_bytes, "rate_hz": rate_hz,
        "qos": "express, REAL_TIME, BLOCK", "mode": mode,
        "path": "through a loopback router (separate process)" if mode == "client" else "peer to peer on loopback",
        "zenoh_runtime": env["ZENOH_RUNTIME"],
        "realtime_priority": realtime_priority if realtime else None,
        "subscribers": subscribers, "fanout": fanout,
        "one_way_us": _stats(np.concatenate([a[:, 0], a[:, 1]])),
        "ping_to_pong_us": _stats(a[:, 0]), "pong_to_ping_us": _stats(a[:, 1]), "round_trip_us": _stats(a[:, 2]),
    }


def main(argv=None) -> int:
    p = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    p.add_argument("--samples", type=int, default=1000)
    p.add_argument("--rate-hz", type=float, default=1000.0)
    p.add_argument("--payload-bytes", type=int, default=512)
    p.add_argument("--router", metavar="ENDPOINT", help="use this router instead of starting one")
    p.add_argument("--realtime-priority", type=int, default=0, metavar="N",
                   help="run ping and pong under SCHED_FIFO priority N (0: normal)")
    p.add_argument("--json", metavar="FILE", help="also write the result here")
    p.add_argument("--mode", choices=("client", "peer"), default="client",
                   help="client: through the router; peer: directly between the two processes")
    p.add_argument("--zenoh-runtime", default=BARE_RUNTIME, metavar="RON",
                   help="ZENOH_RUNTIME of both processes (default '()': Zenoh's own; 'ddteleop': ours)")
    p.add_argument("--subscribers", type=int, default=1, metavar="N",
                   help="subscribers of the ping, each its own process (the pong and N - 1 listeners)")
    p.add_argument("--pong", metavar="ENDPOINT", help=argparse.SUPPRESS)
    p.add_argument("--listen", metavar="ENDPOINT", help=argparse.SUPPRESS)
    p.add_argument("--index", type=int, default=0, help=argparse.SUPPRESS)
    p.add_argument("--prefix", help=argparse.SUPPRESS)
    args = p.parse_args(argv)
    if args.pong:
        return _pong(args.pong, args.prefix, args.realtime_priority or None, args.mode)
    if args.listen:
        return _listen(args.listen, args.prefix, args.index, args.realtime_priority or None, args.mode)
    if args.subscribers < 1:
        p.error(f"--subscribers must be >= 1, got {args.subscribers}")
    result = measure_floor(args.samples, args.rate_hz, args.payload_bytes, args.router,
                           realtime_priority=args.realtime_priority or None, mode=args.mode,
                           runtime=None if args.zenoh_runtime == "ddteleop" else args.zenoh_runtime,
                           subscribers=args.subscribers)
    ow, rt = result["one_way_us"], result["round_trip_us"]
    prio = f", SCHED_FIFO {args.realtime_priority}" if result["realtime_priority"] else ""
    print(f"zenoh floor{prio}, {result['samples']} ping-pongs of {args.payload_bytes} B {result['path']}, "
          f"ZENOH_RUNTIME={result['zenoh_runtime']} "
          f"({result['lost']} lost): one-way p50 {ow['p50']:.0f} us, p99 {ow['p99']:.0f} us, max {ow['max']:.0f} us; "
          f"round trip p50 {rt['p50']:.0f} us, p99 {rt['p99']:.0f} us")
    if result["fanout"]:
        f = result["fanout"]
        print(f"fan-out to {f['subscribers']} subscribers: ping one-way p50 {f['ping_one_way_us']['p50']:.0f} us "
              f"(each {', '.join(f'{x:.0f}' for x in f['each_p50_us'])}), p99 {f['ping_one_way_us']['p99']:.0f} us; "
              f"the pong alone, ping one-way p50 {result['ping_to_pong_us']['p50']:.0f} us")
    if args.json:
        path = Path(args.json)
        path.parent.mkdir(parents=True, exist_ok=True)
        path.write_text(json.dumps(result, indent=2) + "\n")
        print(f"wrote {path}")
    return 0


if __name__ == "__main__":
    sys.exit(main())
