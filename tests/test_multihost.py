"""A multi-host trial on loopback: the commands of docs/deploy.md ("Multi-host"), run as written,
in the secure profile the recipe uses (``ddteleop certs``, ``--secure``, ``tls/`` endpoints).

Router A is the master side's (master, assist, operator and the conductor connect to it); router B is
the slave side's, linked to A with ``ddteleop router --connect``; the slave connects to B only, so
every command and every feedback sample crosses both routers. The delay is injected where this
project injects it, in the subscribers' delay lines (the slave's ``command`` link, the master's and
the conductor's ``feedback`` link), from the same ``--delay-ms`` on both sides: the round trip the
conductor measures is about twice the delay. (The recorder, which would run on the master side, is
left out to keep the test light; docs/recorder.md covers it over Zenoh.)
"""

from __future__ import annotations

import json
import os
import signal
import subprocess
import sys
import time
from pathlib import Path

import pytest

from ddteleop.ports import free_port, wait_port
from services.common.host_noise import allowance_ms
from services.common.orphans import stop_processes
from services.common.process import END_ACK_MAX_S

pytestmark = pytest.mark.zenoh

ROOT = Path(__file__).resolve().parents[1]
DELAY_MS = 40.0
DURATION_S = 6.0
MASTER_SIDE = ("master", "assist", "operator")




@pytest.fixture
def start(tmp_path):
    """Start ``ddteleop ARGS`` as a process logging to tmp_path/<name>.log; all stopped in teardown."""
    procs = []
    # the trial's configuration comes from the flags alone, not from the caller's environment
    env = {k: v for k, v in os.environ.items() if not k.startswith("DDTELEOP_")}
    env["PYTHONUNBUFFERED"] = "1"

    def run(name, *args):
        log = open(tmp_path / f"{name}.log", "wb")
        p = subprocess.Popen([sys.executable, "-m", "ddteleop.cli", *map(str, args)], cwd=ROOT, env=env,
                             stdout=log, stderr=subprocess.STDOUT)
        log.close()
        procs.append(p)
        return p

    yield run
    stop_processes(procs, signal.SIGTERM, 5.0)


def test_a_trial_across_two_linked_routers_has_twice_the_delay_as_round_trip(tmp_path, start):
    # the recipe's secure profile: one authority, every process its own certificate, every link tls/
    certs = tmp_path / "certs"
    assert start("certs", "certs", certs).wait(timeout=60) == 0
    port_a, port_b = free_port(), free_port()
    router_a, router_b = f"tls/127.0.0.1:{port_a}", f"tls/127.0.0.1:{port_b}"
    session = f"multihost{os.getpid()}"
    trial = ["--session", session, "--delay-ms", DELAY_MS, "--duration", DURATION_S, "--secure", certs]
    out = tmp_path / "run"

    # host A, the master side: its router
    a = start("router-a", "router", "--secure", certs, "--listen", router_a)
    wait_port(port_a, a)
    # host B, the slave side: its router, linked to A's
    b = start("router-b", "router", "--secure", certs, "--listen", router_b, "--connect", router_a)
    wait_port(port_b, b)
    # the services, each on its side's router
    for name in MASTER_SIDE:
        start(name, name, *trial, "--connect", router_a, "--summary-out", out / "logs" / f"{name}.json")
    start("slave", "slave", *trial, "--connect", router_b, "--summary-out", out / "logs" / "slave.json")
    # host A: the trial
    conductor = start("conduct", "conduct", *trial, "--router", router_a, "--out", out,
                      "--services", "master,slave,assist,operator", "--presence-timeout", 40)
    try:
        status = conductor.wait(timeout=75)
    except subprocess.TimeoutExpired:
        pytest.fail("the conductor did not finish in 75 s:\n" + (tmp_path / "conduct.log").read_text()[-2000:])
    log = (tmp_path / "conduct.log").read_text()
    assert status == 0, log[-2000:]

    metrics = json.loads((out / "metrics.json").read_text())
    assert metrics["failure"] is None and metrics["zenoh"]["secure"] is True
    assert metrics["end_reason"].startswith("duration")
    assert metrics["duration_s"] == pytest.approx(DURATION_S, abs=0.5)
    loop = metrics["loop"]
    assert loop["requested_round_trip_ms"] == 2 * DELAY_MS
    # command over A -> B, DELAY_MS at the slave, the slave's physics step (240 Hz), feedback over
    # B -> A, DELAY_MS at the conductor: the injected delay plus a few ms (and what a busy host's own
    # wake-up lateness in the same trial can explain), never less
    assert 2 * DELAY_MS <= loop["round_trip_p50_ms"] <= 2 * DELAY_MS + 25 + allowance_ms(metrics["host"]), \
        (loop, metrics["host"])
    assert loop["master_samples"] > 0.8 * DURATION_S * 1000  # the 1 kHz master state reached the conductor

    services = metrics["services"]
    for name in MASTER_SIDE + ("slave",):
        assert services[name]["stop_cause"] is not None and "error" not in services[name], (name, services[name])
    # the slave, on router B alone, heard the master's commands and the trial's stop from router A
    slave_received = services["slave"]["bus"]["received"]
    assert slave_received["master/command"] > 0.8 * DURATION_S * 1000
    assert slave_received["launcher/trial"] >= 2  # run, stop
    # and the master, on router A, the slave's feedback
    assert services["master"]["bus"]["received"]["slave/feedback"] > 0
    # every service ended by itself on the stop sample, across both routers
    assert set(metrics["exit_delay_s"]) == set(MASTER_SIDE) | {"slave"}
    # within 2 s, or as much more as this host's own stalls in the trial excuse, plus the time each
    # kept its session open for the recorder's acknowledgement (the launcher's rule)
    assert metrics["exit_grace_s"] == pytest.approx(2.0 + min(allowance_ms(metrics["host"], "max") / 1e3, 20.0))
    waited = metrics["end_ack_wait_s"]
    for name, delay in metrics["exit_delay_s"].items():
        assert waited[name] <= END_ACK_MAX_S + 0.5, waited
        assert delay <= metrics["exit_grace_s"] + waited[name], (metrics["exit_delay_s"], waited)


def catches(pid: int, signum: int) -> bool:
    """Whether process ``pid`` has a handler for ``signum`` (Linux: SigCgt in /proc/PID/status)."""
    for line in Path(f"/proc/{pid}/status").read_text().splitlines():
        if line.startswith("SigCgt:"):
            return bool(int(line.split()[1], 16) >> (signum - 1) & 1)
    return False


def test_a_stopped_conductor_that_waits_for_its_services_gives_up_with_130(tmp_path, start):
    # compose stops every container at once; a conductor still waiting for the services must leave
    # at once and say so, neither hang for --presence-timeout nor die without a word
    port = free_port()
    router = start("router", "router", "--listen", f"tcp/127.0.0.1:{port}")
    wait_port(port, router)
    conductor = start("conduct", "conduct", "--session", f"nobody{os.getpid()}", "--router", f"tcp/127.0.0.1:{port}",
                      "--out", tmp_path / "run", "--presence-timeout", 60)
    deadline = time.monotonic() + 30
    while not catches(conductor.pid, signal.SIGTERM) and conductor.poll() is None and time.monotonic() < deadline:
        time.sleep(0.05)  # Python starting up: a signal now would meet the default handler
    time.sleep(1.0)  # past the handler's installation, into the wait for the services
    t0 = time.monotonic()
    conductor.send_signal(signal.SIGTERM)
    assert conductor.wait(timeout=10) == 130
    assert time.monotonic() - t0 < 5
    assert "interrupted (SIGTERM) before the trial started" in (tmp_path / "conduct.log").read_text()
