"""What the secure router's denial count (``--audit-out``, services/common/zenoh_audit.py) costs it.

    .venv/bin/python bench/audit.py [--rounds 3] [--duration 10]

Each round runs a secure router twice, without and then with ``--audit-out``, under the same load:
a trial's traffic in client mode through the router (``master/state`` and ``master/command`` at
1 kHz from the master's certificate, ``slave/feedback`` at 240 Hz from the slave's,
``operator/hand_force`` at 1 kHz from the operator's) to two subscribers of everything (the
slave's and the recorder's certificates), and an operator-certificate client putting one denied
command every 10 ms. Prints the router's CPU (from
/proc) with the audit against without, as a ratio, the lines of log it read per second, and the
denials it counted against those sent.

    .venv/bin/python bench/audit.py --reader-pause 4 --duration 6

instead runs one audited router whose count stops reading its log for 4 s (a starved reader)
under the same load, and prints the longest gap between samples at the subscribers (the router
never waits for its log) and the denials counted (the lines that found the pipe full are lost).
"""

from __future__ import annotations

import argparse
import json
import os
import signal
import subprocess
import sys
import tempfile
import time
from pathlib import Path

ROOT = Path(__file__).resolve().parents[1]
for p in (ROOT, ROOT / "bench"):
    if str(p) not in sys.path:
        sys.path.insert(0, str(p))

import zenoh  # noqa: E402

from ddteleop.certs import make_certs  # noqa: E402
from ddteleop.ports import free_port, wait_port  # noqa: E402
from loop import _cpu_s  # noqa: E402
from services.common.zenoh_config import zenoh_config  # noqa: E402

STREAMS = (("master/state", 1000), ("master/command", 1000), ("slave/feedback", 240), ("operator/hand_force", 1000))


# the router of --reader-pause: its count's reader stops for a while, as on a host that starves it
PAUSED_ROUTER = """
import sys, time
import services.common.zenoh_audit as audit
from services.common.zenoh_bus import run_router
read = audit.Audit._read
audit.Audit._read = lambda self: (time.sleep(float(sys.argv[4])), read(self))
run_router([sys.argv[1]], secure=sys.argv[2], audit_out=sys.argv[3])
"""


def one(certs: Path, out: Path, duration_s: float, audit: bool, reader_pause_s: float = 0.0) -> dict:
    port = free_port()
    ep = f"tls/127.0.0.1:{port}"
    audit_out = out / f"audit-{port}.json"
    if reader_pause_s:
        argv = [sys.executable, "-c", PAUSED_ROUTER, ep, str(certs), str(audit_out), str(reader_pause_s)]
    else:
        argv = [sys.executable, "-m", "ddteleop.cli", "router", "--secure", str(certs), "--listen", ep]
        argv += ["--audit-out", str(audit_out)] if audit else []
    router = subprocess.Popen(argv, cwd=ROOT, stdout=subprocess.DEVNULL, stderr=subprocess.DEVNULL)
    sessions = []
    try:
        wait_port(port, router, 60.0)

        def join(identity):
            zs = zenoh.open(zenoh_config(mode="client", connect=[ep], secure=str(certs), identity=identity))
            sessions.append(zs)
            return zs

        got, arrivals = [0], []

        def on(sample):
            got[0] += 1
            arrivals.append(time.monotonic())

        subs = [join(i).declare_subscriber("ddteleop/bench/**", on) for i in ("slave", "recorder")]
        pubs = {"master": join("master"), "slave": join("slave"), "operator": join("operator")}
        handles = [(pubs[stream.split("/")[0]].declare_publisher(f"ddteleop/bench/{stream}"), 1.0 / hz)
                   for stream, hz in STREAMS]
        intruder = join("operator")
        time.sleep(1.0)
        payload = b"\x00" * 200
        cpu0, t0 = _cpu_s(router.pid), time.monotonic()
        due = [t0] * len(handles)
        denied_sent, next_denied = 0, t0
        while (now := time.monotonic()) < t0 + duration_s:
            for i, (pub, period) in enumerate(handles):
                if now >= due[i]:
                    pub.put(payload)
                    due[i] += period
            if now >= next_denied:
                intruder.put("ddteleop/bench/master/command", payload)
                denied_sent += 1
                next_denied += 0.01
            time.sleep(max(0.0, min(due + [next_denied]) - time.monotonic()))
        cpu = _cpu_s(router.pid) - cpu0
        wall = time.monotonic() - t0
        assert subs
    finally:
        for zs in sessions:
            zs.close()
        router.send_signal(signal.SIGINT)
        router.wait(timeout=30)
    gaps = [b - a for a, b in zip(arrivals, arrivals[1:])]
    result = {"router_cpu_share": cpu / wall, "received": got[0], "denied_sent": denied_sent,
              "max_gap_ms": 1e3 * max(gaps)}
    if audit:
        counts = json.loads(audit_out.read_text())
        result.update(lines_per_s=counts["lines"] / wall, denied_counted=counts["denied_total"])
    return result


def main(argv=None) -> int:
    ap = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter)
    ap.add_argument("--rounds", type=int, default=3)
    ap.add_argument("--duration", type=float, default=10.0)
    ap.add_argument("--reader-pause", type=float, default=0.0, metavar="S",
                    help="instead: one audited router whose count stops reading its log for S s; prints the "
                         "longest gap between samples at the subscribers and the denials counted")
    args = ap.parse_args(argv)
    with tempfile.TemporaryDirectory(prefix="ddteleop-audit-") as tmp:
        certs = Path(tmp) / "certs"
        make_certs(certs)
        if args.reader_pause:
            r = one(certs, Path(tmp), args.duration, audit=True, reader_pause_s=args.reader_pause)
            print(f"the count's reader stopped {args.reader_pause:g} s of {args.duration:g} s: longest gap between "
                  f"samples at the subscribers {r['max_gap_ms']:.1f} ms; denials counted {r['denied_counted']} of "
                  f"{r['denied_sent']} sent; load {os.getloadavg()[0]:.1f}")
            return 0
        print(f"{os.cpu_count()} CPUs, load {os.getloadavg()[0]:.1f}; {args.rounds} rounds of {args.duration:g} s")
        for r in range(args.rounds):
            plain = one(certs, Path(tmp), args.duration, audit=False)
            audited = one(certs, Path(tmp), args.duration, audit=True)
            print(f"round {r + 1}: router CPU {plain['router_cpu_share']:.3f} -> {audited['router_cpu_share']:.3f} "
                  f"of a core (x{audited['router_cpu_share'] / plain['router_cpu_share']:.2f}) with the audit; "
                  f"{audited['lines_per_s']:.0f} log lines/s read; denials counted {audited['denied_counted']} "
                  f"of {audited['denied_sent']} sent; load {os.getloadavg()[0]:.1f}")
    return 0


if __name__ == "__main__":
    sys.exit(main())
