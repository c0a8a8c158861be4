"""The secure profile over real Zenoh links (docs/security.md): mutual TLS and access control.

A secure router runs as its own process (``ddteleop router --secure DIR``); the test's sessions
join it as clients (every sample through the router, whose access control decides) or as peers
(direct TLS links after they meet, so each receiving session's own access control decides). Each
session holds one identity's certificate, as a service would. What a session must not get is
checked against what it does get on the same link: an allowed sample sent after the denied ones
arrives, so the denied ones were not merely late. The router's own count of what it denied
(``--audit-out``) is checked against what was sent. In the whole-trial intrusion, the slave's tip
is compared with a replay of its inputs through a fresh slave node (``replay_slave``): the run
without the intruder, with the same inputs.
"""

from __future__ import annotations

import json
import math
import signal
import subprocess
import sys
import threading
import time
from pathlib import Path

import numpy as np
import pytest
import zenoh

from ddteleop.certs import common_name, make_certs
from ddteleop.ports import free_port, wait_port
from services.common.orphans import stop_processes
from services.common import wire
from services.common.config import ConfigError
from services.common.zenoh_config import zenoh_config
from services.common.zenoh_secure import IDENTITIES, MAX_MESSAGE_BYTES, apply_secure

pytestmark = pytest.mark.zenoh
ROOT = Path(__file__).resolve().parents[1]
SESSION = "sec"
BLOCK = zenoh.CongestionControl.BLOCK
WAIT_S = 10.0  # generous: what must arrive is waited for, never what must not


@pytest.fixture(scope="module")
def certs(tmp_path_factory):
    d = tmp_path_factory.mktemp("certs")
    make_certs(d)
    return d


def _start_router(certs, log_dir, audit_out=None):
    port = free_port()
    log = open(log_dir / "router.log", "wb")
    proc = subprocess.Popen([sys.executable, "-m", "ddteleop.cli", "router", "--secure", str(certs),
                             "--listen", f"tls/127.0.0.1:{port}",
                             *(["--audit-out", str(audit_out)] if audit_out else [])],
                            cwd=ROOT, stdout=log, stderr=subprocess.STDOUT)
    log.close()
    return proc, port


def _stop(proc):
    stop_processes([proc], signal.SIGINT, 10.0)


@pytest.fixture(scope="module")
def router(certs, tmp_path_factory):
    """A secure router process for the module's put and size tests; stopped by pid in teardown."""
    proc, port = _start_router(certs, tmp_path_factory.mktemp("router"))
    try:
        wait_port(port, proc)
        yield f"tls/127.0.0.1:{port}"
    finally:
        _stop(proc)


@pytest.fixture
def own_router(certs, tmp_path):
    """A secure router of the test's own: tokens of no earlier test's sessions in its tables."""
    proc, port = _start_router(certs, tmp_path)
    try:
        wait_port(port, proc)
        yield f"tls/127.0.0.1:{port}"
    finally:
        _stop(proc)


class Sessions:
    """Sessions of the test, each closed in teardown."""

    def __init__(self, certs, router):
        self.certs, self.router, self.open = certs, router, []

    def join(self, identity: str, mode: str):
        zs = zenoh.open(zenoh_config(mode=mode, connect=[self.router], secure=str(self.certs), identity=identity))
        self.open.append(zs)
        return zs

    def close(self):
        for zs in self.open:
            zs.close()


@pytest.fixture
def sessions(certs, router):
    s = Sessions(certs, router)
    yield s
    s.close()


class Heard:
    """Every sample a session receives on ``ddteleop/SESSION/**``, as (key, payload size)."""

    def __init__(self, zs):
        self.got: list[tuple[str, int]] = []
        self.cond = threading.Condition()
        self.sub = zs.declare_subscriber(f"{wire.KEY_PREFIX}/{SESSION}/**", self._on)

    def _on(self, sample):
        with self.cond:
            self.got.append((str(sample.key_expr).split("/", 2)[2], len(sample.payload.to_bytes())))
            self.cond.notify_all()

    def wait_for(self, key: str, timeout_s: float = WAIT_S) -> None:
        with self.cond:
            assert self.cond.wait_for(lambda: any(k == key for k, _ in self.got), timeout_s), \
                f"{key} never arrived; heard {self.got}"

    def keys(self) -> set[str]:
        with self.cond:
            return {k for k, _ in self.got}


def key(stream: str) -> str:
    """``ddteleop/SESSION/<stream>``, for any stream name (the ACL knows keys, not the schema)."""
    return f"{wire.KEY_PREFIX}/{SESSION}/{stream}"


def wait_route(sender, heard: Heard, probe_stream: str) -> None:
    """Put on ``probe_stream`` until ``heard`` has it: the links and the subscription are up."""
    deadline = time.monotonic() + WAIT_S
    while probe_stream not in heard.keys():
        assert time.monotonic() < deadline, f"no route for {probe_stream}; heard {heard.got}"
        sender.put(key(probe_stream), b"probe")
        time.sleep(0.05)


def test_certs_name_each_identity_and_rerun_keeps_them(tmp_path):
    first = make_certs(tmp_path, hosts=["lab-a.example"])
    assert set(first["made"]) == {"ca.pem", "ca.key"} | {f"{i}.{e}" for i in IDENTITIES for e in ("pem", "key")}
    for identity in IDENTITIES:
        assert common_name(tmp_path / f"{identity}.pem") == identity
        assert (tmp_path / f"{identity}.key").stat().st_mode & 0o077 == 0  # the keys are the owner's alone
    before = (tmp_path / "master.pem").read_bytes()
    assert make_certs(tmp_path)["made"] == []
    assert (tmp_path / "master.pem").read_bytes() == before
    rotated = make_certs(tmp_path, rotate=True)
    assert "ca.pem" in rotated["kept"] and "master.pem" in rotated["made"]
    assert (tmp_path / "master.pem").read_bytes() != before
    with pytest.raises(ConfigError, match="stranger"):
        make_certs(tmp_path, identities=["stranger"])


def test_the_secure_profile_refuses_plain_endpoints_and_missing_certificates(certs, tmp_path):
    conf = zenoh_config(mode="client", connect=["tcp/127.0.0.1:7447"])
    with pytest.raises(ConfigError, match="tls/ only"):
        apply_secure(conf, certs, "master")
    with pytest.raises(ConfigError, match="ddteleop certs"):
        zenoh_config(mode="client", connect=["tls/127.0.0.1:7447"], secure=str(tmp_path), identity="master")
    conf = zenoh_config(mode="peer", secure=str(certs), identity="slave")
    assert json.loads(conf.get_json("listen/endpoints")) == ["tls/127.0.0.1:0"]
    assert json.loads(conf.get_json("scouting/multicast/enabled")) is False
    assert json.loads(conf.get_json("transport/link/rx/max_message_size")) == MAX_MESSAGE_BYTES


def _no_cert_config(router: str, certs, how: str, mode: str) -> zenoh.Config:
    if how == "plain tcp":  # a plain session at the TLS listener
        return zenoh_config(mode=mode, connect=["tcp/" + router.split("/", 1)[1]])
    conf = zenoh_config(mode=mode, connect=[router])
    tls = {"root_ca_certificate": str(certs / "ca.pem")}  # it trusts our authority, but shows no certificate
    if how == "another authority":  # a certificate that names a service, from someone else's authority
        other = certs.parent / "other"
        make_certs(other, identities=["master"])
        tls.update(connect_certificate=str(other / "master.pem"), connect_private_key=str(other / "master.key"),
                   enable_mtls=True)
    conf.insert_json5("transport/link/tls", json.dumps(tls))
    return conf


@pytest.mark.parametrize("mode", ["client", "peer"])
@pytest.mark.parametrize("how", ["no certificate", "another authority", "plain tcp"])
def test_a_session_without_our_certificate_cannot_open_a_link(certs, router, sessions, how, mode):
    master = sessions.join("master", mode)
    heard = Heard(sessions.join("slave", mode))
    wait_route(master, heard, "master/command")  # the master's samples flow
    conf = _no_cert_config(router, certs, how, mode)
    conf.insert_json5("transport/unicast/open_timeout", "2000")
    try:
        stranger = zenoh.open(conf)
    except zenoh.ZError as exc:  # a client that reaches no router fails to open: refused
        assert "Unable to connect" in str(exc), exc
        return
    # a peer opens without any link (Zenoh peers do not insist): it must have none and hear nothing
    assert mode == "peer", f"a client session with {how} opened"
    got = []
    try:
        stranger.declare_subscriber(key("**"), lambda s: got.append(s))
        for _ in range(20):
            master.put(key("master/command"), b"x")
            time.sleep(0.02)
        master.put(key("master/last"), b"x")
        heard.wait_for("master/last")  # the master's puts went out, to those entitled to them
        assert list(stranger.info.routers_zid()) == [] and list(stranger.info.peers_zid()) == []
        assert got == []
    finally:
        stranger.close()


@pytest.mark.parametrize("mode", ["client", "peer"])
def test_only_each_identity_may_put_its_own_keys(sessions, mode):
    recorder = sessions.join("recorder", mode)  # the listener: any identity may subscribe
    heard = Heard(recorder)
    intruder = sessions.join("operator", mode)
    wait_route(intruder, heard, "operator/probe")  # operator may put operator/**
    # everything an operator certificate must not put, then one sample it may: that one arrives
    for stream in ("master/command", "master/state", "slave/feedback", "assist/state", "launcher/trial"):
        intruder.put(key(stream), b"evil")
        intruder.delete(key(stream))
    intruder.put(f"{wire.KEY_PREFIX}/other{SESSION}/master/command", b"evil")  # any session
    intruder.put(key("operator/last"), b"ok")
    heard.wait_for("operator/last")
    assert heard.keys() == {"operator/probe", "operator/last"}
    # each service's own keys pass from its own certificate (the same sessions, the same route)
    for identity, stream in (("master", "master/command"), ("slave", "slave/feedback"),
                             ("assist", "assist/state"), ("conductor", "launcher/trial"), ("recorder", "recorder/ack")):
        zs = sessions.join(identity, mode)
        wait_route(zs, heard, stream)
    # the recorder may put nothing else (another recorder session: a session hears its own puts locally)
    sessions.join("recorder", mode).put(key("master/command"), b"evil")
    intruder.put(key("operator/after-recorder"), b"ok")
    heard.wait_for("operator/after-recorder")
    assert sum(1 for k, n in heard.got if k == "master/command" and n == len(b"evil")) == 0


@pytest.mark.parametrize("mode", ["client", "peer"])
def test_only_the_conductor_may_ask_the_routers_admin_space(sessions, mode):
    """The conductor's liveness probe of the router (ZenohBus.watch_router) is answered; the same
    question from any other certificate is not."""
    from services.common.zenoh_config import ROUTER_PROBE_KEY

    answers = {identity: sum(1 for r in sessions.join(identity, mode).get(ROUTER_PROBE_KEY, timeout=2.0) if r.ok)
               for identity in ("conductor", "operator", "master", "recorder")}
    assert answers == {"conductor": 1, "operator": 0, "master": 0, "recorder": 0}, answers


@pytest.mark.parametrize("mode", ["client", "peer"])
def test_presence_tokens_only_under_ones_own_name(certs, own_router, mode):
    sessions = Sessions(certs, own_router)
    try:
        _presence(sessions, mode)
    finally:
        sessions.close()


def _presence(sessions, mode):
    watcher = sessions.join("conductor", mode)
    seen, cond = set(), threading.Condition()

    def on_token(sample):
        with cond:
            seen.add(str(sample.key_expr).rsplit("/", 1)[-1])
            cond.notify_all()

    watcher.liveliness().declare_subscriber(wire.presence_key(SESSION, "*"), on_token, history=True)
    operator = sessions.join("operator", mode)
    # someone else's presence, then its own (kept: a dropped token is undeclared)
    tokens = [operator.liveliness().declare_token(wire.presence_key(SESSION, name))
              for name in ("slave", "master", "recorder", "operator")]
    with cond:
        assert cond.wait_for(lambda: "operator" in seen, WAIT_S), seen
    assert seen == {"operator"}
    # nor can a query find them (asked again while it comes back empty: a liveliness query is a
    # snapshot, and on a busy host one came back empty although the token was there, as
    # zenoh_session.present_services says)
    deadline = time.monotonic() + WAIT_S
    replies = set()
    while not replies and time.monotonic() < deadline:
        replies = {str(r.ok.key_expr).rsplit("/", 1)[-1] for r in
                   watcher.liveliness().get(wire.presence_key(SESSION, "*"), timeout=2.0) if r.ok is not None}
    assert replies == {"operator"}
    assert len(tokens) == 4


@pytest.mark.parametrize("mode", ["client", "peer"])
def test_oversize_payloads_are_dropped_at_the_transport(sessions, mode):
    listener = sessions.join("slave", mode)
    heard = Heard(listener)
    master = sessions.join("master", mode)
    wait_route(master, heard, "master/probe")
    for size in (wire.MAX_PAYLOAD_BYTES + 1, 64 * 1024, 1024 * 1024):
        master.put(key("master/command"), b"\x00" * size)
    master.put(key("master/command"), b"\x00" * wire.MAX_PAYLOAD_BYTES)  # the wire's limit passes, after them
    heard.wait_for("master/command")
    assert [n for k, n in heard.got if k == "master/command"] == [wire.MAX_PAYLOAD_BYTES]


def test_the_router_counts_each_denial_by_certificate_name(certs, tmp_path):
    # zenoh_audit reads the router's access-control trace: every denied message counted once, none
    # of the denials Zenoh computes when it fills a key's cache (the subscriber's declaration here);
    # a certificate of no identity's are not in the trace (docs/security.md, "What stays open")
    audit_out = tmp_path / "audit.json"
    proc, port = _start_router(certs, tmp_path, audit_out)
    sessions = Sessions(certs, f"tls/127.0.0.1:{port}")
    try:
        wait_port(port, proc)
        heard = Heard(sessions.join("slave", "client"))
        intruder = sessions.join("operator", "client")
        wait_route(intruder, heard, "operator/probe")
        for _ in range(50):
            intruder.put(key("master/command"), b"evil", congestion_control=BLOCK)
        for _ in range(5):
            intruder.delete(key("slave/feedback"), congestion_control=BLOCK)
        token = intruder.liveliness().declare_token(wire.presence_key(SESSION, "slave"))
        stranger = stranger_session(certs, f"tls/127.0.0.1:{port}", tmp_path)  # matches no subject:
        sessions.open.append(stranger)  # denied by the default, of which Zenoh logs nothing
        for _ in range(20):
            stranger.put(key("master/command"), b"evil", congestion_control=BLOCK)
        intruder.put(key("operator/last"), b"ok")
        heard.wait_for("operator/last")
        assert heard.keys() == {"operator/probe", "operator/last"}
        token.undeclare()
    finally:
        sessions.close()
        _stop(proc)
    audit = json.loads(audit_out.read_text())
    assert audit["denied"] == {"operator": {"Liveliness Token (ingress)": 1,
                                            "Delete (ingress)": 5, "Put (ingress)": 50}}, audit
    assert audit["denied_total"] == 56


def test_the_audit_needs_the_secure_profile(tmp_path):
    out = subprocess.run([sys.executable, "-m", "ddteleop.cli", "router", "--listen", "tcp/127.0.0.1:0",
                          "--audit-out", str(tmp_path / "a.json")], cwd=ROOT, capture_output=True, text=True,
                         timeout=60)
    assert out.returncode == 2 and "--secure" in out.stderr, out


def stranger_session(certs, router: str, tmp_path):
    """A client session with a certificate of our authority whose name is no identity of the policy."""
    from cryptography import x509
    from cryptography.hazmat.primitives import serialization

    from ddteleop.certs import _key_pem, _make_leaf

    ca_key = serialization.load_pem_private_key((certs / "ca.key").read_bytes(), password=None)
    ca_cert = x509.load_pem_x509_certificate((certs / "ca.pem").read_bytes())
    key_, cert = _make_leaf("stranger", ca_key, ca_cert, ["127.0.0.1", "localhost"], 1)
    d = tmp_path / "stranger"
    d.mkdir()
    (d / "stranger.key").write_bytes(_key_pem(key_))
    (d / "stranger.pem").write_bytes(cert.public_bytes(serialization.Encoding.PEM))
    conf = zenoh_config(mode="client", connect=[router])
    conf.insert_json5("transport/link/tls", json.dumps({
        "root_ca_certificate": str(certs / "ca.pem"), "connect_certificate": str(d / "stranger.pem"),
        "connect_private_key": str(d / "stranger.key"), "enable_mtls": True}))
    return zenoh.open(conf)  # the link opens: the certificate is valid


def test_a_certificate_of_another_name_gets_nothing_and_puts_nothing(certs, sessions, tmp_path):
    # signed by our authority, but its name is no identity of the policy: the default, deny, applies
    stranger = stranger_session(certs, sessions.router, tmp_path)
    sessions.open.append(stranger)
    got = Heard(stranger)
    recorder = sessions.join("recorder", "client")
    heard = Heard(recorder)
    master = sessions.join("master", "client")
    wait_route(master, heard, "master/command")
    for stream in ("operator/hand_force", "launcher/trial", "master/command"):
        stranger.put(key(stream), b"evil")
    master.put(key("master/last"), b"ok")
    heard.wait_for("master/last")
    assert heard.keys() == {"master/command", "master/last"}
    assert {n for k, n in heard.got if k == "master/command"} == {len(b"probe")}  # none of the stranger's
    # it hears its own puts (locally), nothing of the master's
    assert {n for _, n in got.got} == {len(b"evil")}, "the router sent samples to a certificate of no identity"


# ---------------------------------------------------------------- whole trials, secure profile
TRIAL_S = 3.0
INTRUSION_S = 2.0
SEED = 7


class Observer:
    """A session with the recorder's certificate (or plain) that keeps every ``slave/feedback``
    (by seq: the tip and the master command it had applied), every ``master/command`` (by seq and
    send time) and the master's latest state."""

    def __init__(self, run, certs):
        kw = {"secure": str(certs), "identity": "recorder"} if certs else {}
        self.zs = zenoh.open(zenoh_config(mode="client", connect=[run.router], **kw))
        self.feedback: dict[int, tuple[int, dict]] = {}  # the slave's, seq -> (t_ns, fields)
        self.commands: dict[tuple[int, int], dict] = {}  # every master/command heard, (seq, t_ns) -> fields
        self.publishers: dict[str, set] = {}
        self.master = None
        self.subs = [self.zs.declare_subscriber(wire.key(run.session, s), self._on)
                     for s in ("slave/feedback", "master/state", "master/command", "launcher/trial")]

    def _on(self, sample):
        stream = str(sample.key_expr).split("/", 2)[2]
        try:
            _, publisher, seq, t_ns, f = wire.decode_sample(stream, sample.payload.to_bytes())
        except wire.WireError:
            return
        self.publishers.setdefault(stream, set()).add(publisher)
        if stream == "slave/feedback":
            self.feedback[seq] = (t_ns, f)
        elif stream == "master/state":
            self.master = (seq, f)
        elif stream == "master/command":
            self.commands[(seq, t_ns)] = f

    def tracking_m(self):
        """The slave's tip's distance from the master's command it reports applying, per feedback."""
        out = []
        for _, f in self.feedback.values():
            cmd = self.commands.get((f["command_seq"], f["command_t_ns"]))
            if cmd is not None:
                out.append(math.dist(f["position_m"], cmd["position_m"]))
        return np.array(out)

    def close(self):
        self.zs.close()


def intrude(run, certs, observer: Observer, sent: dict, stop: bool = True) -> None:
    """The operator's certificate in the wrong hands: for INTRUSION_S at 1 kHz, valid commands 10 cm
    off the path (the master's desired point, 0.1 m across) that claim to be the master's, numbered
    ahead of its own (so a slave that let them in would follow them and drop the master's as
    stale), and a ``launcher/trial`` stop, each put waiting for room on its link (so they reach the
    router), then oversize payloads on every key. ``sent["keys"]``: the (seq, t_ns) of every
    command it sent."""
    kw = {"secure": str(certs), "identity": "operator"} if certs else {}  # plain: the control, by hand
    zs = zenoh.open(zenoh_config(mode="client", connect=[run.router], **kw))
    try:
        head = {"publisher": "launcher", "seq": 1, "t_ns": time.time_ns()}
        stop_sample = wire.encode("launcher/trial", head, {**wire.example("launcher/trial"), "state": "stop",
                                                          "reason": "intruder"})
        if stop:  # (the plain control, by hand, leaves it out: there it would end the trial)
            zs.put(wire.key(run.session, "launcher/trial"), stop_sample, congestion_control=BLOCK)
        sent["keys"] = keys = set()
        t0 = time.monotonic()
        seq0 = observer.master[0] + 100_000
        for i in range(round(INTRUSION_S * 1000)):
            seq = seq0 + i
            _, m = observer.master
            x, y = m["desired_position_m"]
            vx, vy = m["velocity_m_s"]
            norm = math.hypot(vx, vy) or 1.0
            target = (x - 0.1 * vy / norm, y + 0.1 * vx / norm)  # 10 cm across the direction of travel
            t_ns = time.time_ns()
            zs.put(wire.key(run.session, "master/command"),
                   wire.encode("master/command", {"publisher": "master", "seq": seq, "t_ns": t_ns},
                               {**wire.example("master/command"), "position_m": target, "velocity_m_s": (0.0, 0.0)}),
                   congestion_control=BLOCK)
            keys.add((seq, t_ns))
            # 1 kHz on average: a late put is caught up, not skipped
            time.sleep(max(0.0, t0 + (i + 1) * 0.001 - time.monotonic()))
        sent["commands"] = len(keys)
        # last: 12 MiB that the router's transport reads and drops would hold the commands up
        for stream in wire.STREAMS:
            for size in (64 * 1024, 1024 * 1024):
                zs.put(wire.key(run.session, stream), b"\x00" * size)
        sent["oversize"] = 2 * len(wire.STREAMS)
    finally:
        zs.close()


def replay_slave(observer: Observer, exclude=frozenset()):
    """The slave of a run without the intruder, fed the same inputs: a fresh ``SlaveNode`` (its core
    is deterministic) steps once per ``slave/feedback`` the real one published (in seq order),
    taking at each step the master command the real one reported applying (``command_seq``,
    ``command_t_ns``), fresh or not as it reported (``holding``). A command in ``exclude`` (the
    intruder's) is not the master's: the replay keeps the one before. Returns, per step up to the
    last new command applied (the master's or not), (the real tip, the replayed tip), and how many steps' feedback and
    applied commands the observer missed (those steps take the previous input)."""
    from ddteleop.config import flag_overrides, load_config
    from services.common.bus import Sample
    from services.common.memory_bus import MemoryBus
    from services.slave.node import SlaveNode

    config = load_config(None, flag_overrides(condition="nP", seed=SEED))  # the launched trial's
    node = SlaveNode(config.slave, config.task(), passivity=config.passivity)
    node.attach(MemoryBus(session=SESSION, links=config.links))
    node.running = True  # before the first command, as before the run: the arm holds
    stale_ns = 10**10  # past any hold timeout: a step the real slave held, the replay holds
    applied, recv_ns, missed = None, 0, {"feedback": 0, "commands": 0}
    real, replayed, last_new = [], [], 0
    try:
        for seq in range(max(observer.feedback) + 1):
            if seq not in observer.feedback:
                missed["feedback"] += 1
                node._step(recv_ns)
                continue
            t_ns, f = observer.feedback[seq]
            key_ = (f["command_seq"], f["command_t_ns"])
            if key_[0] >= 0 and key_ != applied:
                applied, last_new = key_, len(real)
                cmd = observer.commands.get(key_)
                if cmd is None or key_ in exclude:
                    missed["commands"] += cmd is None
                else:
                    recv_ns = t_ns
                    node._on_command(Sample(wire.key(SESSION, "master/command"), "master/command", "master",
                                            key_[0], key_[1], recv_ns, cmd))
            node._step(recv_ns + (stale_ns if f["holding"] else 0))
            real.append(f["position_m"])
            replayed.append(node.sim.feedback.position_m.tolist())
    finally:
        node.close()
    return np.array(real[: last_new + 1]), np.array(replayed[: last_new + 1]), missed


def trial(tmp_path, name, certs=None, mode="peer", intruder=False):
    """One launched trial (3 s, nP, no recorder) watched by an ``Observer``; with ``intruder``, the
    operator's certificate attacks it once it runs. Returns (metrics, observer, sent)."""
    from test_launch import Launch, no_orphans

    run = Launch(tmp_path / name, "--no-recorder", "--seed", SEED, "--zenoh-mode", mode, duration_s=TRIAL_S,
                 secure=certs)
    observer, sent = None, {}
    try:
        # the observer subscribes as soon as the router listens, before the services are up: on a
        # busy host, one opened after them could miss a whole 3 s trial
        wait_port(run.port, run.proc, timeout_s=60)
        observer = Observer(run, certs)
        run.wait_for_text("present after", timeout_s=120)
        deadline = time.monotonic() + 20
        while observer.master is None:  # the trial runs
            assert time.monotonic() < deadline and run.proc.poll() is None, run.err_text()
            time.sleep(0.01)
        if intruder:
            intrude(run, certs, observer, sent)
        assert run.wait(timeout_s=120) == 0, run.err_text()
        no_orphans(run)
        return run.metrics(), observer, sent
    finally:
        if observer is not None:
            observer.close()
        run.stop()


@pytest.fixture(scope="module")
def secure_baseline(certs, tmp_path_factory):
    return trial(tmp_path_factory.mktemp("baseline"), "secure", certs)


def test_a_secure_trial_has_the_metrics_of_a_plain_one(secure_baseline, tmp_path):
    # Two real-process trials of one seed differ as the host's timing does: two plain 3 s nP runs here
    # went 0.073 and 0.114 laps, mean k_perp 501 and 396 N/m, and a plain and a secure one had their
    # tips 17 and 35 mm apart at the same master tick (two tries). What the transport could change
    # is checked: the loop closes as tightly (the tip's distance from the command it applied, as
    # the plain run's within a host's noise), nothing is lost
    plain, plain_obs, _ = trial(tmp_path, "plain")
    secure, secure_obs, _ = secure_baseline
    assert secure["zenoh"]["secure"] is True and plain["zenoh"]["secure"] is False
    assert secure["zenoh"]["peer_links_max"] == plain["zenoh"]["peer_links_max"]  # the same direct links
    track = {name: obs.tracking_m() for name, obs in (("plain", plain_obs), ("secure", secure_obs))}
    print("\nsecure vs plain, same seed: " + "; ".join(
        f"{name}: tip to command max {t.max() * 1e3:.2f} mm, rms off path {m['measures']['rms_off_path_m'] * 1e3:.2f} mm, "
        f"round trip p50 {m['loop']['round_trip_p50_ms']:.2f} ms"
        for (name, t), m in zip(track.items(), (plain, secure))))
    for m in (plain, secure):
        assert m["failure"] is None and m["end_reason"].startswith("duration")
        assert m["laps"] > 0 and m["loop"]["master_samples"] > 0.8 * TRIAL_S * 1000
        for name, s in m["services"].items():
            assert s["bus"]["dropped"] == {} and not any(s["bus"]["link_dropped"].values()), name
    # p99, not max: a stalled host's late physics steps move a few samples (the secure profile's
    # extra CPU made them 2.5 mm against 0.19 mm once), a transport fault all of them: the median
    # stays with the plain run's, and the p99 within 5 mm (a second of lost commands is ~35 mm)
    p99 = {name: np.percentile(t, 99) for name, t in track.items()}
    median = {name: np.median(t) for name, t in track.items()}
    assert median["secure"] < median["plain"] + 0.001, median
    assert p99["secure"] < p99["plain"] + 0.005, p99
    assert secure["measures"]["rms_off_path_m"] < 2 * plain["measures"]["rms_off_path_m"] + 0.002


@pytest.mark.parametrize("mode", ["peer", "client"])
def test_an_intruder_with_the_operator_certificate_moves_nothing(certs, tmp_path, mode):
    m, obs, sent = trial(tmp_path, "intruded", certs, mode=mode, intruder=True)
    assert sent["commands"] == INTRUSION_S * 1000 and sent["oversize"] == 2 * len(wire.STREAMS)
    # the intruder's stop did not end the trial, and none of its samples was heard by anyone
    assert m["failure"] is None and m["end_reason"].startswith("duration"), m["end_reason"]
    assert not sent["keys"] & obs.commands.keys(), "an intruder's command got past the access control"
    assert obs.publishers["launcher/trial"] == {"launcher"}
    assert not any((f["command_seq"], f["command_t_ns"]) in sent["keys"] for _, f in obs.feedback.values())
    for name, s in m["services"].items():  # nor did any oversize payload reach a service's decoder
        assert s["bus"]["dropped"] == {}, (name, s["bus"]["dropped"])
        assert s["stop_cause"] == "stop", name
    # the router denied them (the intruder is its client in both modes), and nothing of anyone else
    # (its count at its exit: every line of its log read, or, on a host too busy for that, fewer)
    denials = m["zenoh"]["router_denials"]["denied"]
    print(f"\n{mode}: the router's denials in metrics.json: {denials}")
    assert set(denials) == {"operator"} and set(denials["operator"]) == {"Put (ingress)"}, denials
    assert 0 < denials["operator"]["Put (ingress)"] <= sent["commands"] + 1  # the commands and the stop
    # the slave's tip against a run without the intruder with the same inputs: a fresh slave core
    # fed the master's commands it applied, step by step (two wall-clock runs of one seed do not
    # take the same inputs: docs/security.md)
    real, replayed, missed = replay_slave(obs, exclude=sent["keys"])
    apart = np.linalg.norm(real - replayed, axis=1)
    print(f"\n{mode}: {sent['commands']} intruder commands 10 cm off the path; the slave's tip against the "
          f"replay without them: max {apart.max() * 1e3:.4f} mm over {len(apart)} physics steps "
          f"(feedback missed by the observer: {missed['feedback']}, applied commands missed: {missed['commands']})")
    assert len(apart) > 100  # physics steps of the trial compared, to the last new command applied
    assert apart.max() < 0.002
