"""``ddteleop``: one console script, a sub-command per process and per job.

    ddteleop router                  the Zenoh router the services meet at
    ddteleop master|slave|assist|operator|recorder   one service as its own process over Zenoh
    ddteleop launch                  a whole trial on this host: router + services as processes
    ddteleop trial                   a whole trial in one process on the in-memory bus (virtual clock)
    ddteleop study                   the paper's experiment, emulated
    ddteleop sweep                   the study over a grid of parameters, on Dask, resumable
    ddteleop replay                  re-run the assistance core on a recording
    ddteleop certs DIR               the secure profile's certificate authority and certificates
"""

from __future__ import annotations

import argparse
import logging
import os
import sys
import time
from pathlib import Path

from services.common.config import ConfigError

from .config_args import _env, add_config_args, config_from_args, forwarded_config_argv  # noqa: F401 - cli's API

SERVICES = ("master", "slave", "assist", "operator", "recorder")


# ---------------------------------------------------------------------- services
def build_service(name: str, config, args=None):
    from .trial import build_node, with_liveness

    task = config.task()
    if name == "recorder":
        from services.recorder.node import RecorderNode
        return with_liveness(RecorderNode.from_args(config, task, args), config)
    return build_node(name, config, task)


def cmd_service(args) -> int:
    from services.common.process import run_node_process

    config = config_from_args(args)
    node = build_service(args.command, config, args)
    return run_node_process(node, args, links=config.links, session=config.trial.session)


def cmd_router(args) -> int:
    from services.common.zenoh_bus import run_router, set_realtime

    if args.realtime_priority:  # before the session opens: Zenoh's threads inherit it
        set_realtime(args.realtime_priority)
    connect = args.connect or [e.strip() for e in (args.connect_env or "").split(",") if e.strip()]
    return run_router(args.listen, connect_endpoints=connect, secure=args.secure, audit_out=args.audit_out) or 0


def cmd_trial(args) -> int:
    from .trial import full_metrics, run_memory_trial, summary_text, write_metrics

    config = config_from_args(args)
    t0 = time.perf_counter()
    conductor, nodes, bus = run_memory_trial(config)
    wall = time.perf_counter() - t0
    metrics = full_metrics(conductor, {n.name: n.summary() for n in nodes}, bus.counters(), config, wall)
    out = Path(args.out)
    write_metrics(out / "metrics.json", metrics)
    print(summary_text(metrics))
    print(f"in-memory bus: {metrics['duration_s']:.1f} s simulated in {wall:.1f} s wall "
          f"(x{metrics['real_time_factor']:.1f}); wrote {out / 'metrics.json'}")
    return 0


def _probe_tcp(endpoint: str) -> int:
    """The router's listener accepts a TCP connection: what compose waits on before starting the
    services, at ~1/6 of the CPU of a Zenoh session (probed every 3 s for the whole trial)."""
    import socket

    from .ports import endpoint_host_port

    try:
        host, port = endpoint_host_port(endpoint)
    except ValueError as exc:
        print(f"ddteleop probe --tcp: {exc}", file=sys.stderr)
        return 2
    try:
        with socket.create_connection((host, port), timeout=2.0):
            return 0
    except OSError as exc:
        print(f"ddteleop probe: nothing listening at {endpoint}: {exc}", file=sys.stderr)
        return 1


def cmd_probe(args) -> int:
    if args.tcp:
        return _probe_tcp(args.endpoint)
    from services.common.zenoh_config import zenoh_config
    from services.common.zenoh_session import open_session, present_services

    try:
        session = open_session(zenoh_config(mode="client", connect=[args.endpoint], secure=args.secure,
                                            identity=args.identity))
    except Exception as exc:  # noqa: BLE001 - any failure to reach the router is "unhealthy"
        print(f"ddteleop probe: router at {args.endpoint} unreachable: {exc}", file=sys.stderr)
        return 1
    try:
        if args.presence:
            alive = present_services(session, args.session, timeout_s=1.0)
            if args.presence not in alive:
                print(f"ddteleop probe: {args.presence} not present in session {args.session}", file=sys.stderr)
                return 1
        return 0
    finally:
        session.close()


def cmd_launch(args) -> int:
    from .launch import launch

    return launch(args)


def cmd_study(args) -> int:
    from .study import main as study_main

    return study_main(args)


def cmd_sweep(args) -> int:
    from .sweep import main as sweep_main

    return sweep_main(args)


def cmd_replay(args) -> int:
    from .replay import main as replay_main

    return replay_main(args)


def add_secure_arg(p) -> None:
    """``--secure DIR``: the secure profile (docs/security.md) with DIR's certificates [DDTELEOP_SECURE]."""
    p.add_argument("--secure", metavar="DIR", default=_env("SECURE"),
                   help="secure profile: every link tls/ with mutual TLS and Zenoh access control, the "
                        "certificates of DIR (ddteleop certs DIR; docs/security.md) [DDTELEOP_SECURE]")


def add_probe_parser(sub) -> None:
    p = sub.add_parser("probe", help="healthcheck: the router answers, or a service is present")
    p.add_argument("--endpoint", default=_env("ROUTER") or "tcp/127.0.0.1:7447")
    p.add_argument("--session", default=_env("SESSION") or "compose")
    p.add_argument("--presence", metavar="SERVICE", help="exit 0 only if SERVICE's liveliness token is alive")
    p.add_argument("--tcp", action="store_true",
                   help="only check that the endpoint accepts a TCP connection (no Zenoh session: cheap)")
    add_secure_arg(p)
    p.add_argument("--identity", default="recorder",
                   help="under --secure, whose certificate the probe presents (default recorder: it may "
                        "publish nothing)")
    p.set_defaults(func=cmd_probe)


def _probe_parser() -> argparse.ArgumentParser:
    """``ddteleop probe`` alone: compose runs it every few seconds in every container, and the whole
    parser imports numpy and the wire schema for the services' flags (0.3 s of CPU each time)."""
    parser = argparse.ArgumentParser(prog="ddteleop")
    parser.add_argument("-v", "--verbose", action="store_true", help="debug logging")
    add_probe_parser(parser.add_subparsers(dest="command", required=True))
    return parser


def build_parser(recorder_args: bool = True) -> argparse.ArgumentParser:
    """``recorder_args=False`` leaves the recorder's own flags out: they import Rerun, which costs
    every other service ~0.4 s CPU at start-up and ~0.25 s more at exit (see ``main``)."""
    parser = argparse.ArgumentParser(prog="ddteleop", description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter)
    parser.add_argument("-v", "--verbose", action="store_true", help="debug logging")
    sub = parser.add_subparsers(dest="command", required=True)

    p = sub.add_parser("router", help="run a Zenoh router")
    p.add_argument("--listen", action="append", default=None, metavar="ENDPOINT",
                   help="endpoint to listen on (default tcp/127.0.0.1:7447; repeatable)")
    p.add_argument("--connect", action="append", default=None, metavar="ENDPOINT",
                   help="another router to link to, e.g. the master side's from the slave side's host "
                        "(repeatable) [DDTELEOP_ROUTER_CONNECT, comma-separated]")
    p.add_argument("--realtime-priority", type=int, default=None, metavar="N",
                   help="SCHED_FIFO priority N (1-99) for the router's threads, if the OS allows it")
    add_secure_arg(p)
    p.add_argument("--audit-out", metavar="FILE", default=_env("AUDIT_OUT"),
                   help="under --secure: count the access control's denials (from Zenoh's trace log of it) "
                        "into FILE, JSON; the launcher and compose-smoke.sh give DIR/logs/router-audit.json, "
                        "which the conductor puts in metrics.json (docs/security.md) [DDTELEOP_AUDIT_OUT]")
    p.set_defaults(func=cmd_router, connect_env=_env("ROUTER_CONNECT"))  # a --connect given wins

    from services.common.process import add_common_args

    for name in SERVICES:
        p = sub.add_parser(name, help=f"run the {name} service over Zenoh")
        add_config_args(p)
        add_common_args(p)
        if name == "recorder" and recorder_args:
            from services.recorder.node import add_recorder_args
            add_recorder_args(p)
        p.set_defaults(func=cmd_service, mode=_env("ZENOH_MODE"))  # [DDTELEOP_ZENOH_MODE]; a --mode given wins

    p = sub.add_parser("launch", help="run one trial: router and services as processes on this host")
    add_config_args(p)
    p.add_argument("--router", default=None, metavar="ENDPOINT",
                   help="where the launcher's router listens (default tcp/127.0.0.1:7447, tls/ under --secure)")
    add_secure_arg(p)
    p.add_argument("--out", required=True, metavar="DIR", help="results directory (metrics.json, recording.rrd)")
    p.add_argument("--viewer-url", metavar="URL", help="also stream the recording to a running Rerun viewer")
    p.add_argument("--no-recorder", action="store_true", help="run without the Rerun recorder")
    p.add_argument("--presence-timeout", type=float, default=120.0, help="seconds to wait for every service (a loaded machine starts them slowly)")
    p.add_argument("--realtime-priority", type=int, default=10, metavar="N",
                   help="run the router, master, operator, slave and the launcher under SCHED_FIFO priority N "
                        "(1-99) if the OS allows it (else a warning, and normal priority): their ticks unaffected "
                        "by other load on the host. Default 10; 0: normal priority")
    p.add_argument("--zenoh-mode", choices=("client", "peer"), default=_env("ZENOH_MODE") or "peer",
                   help="how the services and the launcher join: as peers that meet at the router and then "
                        "exchange samples directly over loopback (default: 40 %% lower hop latency and 0.3 core "
                        "less than through the router), or as clients of the router, every sample through it "
                        "(docs/runtime.md) [DDTELEOP_ZENOH_MODE]")
    p.set_defaults(func=cmd_launch)

    p = sub.add_parser("conduct", help="conduct one trial of services started elsewhere (compose)")
    add_config_args(p)
    p.add_argument("--router", default=_env("ROUTER"), metavar="ENDPOINT",
                   help="the router the services use (default tcp/127.0.0.1:7447, tls/ under --secure) [DDTELEOP_ROUTER]")
    add_secure_arg(p)
    p.add_argument("--out", required=True, metavar="DIR", help="results directory (metrics.json; services write logs/)")
    p.add_argument("--services", default="master,slave,assist,operator,recorder", help="the services to wait for")
    p.add_argument("--zenoh-mode", choices=("client", "peer"), default=_env("ZENOH_MODE") or "client",
                   help="join as the services do: client of the router, or peer with direct links [DDTELEOP_ZENOH_MODE]")
    p.add_argument("--presence-timeout", type=float, default=120.0, help="seconds to wait for every service")
    p.add_argument("--realtime-priority", type=int, default=0, metavar="N",
                   help="the conductor's loop under SCHED_FIFO priority N (1-99) if the OS allows it; 0 (default): normal")
    p.set_defaults(func=lambda a: __import__("ddteleop.launch", fromlist=["cmd_conduct"]).cmd_conduct(a))

    add_probe_parser(sub)

    p = sub.add_parser("trial", help="run one trial in one process on the in-memory bus")
    add_config_args(p)
    p.add_argument("--out", required=True, metavar="DIR")
    p.set_defaults(func=cmd_trial)

    from .replay import add_replay_args
    from .study import add_study_args
    from .sweep import add_sweep_args

    p = sub.add_parser("study", help="the paper's experiment, emulated")
    add_study_args(p)
    p.set_defaults(func=cmd_study)
    p = sub.add_parser("sweep", help="the study over a grid of parameters, on Dask, resumable (docs/sweep.md)")
    add_sweep_args(p)
    p.set_defaults(func=cmd_sweep)
    p = sub.add_parser("replay", help="re-run the assistance core on a recording")
    add_replay_args(p)
    p.set_defaults(func=cmd_replay)
    from .certs import add_certs_args

    p = sub.add_parser("certs", help="make the secure profile's certificate authority and certificates")
    add_certs_args(p)
    p.set_defaults(func=lambda a: __import__("ddteleop.certs", fromlist=["main"]).main(a))
    p = sub.add_parser("schema", help="the wire schema: markdown (docs/wire.md), or JSON Schema with --json")
    p.add_argument("--json", action="store_true", help="JSON Schema (draft 2020-12), for clients in other languages")
    p.add_argument("--out", metavar="FILE", help="write it here (default: standard output)")
    p.set_defaults(func=cmd_schema)
    return parser


def cmd_schema(args) -> int:
    from services.common import wire

    if args.json:
        import json

        from services.common.wire_schema import json_schema

        text = json.dumps(json_schema(), indent=2) + "\n"
    else:
        text = wire.wire_markdown()
    if args.out:
        Path(args.out).write_text(text)
    else:
        sys.stdout.write(text)
    return 0


# the modules of pyproject.toml's extras (module: (extra, distribution)); the core is zenoh, numpy
# and msgpack (tests/test_install.py holds this to pyproject.toml)
EXTRA_OF_MODULE = {
    "pybullet": ("sim", "pybullet"),
    "rerun": ("record", "rerun-sdk"),
    "pyarrow": ("record", "pyarrow"),
    "scipy": ("study", "scipy"),
    "statsmodels": ("study", "statsmodels"),
    "dtaidistance": ("study", "dtaidistance"),
    "matplotlib": ("study", "matplotlib"),
    "tqdm": ("study", "tqdm"),
    "distributed": ("study", "distributed"),
    "dask": ("study", "distributed"),
    "bokeh": ("study", "bokeh"),
    "pandas": ("study", "pandas"),
    "cryptography": ("certs", "cryptography"),
}


def main(argv=None) -> int:
    argv = sys.argv[1:] if argv is None else list(argv)
    if [a for a in argv if a not in ("-v", "--verbose")][:1] == ["probe"]:
        parser = _probe_parser()
    else:
        parser = build_parser(recorder_args="recorder" in argv)  # only `ddteleop recorder ...` needs them
    args = parser.parse_args(argv)
    logging.basicConfig(level=logging.DEBUG if args.verbose else logging.INFO,
                        format="%(asctime)s %(name)s %(levelname)s %(message)s")
    try:
        return int(args.func(args) or 0)
    except ConfigError as exc:
        print(f"ddteleop: configuration error: {exc}", file=sys.stderr)
        return 2
    except ModuleNotFoundError as exc:
        extra = EXTRA_OF_MODULE.get((exc.name or "").split(".")[0])
        if extra is None:
            raise
        print(f"ddteleop {args.command}: needs {exc.name}, which the [{extra[0]}] extra installs "
              f"(pip install 'ddteleop[{extra[0]}]', or '.[all]' from a clone)", file=sys.stderr)
        return 2
    except KeyboardInterrupt:
        return 130


if __name__ == "__main__":
    sys.exit(main())
