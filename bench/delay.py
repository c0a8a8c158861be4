"""Injected delay accuracy over real Zenoh processes, 0-500 ms, beside the host's own noise.

    .venv/bin/python bench/delay.py [--duration 5] [--delays-ms 0,50,100,200,500] [--realtime-priority 10] [--json F]

A publisher process sends ``master/command`` at 1 kHz (as the master does, at the given real-time
priority) through a router of its own on loopback; this process subscribes to it through one link
per requested delay (a ``ZenohBus`` link, as the slave's ``command`` link) at the same priority.
For every delivered sample it notes:

- ``added``: the delay the link added, callback time minus arrival stamp (``recv_ns``): the delay
  line's accuracy, what the target is about;
- ``end_to_end``: callback time minus send stamp (``t_ns``): the delay plus the transport's hop.

In the same run a ``HostNoiseProbe`` (``services/common/host_noise.py``) measures how late a plain
1 kHz sleeper wakes on this host, so a reader can tell a busy host from a regression.

Target (quiet host): the median of ``added`` within 0.5 ms of the request at every delay; a link
never delivers early (``end_to_end`` >= the request); nothing lost or reordered. Exit status 0 when
the run completed, whatever the figures; ``--strict`` makes a missed target status 1.
"""

from __future__ import annotations

import argparse
import json
import signal
import subprocess
import sys
import time
from pathlib import Path

import numpy as np

ROOT = Path(__file__).resolve().parents[1]
if str(ROOT) not in sys.path:
    sys.path.insert(0, str(ROOT))

from ddteleop.ports import free_port, wait_port  # noqa: E402
from services.common.host_noise import HostNoiseProbe, describe  # noqa: E402
from services.common.orphans import stop_processes  # noqa: E402

TARGET_MS = 0.5

PUBLISHER = """
import json, sys, time
from services.common import wire
from services.common.zenoh_bus import ZenohBus, wait_for_presence
from services.common.zenoh_config import zenoh_config
endpoint, session, duration, rt = sys.argv[1], sys.argv[2], float(sys.argv[3]), int(sys.argv[4])
bus = ZenohBus(session, zenoh_config=zenoh_config(mode="client", connect=[endpoint]), realtime_priority=rt or None)
try:
    pub = bus.publisher("master", "command")
    fields = wire.example("master/command")
    bus.timer(0.001, lambda now: pub.put(fields), name="tick")
    bus.declare_presence("master")
    wait_for_presence(bus, ["slave"], timeout_s=20)
    bus.run(until_ns=time.time_ns() + int(duration * 1e9))
    print(json.dumps({"sent": bus.counters()["sent"].get("master/command", 0), "realtime": bus.realtime}), flush=True)
finally:
    bus.close()
"""


def _stats(a) -> dict:
    a = np.asarray(a, dtype=float)
    if not a.size:
        return {"n": 0}
    return {"n": int(a.size), "p50": float(np.median(a)), "p99": float(np.percentile(a, 99)),
            "min": float(a.min()), "max": float(a.max())}


def measure(delays_ms, duration_s: float, realtime_priority: int) -> dict:
    from services.common.bus import LinkConfig
    from services.common.zenoh_bus import ZenohBus
    from services.common.zenoh_config import zenoh_config

    port = free_port()
    endpoint = f"tcp/127.0.0.1:{port}"
    session = f"delaybench{int(time.time())}"
    router = subprocess.Popen([sys.executable, "-m", "ddteleop.cli", "router", "--listen", endpoint], cwd=ROOT,
                              stdout=subprocess.DEVNULL, stderr=subprocess.PIPE)
    pub = None
    bus = None
    try:
        wait_port(port, router)
        links = {f"d{d:g}": LinkConfig(delay_ms=float(d)) for d in delays_ms}
        bus = ZenohBus(session, links, zenoh_config=zenoh_config(mode="client", connect=[endpoint]),
                       realtime_priority=realtime_priority or None)
        rows = {name: [] for name in links}
        seqs = {name: [] for name in links}

        def record(s, name):
            now = bus.now_ns()
            rows[name].append((now - s.recv_ns, now - s.t_ns))
            seqs[name].append(s.seq)

        for name in links:
            bus.subscribe("master/command", lambda s, n=name: record(s, n), link=name)
        with HostNoiseProbe() as probe:
            pub = subprocess.Popen([sys.executable, "-c", PUBLISHER, endpoint, session, str(duration_s),
                                    str(realtime_priority)], cwd=ROOT, stdout=subprocess.PIPE, stderr=subprocess.PIPE,
                                   text=True)
            bus.declare_presence("slave")
            deadline = time.monotonic() + duration_s + 30.0
            while pub.poll() is None and time.monotonic() < deadline:
                bus.run(until_ns=time.time_ns() + 100_000_000)
            bus.run(until_ns=time.time_ns() + int((max(delays_ms) + 300.0) * 1e6))  # the longest line drains
            host = probe.stop()
        out, err = pub.communicate(timeout=10)
        if pub.returncode != 0:
            raise RuntimeError(f"publisher failed: {err.strip()[-500:]}")
        published = json.loads(out)
        counters = bus.counters()
        result = {"duration_s": duration_s, "sent": published["sent"], "realtime": published["realtime"] and bus.realtime,
                  "host": host, "links": []}
        for d, name in zip(delays_ms, links):
            a = np.asarray(rows[name], dtype=float).reshape(-1, 2) / 1e6
            added, end_to_end = _stats(a[:, 0] + float(d)), _stats(a[:, 1])
            s = seqs[name]
            result["links"].append({
                "delay_ms": float(d), "added_ms": added, "end_to_end_ms": end_to_end,
                "median_error_ms": added["p50"] - float(d) if added["n"] else None,
                "early": int(np.count_nonzero(a[:, 1] < float(d))) if a.size else 0,
                "in_order": s == sorted(set(s)), "delivered": len(s), "link_dropped": counters["link_dropped"][name],
            })
        return result
    finally:
        if bus is not None:
            bus.close()
        stop_processes([p for p in (pub, router) if p is not None], signal.SIGTERM, 5.0)


def report(r: dict) -> tuple[str, bool]:
    lines = [f"delay accuracy over Zenoh, {r['sent']} commands at 1 kHz over {r['duration_s']:g} s "
             f"(real-time priority: {r['realtime']})"] + describe(r["host"])
    lines.append(f"{'request ms':>10} {'added p50':>10} {'error':>8} {'added p99':>10} {'e2e p50':>9} {'e2e p99':>9} "
                 f"{'e2e min':>9} {'early':>5} {'lost':>5} {'order':>5} {'target':>6}")
    ok = True
    for link in r["links"]:
        a, e = link["added_ms"], link["end_to_end_ms"]
        lost = r["sent"] - link["delivered"]
        if not a["n"]:
            ok = False
            lines.append(f"{link['delay_ms']:>10g}  nothing delivered ({r['sent']} sent)")
            continue
        met = (link["median_error_ms"] is not None and abs(link["median_error_ms"]) <= TARGET_MS
               and link["early"] == 0 and lost == 0 and link["in_order"])
        ok &= met
        lines.append(f"{link['delay_ms']:>10g} {a['p50']:>10.3f} {link['median_error_ms']:>+8.3f} {a['p99']:>10.3f} "
                     f"{e['p50']:>9.3f} {e['p99']:>9.3f} {e['min']:>9.3f} {link['early']:>5d} {lost:>5d} "
                     f"{'yes' if link['in_order'] else 'NO':>5} {'met' if met else 'MISSED':>6}")
    lines.append(f"target: added delay's median within {TARGET_MS} ms of the request (quiet host), never early, "
                 f"nothing lost, order kept: {'met' if ok else 'MISSED'}")
    return "\n".join(lines), ok


def main(argv=None) -> int:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--duration", type=float, default=5.0, help="seconds of 1 kHz commands")
    ap.add_argument("--delays-ms", default="0,50,100,200,500", help="comma-separated requested delays")
    ap.add_argument("--realtime-priority", type=int, default=10, help="SCHED_FIFO priority of both ends (0: off)")
    ap.add_argument("--json", help="write the figures here")
    ap.add_argument("--strict", action="store_true", help="exit status 1 if a target is missed")
    a = ap.parse_args(argv)
    delays = [float(x) for x in a.delays_ms.split(",") if x.strip()]
    if not delays or min(delays) < 0:
        ap.error("--delays-ms: one or more delays >= 0")
    r = measure(delays, a.duration, a.realtime_priority)
    text, ok = report(r)
    print(text)
    if a.json:
        Path(a.json).write_text(json.dumps(r, indent=2) + "\n")
    return 1 if a.strict and not ok else 0


if __name__ == "__main__":
    sys.exit(main())
