"""``ddteleop launch``: one trial on this host, every service its own process over Zenoh.

Starts the router, then master, slave, assist, operator and recorder as child processes connected to
it, waits until each has declared its liveliness token, runs the trial through the ``Conductor``,
and stops everything: on the trial's end, on Ctrl-C, and when a child dies (the message names it).
No child outlives the launcher. Writes ``DIR/metrics.json`` and prints a short summary.
"""

from __future__ import annotations

import json
import logging
import math
import os
import signal
import subprocess
import sys
import threading
import time
from pathlib import Path

from services.common import signals
from services.common.config import ConfigError
from services.common.host_noise import HostNoiseProbe, allowance_ms, degradation
from services.common.liveness import ROUTER, failure_record
from services.common.orphans import die_with_parent, stop_processes
from services.common.process import END_ACK_MAX_S

from .accounting import accounting, failure as accounting_failure
from .config_args import config_from_args, forwarded_config_argv
from .ports import ChildDied, endpoint_host_port, wait_port

log = logging.getLogger("ddteleop.launch")

EXIT_GRACE_S = 2.0  # every service must be gone this long after the trial's stop ...
MAX_HOST_EXCUSE_S = 20.0  # ... plus what the host's own lateness excuses (allowance_ms), at most this
RECORDER_GRACE_S = 20.0  # the recorder also flushes and closes recording.rrd
TOKEN_CHECK_NS = 100_000_000  # after a token's loss, look for the process's exit this often ...
REAP_WAIT_NS = 2_000_000_000  # ... for this long, before blaming the token alone
ROUTER_AUDIT = "router-audit.json"  # in logs/: the secure router's denial counts (services/common/zenoh_audit.py)
SUMMARY_WAIT_S = 2.0  # a summary is written before the token goes; allow for a slow file system
# under --realtime-priority: the 1 kHz loops and the physics. The assist and the recorder stay at
# normal priority: with the assist real-time too, the flood bench's recorder was starved until
# Zenoh closed the master's link to it in 2 of 5 flooded trials (0 of 4 without; docs/safety.md)
REALTIME_SERVICES = ("master", "operator", "slave")
class Children:
    """The launcher's child processes; all of them are stopped by ``stop_all``."""

    def __init__(self, log_dir: Path):
        self.procs: dict[str, subprocess.Popen] = {}
        self.log_dir = log_dir
        self._logs = []
        self.exited_at: dict[str, float] = {}  # time.monotonic() when each child was seen gone
        self._watch = None
        self._done = threading.Event()

    def start(self, name: str, argv: list[str]) -> subprocess.Popen:
        out = open(self.log_dir / f"{name}.log", "wb")
        self._logs.append(out)
        env = dict(os.environ, PYTHONUNBUFFERED="1")
        # own process group: a terminal's Ctrl-C goes to the launcher alone, which stops the trial in
        # order (stop sample, summaries, recording closed) instead of every process racing to exit
        proc = subprocess.Popen(argv, stdout=out, stderr=subprocess.STDOUT, env=env, process_group=0,
                                preexec_fn=die_with_parent)
        self.procs[name] = proc
        (self.log_dir / f"{name}.pid").write_text(f"{proc.pid}\n")
        log.debug("started %s pid %d", name, proc.pid)
        return proc

    def watch(self) -> None:
        """Start noting exit times; call after the last ``start`` (preexec_fn and threads don't mix)."""
        if self._watch is None:
            self._watch = threading.Thread(target=self._watch_exits, name="children", daemon=True)
            self._watch.start()

    def _watch_exits(self) -> None:
        # exit times to 10 ms, whatever the main thread is doing (how "exits within 2 s" is measured)
        while not self._done.wait(0.01):
            for n, p in list(self.procs.items()):
                if n not in self.exited_at and p.poll() is not None:
                    self.exited_at[n] = time.monotonic()

    def dead(self) -> list[tuple[str, int]]:
        return [(n, p.returncode) for n, p in self.procs.items() if p.poll() is not None and p.returncode != 0]

    def tail(self, name: str, lines: int = 15) -> str:
        try:
            text = (self.log_dir / f"{name}.log").read_text(errors="replace").splitlines()
        except OSError:
            return ""
        return "\n".join(text[-lines:])

    def wait_exit(self, names, timeout_s: float) -> dict[str, float]:
        """Wait for ``names`` to exit by themselves; returns each one's exit delay in s."""
        t0 = time.monotonic()
        delays = {}
        pending = set(names)
        while pending and time.monotonic() - t0 < timeout_s:
            for n in list(pending):
                if self.procs[n].poll() is not None:
                    delays[n] = time.monotonic() - t0
                    pending.discard(n)
            time.sleep(0.01)
        return delays

    def kill(self, name: str) -> None:
        """SIGKILL ``name`` now (a hung child: SIGINT cannot reach a stopped process)."""
        proc = self.procs.get(name)
        if proc is not None and proc.poll() is None:
            log.warning("killing %s (pid %d): it hung", name, proc.pid)
            proc.kill()

    def stop_all(self) -> None:
        self._done.set()
        names = {proc.pid: name for name, proc in self.procs.items()}
        stop_processes(self.procs.values(), signal.SIGINT, 3.0, on_kill=lambda p: log.warning(
            "%s (pid %d) did not stop on SIGINT; killing it", names[p.pid], p.pid))
        for f in self._logs:
            f.close()


def _read_summaries(summaries: Path, services, wait_s: float = 0.0) -> dict:
    out = {}
    deadline = time.monotonic() + wait_s
    for name in services:
        path = summaries / f"{name}.json"
        while not path.exists() and time.monotonic() < deadline:
            time.sleep(0.02)
        try:
            out[name] = json.loads(path.read_text())
        except FileNotFoundError:
            out[name] = {"error": "no summary written"}
        except json.JSONDecodeError:
            out[name] = {"error": "unreadable summary"}
    return out


def conduct(config, out: Path, router: str, services, *, presence_timeout_s: float, abort=None,
            bus_factory=None, exited=None, kill=None, realtime_priority: int | None = None,
            zenoh_mode: str = "client", secure: str | None = None, router_pid: int | None = None) -> tuple[int, dict]:
    """Run one trial with services that are already starting (by the launcher or by compose).

    Waits for every service's liveliness token, runs the ``Conductor``, ends the trial, then waits
    until each service's token is gone (it has written its summary and closed) and, if ``exited()``
    is given (``{service: time.monotonic() of its process's exit}``, the launcher's), its process
    has exited. A token that vanishes during the trial ends it as a failure naming the service;
    ``abort()`` returning a message does the same (the launcher reports a dead child that way, with
    its exit code). A service whose heartbeat stops while its token stays is hung: the trial stops
    for it too (unless it was starved of CPU: ``liveness.RunQueueWait``), and ``kill(service)`` (the
    launcher's) ends its process at once. The router is watched by its answers to an admin-space
    probe (``router_pid``: its process, if ours); ``failure`` in the metrics is a
    ``liveness.failure_record``. SIGINT/SIGTERM during the trial stop it in order (the ``stop``
    sample goes out, the services exit by themselves) and give status 130. ``secure``: the secure profile's
    certificate directory; the conductor's session holds the ``conductor`` certificate.
    Returns ``(status, metrics)`` and writes ``out/metrics.json``.
    """
    import zenoh

    from services.common import wire
    from services.common.zenoh_bus import ZenohBus, present_services, wait_for_presence
    from services.common.zenoh_config import zenoh_config

    from .trial import Conductor, full_metrics, summary_text, write_metrics

    task = config.task()
    out.mkdir(parents=True, exist_ok=True)
    summaries = out / "logs"
    summaries.mkdir(exist_ok=True)
    conf = zenoh_config(mode=zenoh_mode, connect=[router], secure=secure, identity="conductor")
    bus = bus_factory() if bus_factory else ZenohBus(session=config.trial.session, zenoh_config=conf,
                                                     links=config.links, realtime_priority=realtime_priority)
    conductor = Conductor(config, task)
    conductor.expected = tuple(s for s in services if wire.heartbeat_stream(s))
    gone_at: dict[str, float] = {}  # time.monotonic() when each service's token was heard going
    gone = threading.Condition()
    token_sub = None
    interrupted = None
    others = [s for s in services if s != "recorder"]
    killed: list[str] = []
    try:
        conductor.attach(bus)

        def on_token(sample):
            # a Zenoh thread: stamp a token's loss when it is heard, whether or not the loop runs
            # (after the trial it does not; polling with liveliness queries instead misses the moment)
            service = str(sample.key_expr).rsplit("/", 1)[-1]
            with gone:
                if sample.kind == zenoh.SampleKind.DELETE:
                    gone_at.setdefault(service, time.monotonic())
                else:
                    gone_at.pop(service, None)
                gone.notify_all()

        token_sub = bus.zenoh.liveliness().declare_subscriber(wire.presence_key(bus.session, "*"), on_token,
                                                              history=True)

        def on_presence(service, alive):
            if alive or service not in services:
                return
            if conductor.start_ns is not None and not conductor._stopping:
                # the router may report a killed process's token before the process can be reaped:
                # look a moment later, when a dead child's exit code can say more than its token
                bus.call_at(bus.now_ns() + TOKEN_CHECK_NS, lambda _t: end_for(service, exited is not None))

        def end_for(service, own_child):
            if conductor._stopping:
                return
            why = abort() if abort else None
            if why is None and own_child and service not in (exited() or {}) and \
                    bus.now_ns() - conductor_token_lost.setdefault(service, bus.now_ns()) < REAP_WAIT_NS:
                # our own child whose exit we have not seen yet: on a loaded host its reaping can
                # come after the token's loss by more than a moment; its exit code names the cause
                bus.call_at(bus.now_ns() + TOKEN_CHECK_NS, lambda _t: end_for(service, own_child))
                return
            if why is None:
                with gone:
                    lost_at = gone_at.get(service, time.monotonic())
                why = failure_record("died", f"{service} left the trial (its presence token vanished)", service,
                                     time.monotonic() - lost_at)
            conductor.fail(**why)

        conductor_token_lost: dict[str, int] = {}  # bus time a token was first found gone, while waiting to reap
        peer_links = [0]  # the most direct Zenoh links to other processes seen (peer mode: one per service)

        def watch(now_ns):
            peer_links[0] = max(peer_links[0], sum(1 for _ in bus.zenoh.info.peers_zid()))
            why = abort() if abort else None
            if why and not conductor._stopping:
                conductor.fail(**why)

        bus.watch_presence(on_presence)
        bus.watch_router(conductor.heard_router, conductor.liveness_config.heartbeat_period_s)
        if router_pid is not None:  # so a router silent for want of CPU is excused like a service
            conductor.local_pids[ROUTER] = router_pid
        bus.timer(0.1, watch)
        waited = wait_for_presence(bus, services, timeout_s=presence_timeout_s, abort=lambda: bool(abort and abort()))
        log.info("all of %s present after %.2f s", ", ".join(services), waited)
        bus.call_at(bus.now_ns(), lambda _now=None: conductor.start())
        probe = HostNoiseProbe(tag=config.trial.session).start()  # the host's own wake-up lateness, over the same stretch as the trial
        t0 = time.perf_counter()
        try:
            bus.run()
        finally:
            host = probe.stop()
        wall = time.perf_counter() - t0
        stop_t = time.monotonic()
        if not conductor._stopping:
            # SIGINT/SIGTERM stopped our loop (the bus's own handler): end the trial in order anyway
            interrupted = bus.stop_cause or "signal"
            conductor.fail("interrupted", f"interrupted ({interrupted})")
        bus.publish_ends()  # launcher/trial is done: the recorder need not wait for more of it
        failed = conductor.failure or {}
        if failed.get("kind") == "hung" and kill is not None:
            # it would not act on the stop sample (or on SIGINT: a stopped process takes no signal
            # but SIGKILL); what it sent before it hung is recorded already
            killed.append(failed["service"])
            kill(failed["service"])

        # every service ends by itself on the stop sample; the recorder after flushing its file
        def wait_gone(names, timeout_s):
            deadline = time.monotonic() + timeout_s
            with gone:
                while True:
                    procs = exited() if exited else {}
                    missing = [n for n in names if n not in gone_at or (exited and n not in procs)]
                    left = deadline - time.monotonic()
                    if not missing or left <= 0:
                        return missing
                    gone.wait(min(left, 0.01))

        # a host that stalled a plain sleeper for long (or saturated its CPUs) excuses slower exits
        excuse_s = 0.0 if "error" in host else min(allowance_ms(host, "max") / 1e3, MAX_HOST_EXCUSE_S)
        grace_s = EXIT_GRACE_S + excuse_s
        # a service keeps its session until the recorder acknowledged its streams (at most END_ACK_MAX_S)
        missing = wait_gone(others, grace_s + END_ACK_MAX_S + 3.0)
        if "recorder" in services:
            missing += wait_gone(["recorder"], RECORDER_GRACE_S)
        if missing:  # a token whose loss we did not hear (a router hiccup): ask once
            alive = present_services(bus, timeout_s=0.5)
            for n in missing:
                if n not in alive:
                    gone_at.setdefault(n, time.monotonic())
        procs = exited() if exited else {}
        token_delays = {n: round(max(0.0, gone_at[n] - stop_t), 3) for n in services if n in gone_at}
        if exited:
            exit_delays = {n: round(max(0.0, procs[n] - stop_t), 3) for n in services if n in procs}
        else:
            exit_delays = dict(token_delays)
        node_summaries = _read_summaries(summaries, services, wait_s=0.0 if conductor.failure else SUMMARY_WAIT_S)
        metrics = full_metrics(conductor, node_summaries, {"conductor": bus.counters()}, config, wall)
        if "recorder" in services:
            metrics["accounting"] = accounting(node_summaries, bus.counters())
        metrics["host"] = host
        metrics["degraded"] = degradation(metrics["loop"]["late_share"], host)
    finally:
        if token_sub is not None:
            try:
                token_sub.undeclare()
            except Exception:  # noqa: BLE001 - closing anyway
                pass
        bus.close()
    metrics["bus"] = "zenoh"
    metrics["zenoh"] = {"mode": zenoh_mode, "peer_links_max": peer_links[0], "secure": bool(secure)}
    if secure:
        metrics["zenoh"]["router_denials"] = _router_denials(out / "logs" / ROUTER_AUDIT)
    metrics["exit_delay_s"] = exit_delays  # process exit (launcher) or token loss (compose), after the stop
    metrics["exit_measured_by"] = "process exit" if exited else "presence token loss"
    metrics["token_gone_s"] = token_delays
    metrics["killed"] = killed
    failure = conductor.failure
    metrics["exit_grace_s"] = grace_s
    # the time a service held its session open for the recorder's acknowledgement comes on top
    acked_s = {n: ((node_summaries.get(n) or {}).get("end_ack") or {}).get("waited_s", 0.0) for n in others}
    metrics["end_ack_wait_s"] = acked_s
    slow = [n for n in others if exit_delays.get(n, math.inf) > grace_s + acked_s[n]]
    if not failure and slow:
        failure = failure_record("slow_exit", f"did not exit within {grace_s:.3g} s of the end "
                                              "(plus its wait for the recorder): " + ", ".join(slow), slow[0])
    if not failure and "accounting" in metrics:
        unaccounted = accounting_failure(metrics["accounting"])
        failure = unaccounted and failure_record("unaccounted", unaccounted, "recorder")
    metrics["failure"] = failure
    if "recorder" in services:
        metrics["recording"] = str(out / "recording.rrd")
    write_metrics(out / "metrics.json", metrics)
    print(summary_text(metrics))
    if failure:
        print(f"ddteleop: trial FAILED: {failure['message']}", file=sys.stderr)
        return (130 if interrupted else 1), metrics
    print(f"wrote {out / 'metrics.json'}" + (f" and {out / 'recording.rrd'} (open it: rerun {out / 'recording.rrd'})"
                                             if "recorder" in services else ""))
    return 0, metrics


def _router_denials(path: Path) -> dict | None:
    """The secure router's access-control denials (``ddteleop router --audit-out``, written every
    0.5 s while it runs), or None if it wrote none (a router not started so, or on another host)."""
    try:
        return json.loads(path.read_text())
    except (OSError, ValueError):
        return None


def _final_router_denials(out: Path) -> None:
    """metrics.json's ``zenoh.router_denials`` from the count the router wrote as it exited: the
    conductor's copy is what the router had read of its log at the trial's end, which on a busy
    host can be seconds behind."""
    from .trial import write_metrics

    path = out / "metrics.json"
    final = _router_denials(out / "logs" / ROUTER_AUDIT)
    try:
        metrics = json.loads(path.read_text())
    except (OSError, ValueError):
        return
    if final is not None and "zenoh" in metrics:
        metrics["zenoh"]["router_denials"] = final
        write_metrics(path, metrics)


def _realtime_priority(n: int | None) -> int | None:
    """A ``--realtime-priority`` flag's value: None for 0 (normal priority), else 1-99 or ``ConfigError``."""
    if not n:
        return None
    if not 1 <= n <= 99:
        raise ConfigError("realtime_priority", f"must be in [1, 99], or 0 for normal priority; got {n}")
    return n


def cmd_conduct(args) -> int:
    """``ddteleop conduct``: the trial's conductor alone, for services started elsewhere (compose).

    SIGINT/SIGTERM never kill it half-way: before the trial the wait for the services gives up
    (status 130); during it the bus's own handler ends the trial in order; after it they are noted
    and ignored until metrics.json is written (compose stops every container at once, so the stop
    signal often comes while we are still collecting the services' summaries).
    """

    config = config_from_args(args)
    services = [s.strip() for s in args.services.split(",") if s.strip()]
    signalled: list[str] = []

    def on_signal(signum, frame):
        signalled.append(signal.Signals(signum).name)

    restore = signals.install(on_signal)
    try:
        status, _ = conduct(config, Path(args.out), router_endpoint(args), services,
                            presence_timeout_s=args.presence_timeout,
                            abort=lambda: failure_record("interrupted", f"interrupted ({signalled[0]})") if signalled else None,
                            zenoh_mode=args.zenoh_mode, secure=args.secure,
                            realtime_priority=_realtime_priority(args.realtime_priority))
    except TimeoutError:
        if not signalled:
            raise
        print(f"ddteleop conduct: interrupted ({signalled[0]}) before the trial started", file=sys.stderr)
        return 130
    finally:
        restore()
    return status


def router_endpoint(args) -> str:
    """``--router``, else the default router endpoint of the profile (plain ``tcp/``, secure ``tls/``)."""
    from services.common.zenoh_config import DEFAULT_ROUTER_ENDPOINT, SECURE_ROUTER_ENDPOINT

    if args.router:
        return args.router
    return SECURE_ROUTER_ENDPOINT if getattr(args, "secure", None) else DEFAULT_ROUTER_ENDPOINT


def _wait_recorder(router: str, session: str, timeout_s: float, abort, secure: str | None) -> None:
    from services.common.zenoh_bus import open_session, wait_for_presence
    from services.common.zenoh_config import zenoh_config

    zs = open_session(zenoh_config(mode="client", connect=[router], secure=secure, identity="conductor"))
    try:
        waited = wait_for_presence(zs, session, ["recorder"], timeout_s=timeout_s, abort=lambda: bool(abort()))
        log.info("recorder up (its token seen) after %.2f s", waited)
    finally:
        zs.close()


def launch(args) -> int:

    if not args.session:
        args.session = f"trial{os.getpid()}"
    config = config_from_args(args)  # a bad parameter stops us here, before any process starts
    out = Path(args.out)
    out.mkdir(parents=True, exist_ok=True)
    (out / "logs").mkdir(exist_ok=True)
    summaries = out / "logs"
    args.router = router_endpoint(args)
    host, port = endpoint_host_port(args.router)
    secure = getattr(args, "secure", None)
    if secure:  # a missing certificate stops us here, before any process starts
        from services.common.zenoh_secure import IDENTITIES, cert_paths

        for identity in IDENTITIES:
            cert_paths(secure, identity)
    services = ["master", "slave", "assist", "operator"] + ([] if args.no_recorder else ["recorder"])

    py = [sys.executable, "-m", "ddteleop.cli"]
    cfg_argv = forwarded_config_argv(args)
    children = Children(out / "logs")
    interrupted = {"flag": False}

    def on_signal(signum, frame):
        interrupted["flag"] = True

    def abort():
        if interrupted["flag"]:
            return failure_record("interrupted", "interrupted (Ctrl-C)")
        dead = children.dead()
        if dead:
            name, code = dead[0]
            after = time.monotonic() - children.exited_at.get(name, time.monotonic())
            return failure_record("router" if name == "router" else "died", f"{name} died ({_exit_text(code)})",
                                  name, after)
        return None

    rt = _realtime_priority(getattr(args, "realtime_priority", None))  # before any process starts
    zenoh_mode = getattr(args, "zenoh_mode", None) or "peer"
    restore = signals.install(on_signal)
    status = 1
    try:
        rt_argv = ["--realtime-priority", str(rt)] if rt else []
        secure_argv = ["--secure", str(Path(secure).resolve())] if secure else []
        audit_argv = ["--audit-out", str(summaries / ROUTER_AUDIT)] if secure else []
        router = children.start("router", py + ["router", "--listen", args.router] + rt_argv + secure_argv + audit_argv)
        wait_port(port, router, 10.0, host=host)
        # the recorder first, and present before anyone else starts: the operator and the slave
        # publish from their start (zero force, holding feedback), and the recording must hold
        # every stream from its first sample
        ordered = (["recorder"] if "recorder" in services else []) + [s for s in services if s != "recorder"]
        for name in ordered:
            argv = py + [name] + cfg_argv + ["--mode", zenoh_mode, "--connect", args.router,
                                             "--summary-out", str(summaries / f"{name}.json")] + secure_argv
            if name in REALTIME_SERVICES:
                argv += rt_argv
            if name == "recorder":
                argv += ["--rrd", str(out / "recording.rrd")]
                if args.viewer_url:
                    argv += ["--viewer-url", args.viewer_url]
            children.start(name, argv)
            if name == "recorder":
                _wait_recorder(args.router, config.trial.session, args.presence_timeout, abort, secure)
        children.watch()
        status, _ = conduct(config, out, args.router, services, presence_timeout_s=args.presence_timeout, abort=abort,
                            exited=lambda: dict(children.exited_at), kill=children.kill, realtime_priority=rt,
                            zenoh_mode=zenoh_mode, secure=secure, router_pid=router.pid)
    except (ChildDied, TimeoutError) as exc:
        what = "interrupted (Ctrl-C) before the trial started" if interrupted["flag"] else str(exc)
        print(f"ddteleop launch: {what}", file=sys.stderr)
        status = 1
    finally:
        for name, code in children.dead():
            print(f"ddteleop launch: {name} died ({_exit_text(code)}); last lines of {children.log_dir / name}.log:\n"
                  f"{children.tail(name)}", file=sys.stderr)
        children.stop_all()
        restore()
    if secure:
        _final_router_denials(out)
    if interrupted["flag"] or status == 130:
        return 130
    return status


def _exit_text(code: int) -> str:
    if code < 0:
        try:
            return f"killed by {signal.Signals(-code).name}"
        except ValueError:
            return f"killed by signal {-code}"
    return f"exit code {code}"
