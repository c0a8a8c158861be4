"""A stranger floods a running trial with valid ``master/command`` samples: the slave against a trial without it.

    .venv/bin/python bench/flood.py --json runs/flood.json [--duration 12] [--flood-at 3] [--flood-s 5]
                                    [--rate-hz 10000] [--delay-ms 100] [--condition Tk]

Runs ``--rounds`` pairs of trials through the launcher (``ddteleop launch``: router, master, slave, assist, operator,
recorder as processes on loopback), first one without the flood (the baseline), then the same
trial with it: ``--flood-at`` s after every service is present, a stranger (its own Zenoh session,
a client of the trial's router, publisher name ``stranger``) publishes valid ``master/command``
samples 10 cm off the start at ``--rate-hz`` for ``--flood-s`` s, from a child process (its own
GIL: the memory sampler here keeps its pace).

Figures (printed, and written to ``--json``), each for both trials and as flood minus baseline:

- ``slave_late_share``: share of the slave's physics ticks more than 1 ms after their deadline (its
  bus's timer counter over the whole trial; target: the flooded one within 0.001 of the baseline);
- ``slave_rss_growth_MB``: the slave's VmRSS (``/proc``, every 50 ms), its maximum over the flood's
  window (its start to 1 s after its end) minus its value at the start; the baseline over the same
  window of its own trial (target: < 50 MB); the recorder's too;
- the slave's bus: ``second_publisher`` drops (the flood, refused before the command link), the
  commands it handed to the node against the master's sent, its inbox and command line's peaks and
  bounds; the recorder's inbox and drops; the accounting's ``unexplained``; exit codes;
- the flood: samples put and the rate achieved.

Exit status 0 if both trials ran, whatever the figures; ``--strict`` makes a missed target status 1.
"""

from __future__ import annotations

import argparse
import json
import os
import signal
import subprocess
import sys
import threading
import time
from pathlib import Path

ROOT = Path(__file__).resolve().parents[1]
if str(ROOT) not in sys.path:
    sys.path.insert(0, str(ROOT))

from ddteleop.ports import free_port, wait_port  # noqa: E402

STRANGER = "stranger"
LATE_SHARE_TARGET = 0.001  # the flooded trial's slave late share minus the baseline's
RSS_GROWTH_TARGET_MB = 50.0
WATCHED = ("slave", "recorder")


# ---------------------------------------------------------------------- the stranger (a child process)
def flood_payloads(n: int, offset_m=(0.1, 0.1)) -> list[bytes]:
    """``n`` valid ``master/command`` samples of publisher ``stranger``, ``offset_m`` from the origin."""
    from services.common import wire

    fields = {**wire.example("master/command"), "position_m": list(offset_m), "velocity_m_s": [0.0, 0.0]}
    t_ns = time.time_ns()
    return [wire.encode("master/command", {"publisher": STRANGER, "seq": seq, "t_ns": t_ns}, fields)
            for seq in range(n)]


def flood(endpoint: str, session: str, payloads: list[bytes], rate_hz: float, go=None) -> dict:
    """Publish ``payloads`` on ``master/command`` at ``rate_hz`` on average from a Zenoh session of
    its own, once a subscriber matches and ``go()`` (if given) has returned. Returns ``{"sent",
    "seconds", "rate_hz", "start_wall_s", "end_wall_s"}``."""
    import zenoh

    from services.common import wire
    from services.common.zenoh_config import zenoh_config

    n = len(payloads)
    session_z = zenoh.open(zenoh_config(mode="client", connect=[endpoint]))
    try:
        pub = session_z.declare_publisher(wire.key(session, "master/command"),
                                          congestion_control=zenoh.CongestionControl.BLOCK)
        # a client drops a put for which it knows no subscriber yet: the flood starts when the slave's is known
        deadline = time.monotonic() + 30
        while not pub.matching_status.matching and time.monotonic() < deadline:
            time.sleep(0.01)
        if go is not None:
            go()
        start_wall = time.time()
        per_ms = rate_hz / 1000.0
        t0 = time.monotonic()
        sent = 0
        k = 0
        while sent < n:
            k += 1
            due = min(n, int(k * per_ms))  # a late millisecond is caught up, not skipped
            while sent < due:
                pub.put(payloads[sent])
                sent += 1
            time.sleep(max(0.0, t0 + k / 1000.0 - time.monotonic()))
        elapsed = time.monotonic() - t0
        end_wall = time.time()
        pub.undeclare()
    finally:
        session_z.close()
    return {"sent": sent, "seconds": round(elapsed, 3), "rate_hz": round(sent / elapsed, 1),
            "start_wall_s": start_wall, "end_wall_s": end_wall}


def _stranger_main(args) -> int:
    def go():
        print("ready", flush=True)
        sys.stdin.readline()  # the parent's "go"

    out = flood(args.stranger, args.session, flood_payloads(int(args.rate_hz * args.flood_s)), args.rate_hz, go=go)
    print(json.dumps(out), flush=True)
    return 0


# ---------------------------------------------------------------------- memory of the services
def _rss_kb(pid: int) -> int | None:
    try:
        for line in Path(f"/proc/{pid}/status").read_text().splitlines():
            if line.startswith("VmRSS:"):
                return int(line.split()[1])
    except OSError:
        return None
    return None


class RssSampler:
    """VmRSS of some processes every ``period_s``: ``samples[name] = [(wall clock s, kB), ...]``."""

    def __init__(self, pids: dict[str, int], period_s: float = 0.05):
        self.pids, self.period_s = pids, period_s
        self.samples: dict[str, list] = {name: [] for name in pids}
        self._stop = threading.Event()
        self._thread = threading.Thread(target=self._run, daemon=True)
        self._thread.start()

    def _run(self) -> None:
        while not self._stop.is_set():
            now = time.time()
            for name, pid in self.pids.items():
                kb = _rss_kb(pid)
                if kb is not None:
                    self.samples[name].append((now, kb))
            self._stop.wait(self.period_s)

    def stop(self) -> None:
        self._stop.set()
        self._thread.join()

    def growth_mb(self, name: str, t0: float, t1: float) -> dict:
        """The maximum over [t0, t1] minus the last sample at or before t0, MB."""
        s = self.samples[name]
        before = [kb for t, kb in s if t <= t0]
        window = [kb for t, kb in s if t0 <= t <= t1]
        if not before or not window:
            return {"at_start_MB": None, "max_MB": None, "growth_MB": None}
        return {"at_start_MB": round(before[-1] / 1024, 1), "max_MB": round(max(window) / 1024, 1),
                "growth_MB": round((max(window) - before[-1]) / 1024, 2)}


# ---------------------------------------------------------------------- one trial
def trial(out: Path, *, flooded: bool, duration_s: float, flood_at_s: float, flood_s: float, rate_hz: float,
          delay_ms: float, condition: str, realtime_priority: int, recorder: bool = True) -> dict:
    port = free_port()
    endpoint = f"tcp/127.0.0.1:{port}"
    session = f"flood{os.getpid()}x{'f' if flooded else 'b'}"
    out.mkdir(parents=True, exist_ok=True)
    procs: list[subprocess.Popen] = []
    err = open(out / "launch.err", "w")
    stranger = None
    try:
        launcher = subprocess.Popen(
            [sys.executable, "-m", "ddteleop.cli", "launch", "--out", str(out), "--router", endpoint,
             "--session", session, "--condition", condition, "--duration", str(duration_s),
             "--delay-ms", str(delay_ms), "--presence-timeout", "180", "--realtime-priority", str(realtime_priority),
             *([] if recorder else ["--no-recorder"])],
            cwd=ROOT, stdout=open(out / "launch.out", "w"), stderr=err)
        procs.append(launcher)
        wait_port(port, launcher, 60.0, what="the launcher's router")
        if flooded:  # encodes its samples and subscribes meanwhile; floods on "go"
            stranger = subprocess.Popen(
                [sys.executable, str(Path(__file__).resolve()), "--stranger", endpoint, "--session", session,
                 "--rate-hz", str(rate_hz), "--flood-s", str(flood_s)],
                cwd=ROOT, stdin=subprocess.PIPE, stdout=subprocess.PIPE, text=True)
            procs.append(stranger)
        deadline = time.monotonic() + 240
        while "present after" not in (out / "launch.err").read_text():
            if launcher.poll() is not None or time.monotonic() > deadline:
                raise RuntimeError(f"the trial did not start:\n{(out / 'launch.err').read_text()}")
            time.sleep(0.05)
        pids = {n: int((out / "logs" / f"{n}.pid").read_text()) for n in WATCHED if recorder or n != "recorder"}
        sampler = RssSampler(pids)
        t_present = time.time()
        if stranger is not None and stranger.stdout.readline().strip() != "ready":
            raise RuntimeError("the stranger did not get ready")
        time.sleep(max(0.0, t_present + flood_at_s - time.time()))
        window = (time.time(), time.time() + flood_s + 1.0)  # the baseline's: the same time after presence
        put = None
        if stranger is not None:
            text, _ = stranger.communicate("go\n", timeout=120)
            put = json.loads(text.strip().splitlines()[-1]) if stranger.returncode == 0 and text.strip() else None
            if put is not None:
                window = (put["start_wall_s"], put["end_wall_s"] + 1.0)
                put["started_after_presence_s"] = round(put["start_wall_s"] - t_present, 3)
        time.sleep(max(0.0, window[1] - time.time()))
        code = launcher.wait(timeout=duration_s + 300)
        sampler.stop()
    finally:
        for p in reversed(procs):
            if p.poll() is None:
                p.send_signal(signal.SIGINT)
                try:
                    p.wait(timeout=10)
                except subprocess.TimeoutExpired:
                    p.kill()
                    p.wait()
        err.close()
    m = json.loads((out / "metrics.json").read_text())
    services = m["services"]
    slave, rec = services["slave"], services.get("recorder", {})
    physics = slave["bus"]["timers"]["slave.physics"]
    sbus, rbus = slave["bus"], rec.get("bus", {})
    return {
        "flooded": flooded, "launch_exit_code": code, "failure": m.get("failure"),
        "flood_put": put,
        "slave_late_share": physics["late_over_1ms"] / physics["ticks"] if physics["ticks"] else None,
        "slave_ticks": physics["ticks"], "slave_max_late_ms": physics["max_late_ns"] / 1e6,
        "master_late_share": m["loop"].get("late_share"),
        "rss": {name: sampler.growth_mb(name, *window) for name in sampler.pids},
        "slave": {
            "second_publisher": sbus["dropped"].get("master/command", {}).get("second_publisher", 0),
            "dropped": sbus["dropped"],
            "publishers": sbus["publishers"].get("master/command"),
            "commands_received": slave["node"]["commands_received"],
            "hold_events": slave["node"]["stale_events"],  # the watchdog on silence held the arm
            "delivered_late_over_1ms": sbus["delivered_late_ns"]["over_1ms"],  # command link releases
            "master_sent": services["master"]["bus"]["sent"]["master/command"],
            "inbox": sbus.get("inbox"), "command_line": sbus.get("link_bound", {}).get("command"),
            "stop_cause": slave.get("stop_cause"),
        },
        "recorder": {"inbox": rbus.get("inbox"), "dropped": rbus.get("dropped"),
                     "drain_end": rec.get("node", {}).get("drain_end"),
                     "stranger_recorded": rec.get("node", {}).get("streams", {}).get("master/command", {})
                     .get(STRANGER, {}).get("received", 0)},
        "accounting_unexplained": m.get("accounting", {}).get("unexplained"),
    }


def pair(out: Path, kw: dict) -> dict:
    """A baseline trial, then the flooded one, and the flood's figures against it."""
    base = trial(out / "baseline", flooded=False, **kw)
    hit = trial(out / "flood", flooded=True, **kw)
    late = None if None in (base["slave_late_share"], hit["slave_late_share"]) else \
        hit["slave_late_share"] - base["slave_late_share"]
    growth = hit["rss"]["slave"]["growth_MB"]
    return {
        "config": {**kw, "load_before": os.getloadavg()},
        "baseline": base, "flood": hit,
        "slave_late_share_difference": late,
        "slave_rss_growth_MB": growth,
        "slave_rss_growth_difference_MB": None if growth is None or base["rss"]["slave"]["growth_MB"] is None
        else round(growth - base["rss"]["slave"]["growth_MB"], 2),
        "targets_met": {"late_share_within_0.001": late is not None and late <= LATE_SHARE_TARGET,
                        "rss_growth_below_50MB": growth is not None and growth < RSS_GROWTH_TARGET_MB,
                        "flood_never_drove_the_slave": hit["slave"]["commands_received"] <= hit["slave"]["master_sent"]
                        and hit["slave"]["second_publisher"] > 0},
    }


def run(args) -> dict:
    """``--rounds`` pairs (the host's own noise moves a late share by more than the target: each
    pair is reported, and the median of the differences)."""
    out = Path(args.out or f"runs/flood-{time.strftime('%Y%m%d-%H%M%S')}")
    kw = dict(duration_s=args.duration, flood_at_s=args.flood_at, flood_s=args.flood_s, rate_hz=args.rate_hz,
              delay_ms=args.delay_ms, condition=args.condition, realtime_priority=args.realtime_priority,
              recorder=not args.no_recorder)
    rounds = [pair(out / f"round{i}", kw) for i in range(args.rounds)]
    lates = sorted(r["slave_late_share_difference"] for r in rounds if r["slave_late_share_difference"] is not None)
    growths = sorted(r["slave_rss_growth_MB"] for r in rounds if r["slave_rss_growth_MB"] is not None)
    median_late = lates[len(lates) // 2] if lates else None
    return {"rounds": rounds, "slave_late_share_difference_median": median_late,
            "slave_rss_growth_MB_max": growths[-1] if growths else None,
            "targets_met": {"late_share_within_0.001 (median)": median_late is not None and median_late <= LATE_SHARE_TARGET,
                            "rss_growth_below_50MB (every round)": bool(growths) and growths[-1] < RSS_GROWTH_TARGET_MB,
                            "flood_never_drove_the_slave (every round)":
                            all(r["targets_met"]["flood_never_drove_the_slave"] for r in rounds)}}


def report(runs: dict) -> str:
    lines = []
    for i, r in enumerate(runs["rounds"]):
        lines.append(f"round {i}:")
        lines += ["  " + line for line in report_pair(r).splitlines()]
    lines.append(f"median late share difference {runs['slave_late_share_difference_median']:+.5f}, "
                 f"max slave RSS growth {runs['slave_rss_growth_MB_max']} MB; targets: "
                 + ", ".join(f"{k} {'yes' if v else 'NO'}" for k, v in runs["targets_met"].items()))
    return "\n".join(lines)


def report_pair(r: dict) -> str:
    b, f = r["baseline"], r["flood"]
    put = f["flood_put"] or {}
    lines = [
        f"flood: {put.get('sent')} valid master/command samples from {STRANGER!r} in {put.get('seconds')} s "
        f"({put.get('rate_hz')} /s), from {put.get('started_after_presence_s')} s after presence; "
        f"{r['config']['condition']}, {r['config']['delay_ms']:g} ms links, {r['config']['duration_s']:g} s trials",
        f"slave late share (physics ticks > 1 ms late): baseline {b['slave_late_share']:.5f}, flood "
        f"{f['slave_late_share']:.5f}, difference {r['slave_late_share_difference']:+.5f} (target <= {LATE_SHARE_TARGET})",
        f"slave RSS growth over the flood's window: baseline {b['rss']['slave']['growth_MB']} MB, flood "
        f"{f['rss']['slave']['growth_MB']} MB (at start {f['rss']['slave']['at_start_MB']} MB; target < {RSS_GROWTH_TARGET_MB:g} MB); "
        f"recorder: baseline {b['rss'].get('recorder', {}).get('growth_MB')} MB, flood {f['rss'].get('recorder', {}).get('growth_MB')} MB",
        f"slave: {f['slave']['second_publisher']} second_publisher drops; {f['slave']['commands_received']} commands to the node "
        f"of the master's {f['slave']['master_sent']}; inbox peak {f['slave']['inbox']['peak']} of {f['slave']['inbox']['max_per_stream']} per stream; "
        f"command line peak {f['slave']['command_line']['peak']} of {f['slave']['command_line']['capacity']}; "
        f"publishers heard {f['slave']['publishers']}; holds {b['slave']['hold_events']} / {f['slave']['hold_events']}, "
        f"command releases > 1 ms late {b['slave']['delivered_late_over_1ms']} / {f['slave']['delivered_late_over_1ms']} "
        f"(baseline / flood)",
        f"recorder: inbox peak {(f['recorder']['inbox'] or {}).get('peak', {}).get('master/command')} master/command of "
        f"{(f['recorder']['inbox'] or {}).get('max_per_stream')}, dropped "
        f"{f['recorder']['dropped']}, {f['recorder']['stranger_recorded']} of the stranger's samples recorded, drain "
        f"{f['recorder']['drain_end']} (baseline {b['recorder']['drain_end']}); accounting unexplained: baseline "
        f"{b['accounting_unexplained']}, flood {f['accounting_unexplained']}",
        f"master late share: baseline {b['master_late_share']}, flood {f['master_late_share']}; exit codes "
        f"{b['launch_exit_code']} / {f['launch_exit_code']}; failures {b['failure']} / {f['failure']}",
        "targets: " + ", ".join(f"{k} {'yes' if v else 'NO'}" for k, v in r["targets_met"].items()),
    ]
    return "\n".join(lines)


def main(argv=None) -> int:
    p = argparse.ArgumentParser(description=__doc__.split("\n")[0])
    p.add_argument("--duration", type=float, default=12.0, help="trial length, s")
    p.add_argument("--flood-at", type=float, default=3.0, help="the flood starts this long after presence, s")
    p.add_argument("--flood-s", type=float, default=5.0, help="the flood's length, s")
    p.add_argument("--rate-hz", type=float, default=10000.0, help="the flood's rate")
    p.add_argument("--delay-ms", type=float, default=100.0, help="one-way delay of every link, ms")
    p.add_argument("--condition", default="Tk", choices=("nP", "Tk", "In", "Ha", "Na"))
    p.add_argument("--realtime-priority", type=int, default=10, metavar="N", help="the services' (0: normal priority)")
    p.add_argument("--rounds", type=int, default=3, help="baseline and flood pairs")
    p.add_argument("--no-recorder", action="store_true", help="trials without the recorder (what the slave's own share of the flood costs)")
    p.add_argument("--out", help="results directory (default runs/flood-<time>)")
    p.add_argument("--json", help="write the figures here")
    p.add_argument("--strict", action="store_true", help="exit 1 if a target is missed")
    p.add_argument("--stranger", metavar="ENDPOINT", help=argparse.SUPPRESS)  # the child: flood and print
    p.add_argument("--session", help=argparse.SUPPRESS)
    args = p.parse_args(argv)
    if args.stranger:
        return _stranger_main(args)
    r = run(args)
    print(report(r))
    if args.json:
        Path(args.json).parent.mkdir(parents=True, exist_ok=True)
        Path(args.json).write_text(json.dumps(r, indent=2, default=str) + "\n")
    return 1 if args.strict and not all(r["targets_met"].values()) else 0


if __name__ == "__main__":
    sys.exit(main())
