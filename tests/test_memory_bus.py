"""MemoryBus: exact link delays, determinism, validation on delivery, isolation of node errors,
timers, the Node base's run/stop, and the per-sample cost."""

import msgpack
import pytest

from services.common import wire
from services.common.bus import LinkConfig
from services.common.config import ConfigError
from services.common.memory_bus import MemoryBus
from services.common.node import Node
from services.common.wire import WireError

MS = 1_000_000
ZERO = [0.0, 0.0]


class Master(Node):
    """Sends a command every 10 ms; records the round trip seen in the slave's feedback."""
    name = "master"
    heartbeat_period_s = 0  # only the traffic under test

    def attach(self, bus):
        super().attach(bus)
        self.pub = bus.publisher("master", "command")
        self.sent = []
        self.round_trips = []
        self.feedback = []
        bus.subscribe("slave/feedback", self.on_feedback, link="feedback")
        bus.timer(0.01, self.tick)

    def tick(self, now_ns):
        self.sent.append(now_ns)
        self.pub.put({"position_m": [len(self.sent) * 1e-3, 0.0], "velocity_m_s": ZERO, "energy_in_J": 0.0})

    def on_feedback(self, s):
        assert self.bus.now_ns() == s.recv_ns
        self.round_trips.append(s.recv_ns - s.fields["command_t_ns"])
        self.feedback.append((s.seq, s.t_ns, s.recv_ns, s.fields["command_seq"]))


class Slave(Node):
    """Echoes every command at once as feedback."""
    name = "slave"
    heartbeat_period_s = 0

    def attach(self, bus):
        super().attach(bus)
        self.pub = bus.publisher("slave", "feedback")
        self.one_way = []
        bus.subscribe("master/command", self.on_command, link="command")

    def on_command(self, s):
        self.one_way.append(s.recv_ns - s.t_ns)
        self.pub.put({"position_m": s.fields["position_m"], "velocity_m_s": ZERO, "contact_force_N": ZERO,
                      "command_seq": s.seq, "command_t_ns": s.t_ns, "tracking_error_m": 0.0, "energy_in_J": 0.0, "energy_out_J": 0.0, "channel_observed_J": 0.0, "channel_dissipated_J": 0.0, "passivity_correction_m": [0.0, 0.0], "holding": False})


def ping_pong(links, until_s=2.0):
    bus = MemoryBus("test", links=links)
    m, s = Master(), Slave()
    m.attach(bus)
    s.attach(bus)
    bus.run(until_ns=int(until_s * 1e9))
    return bus, m, s


def test_ping_pong_sees_exactly_the_configured_delays():
    bus, m, s = ping_pong({"command": LinkConfig(delay_ms=30.0), "feedback": LinkConfig(delay_ms=20.0)})
    assert len(m.sent) == 200 and bus.now_ns() == 2_000 * MS
    assert set(s.one_way) == {30 * MS}
    assert set(m.round_trips) == {50 * MS}
    # commands sent at 10, 20, ... 2000 ms; those after 1950 ms are still in flight
    assert len(m.round_trips) == 195
    c = bus.counters()
    assert c["sent"] == {"master/command": 200, "slave/feedback": 197}
    assert c["received"]["master/command"] == 200 and c["delivered"]["master/command"] == 197
    assert c["link_pending"] == {"command": 3, "feedback": 2}
    assert c["timers"]["Master.tick@0.01s"]["ticks"] == 200
    assert c["timers"]["Master.tick@0.01s"]["max_late_ns"] == 0
    assert c["dropped"] == {} and c["callback_errors"] == {}


def test_zero_delay_link_delivers_at_the_same_instant():
    bus, m, s = ping_pong({"command": LinkConfig(), "feedback": LinkConfig()}, until_s=0.1)
    assert set(m.round_trips) == {0} and len(m.round_trips) == 10


def test_runs_are_deterministic_for_a_seed():
    links = {"command": LinkConfig(delay_ms=30.0, jitter_ms=10.0, loss=0.1, seed=5),
             "feedback": LinkConfig(delay_ms=20.0, jitter_ms=5.0, loss=0.05, seed=6)}
    a = ping_pong(links)
    b = ping_pong(links)
    assert a[1].feedback == b[1].feedback and a[2].one_way == b[2].one_way
    assert a[0].counters() == b[0].counters()
    assert a[0].counters()["link_dropped"]["command"] > 0
    other = dict(links, command=LinkConfig(delay_ms=30.0, jitter_ms=10.0, loss=0.1, seed=7))
    c = ping_pong(other)
    assert c[2].one_way != a[2].one_way
    # jitter bounds hold on the bus too
    assert min(a[2].one_way) >= 20 * MS and max(a[2].one_way) <= 40 * MS


def test_delivery_without_link_happens_after_the_publishing_event_at_the_same_time():
    bus = MemoryBus("t")
    order = []
    pub = bus.publisher("launcher", "trial")
    bus.subscribe("launcher/trial", lambda s: order.append(("got", s.recv_ns, bus.now_ns())))

    def fire(t):
        pub.put({"state": "run", "condition": "nP", "reason": ""})
        order.append(("published", t))

    bus.call_at(5 * MS, fire)
    bus.run(until_ns=10 * MS)
    assert order == [("published", 5 * MS), ("got", 5 * MS, 5 * MS)]


def test_bad_payloads_are_dropped_counted_and_never_delivered():
    bus = MemoryBus("t", links={"command": LinkConfig(delay_ms=5.0)})
    got = []
    bus.subscribe("master/command", got.append, link="command")
    good = wire.encode("master/command", {"publisher": "x", "seq": 0, "t_ns": 0},
                       {"position_m": ZERO, "velocity_m_s": ZERO, "energy_in_J": 0.0})
    bad = {
        "not_msgpack": b"\xc1\xc1",
        "schema_version": msgpack.packb({**msgpack.unpackb(good), "schema": 9}),
        "non_finite": msgpack.packb({**msgpack.unpackb(good), "position_m": [float("nan"), 0.0]}),
        "type": msgpack.packb({**msgpack.unpackb(good), "seq": "1"}),
        "stream_mismatch": msgpack.packb({**msgpack.unpackb(good), "stream": "slave/feedback"}),
    }
    for payload in bad.values():
        bus.inject("master/command", payload)
    bus.inject("master/command", good)
    bus.run(until_ns=100 * MS)
    assert len(got) == 1 and got[0].recv_ns == 5 * MS and got[0].publisher == "x"
    c = bus.counters()
    assert c["dropped"] == {"master/command": {reason: 1 for reason in bad}}
    assert c["received"]["master/command"] == 1 and c["delivered"]["master/command"] == 1


def test_a_seq_not_above_its_publishers_last_is_dropped_and_a_restart_or_second_publisher_is_an_event():
    """Per publisher and stream: a duplicate or a replayed (older) seq never reaches a callback and is
    counted as stale_seq; seq 0 again is a restart (delivered, counted); a second publisher on the
    stream is listed; another publisher's seqs are its own."""
    bus = MemoryBus("t")
    got = []
    bus.subscribe("master/command", lambda s: got.append((s.publisher, s.seq)))

    def cmd(publisher, seq):
        return wire.encode("master/command", {"publisher": publisher, "seq": seq, "t_ns": 0},
                           {"position_m": ZERO, "velocity_m_s": ZERO, "energy_in_J": 0.0})

    for publisher, seq in [("m", 0), ("m", 1), ("m", 1), ("m", 3), ("m", 2), ("m", 3), ("x", 1), ("m", 4),
                           ("m", 0), ("m", 1), ("x", 1)]:
        bus.inject("master/command", cmd(publisher, seq))
    bus.run(until_ns=10 * MS)
    assert got == [("m", 0), ("m", 1), ("m", 3), ("x", 1), ("m", 4), ("m", 0), ("m", 1)]
    c = bus.counters()
    assert c["dropped"] == {"master/command": {"stale_seq": 4}}
    assert c["publishers"] == {"master/command": ["m", "x"]}
    assert c["restarts"] == {"master/command": {"m": 1}}


def _command(publisher, seq, x=0.0):
    return wire.encode("master/command", {"publisher": publisher, "seq": seq, "t_ns": 0},
                       {"position_m": [x, 0.0], "velocity_m_s": ZERO, "energy_in_J": 0.0})


def test_a_full_delay_line_drops_counted_as_link_full_and_logged_rate_limited(caplog):
    """The line's bound (delay.line_capacity, 4,200 at 100 ms): a burst beyond it at one instant (a
    receiver's backlog after a stall, a flood) keeps the first 4,200, in order and at their release
    time, and drops the rest as link_full on the stream, never as the link's own loss; the log says
    so a few times, not once per drop; once the line has drained, samples pass again."""
    bus = MemoryBus("t", links={"command": LinkConfig(delay_ms=100.0)})
    got = []
    bus.subscribe("master/command", got.append, link="command")
    for seq in range(5000):
        bus.inject("master/command", _command("m", seq))
    bus.run(until_ns=200 * MS)
    assert [s.seq for s in got] == list(range(4200)) and {s.recv_ns for s in got} == {100 * MS}
    bus.inject("master/command", _command("m", 5000))
    bus.run(until_ns=400 * MS)
    assert got[-1].seq == 5000 and got[-1].recv_ns == 300 * MS
    c = bus.counters()
    assert c["dropped"] == {"master/command": {"link_full": 800}}
    assert c["link_dropped"] == {"command": 0} and c["link_pending"] == {"command": 0}
    assert c["link_bound"] == {"command": {"capacity": 4200, "peak": 4200}}
    logged = [r for r in caplog.records if "link_full" in r.getMessage()]
    assert 1 <= len(logged) <= 6  # the first 5, then every 1000th


def test_a_sole_publisher_subscription_follows_the_first_publisher_alone():
    """``sole_publisher``: the first publisher heard drives it (its restart too); another's samples
    are dropped as second_publisher before the link, and counted; a plain subscription on the same
    bus (the recorder's) still gets both."""
    bus = MemoryBus("t", links={"command": LinkConfig(delay_ms=10.0)})
    sole, every = [], []
    bus.subscribe("master/command", lambda s: sole.append((s.publisher, s.seq)), link="command", sole_publisher=True)
    bus.subscribe("master/command", lambda s: every.append((s.publisher, s.seq)))
    for publisher, seq in [("m", 0), ("x", 0), ("m", 1), ("x", 1), ("x", 2), ("m", 0), ("m", 1)]:
        bus.inject("master/command", _command(publisher, seq))
    bus.run(until_ns=50 * MS)
    assert sole == [("m", 0), ("m", 1), ("m", 0), ("m", 1)]
    assert every == [("m", 0), ("x", 0), ("m", 1), ("x", 1), ("x", 2), ("m", 0), ("m", 1)]
    c = bus.counters()
    assert c["dropped"] == {"master/command": {"second_publisher": 3}}
    assert c["publishers"] == {"master/command": ["m", "x"]} and c["restarts"] == {"master/command": {"m": 1}}
    assert c["link_bound"]["command"]["peak"] <= 4  # the stranger's samples never entered the line


def test_a_publisher_no_subscription_follows_is_refused_before_decoding():
    """Once every subscription of a stream (the slave's one) has refused a second publisher, that
    publisher's payloads are dropped on their ``publisher`` alone, before decoding: an invalid one
    of its payloads counts as second_publisher too, and never reaches the decoder's reasons; the
    driver's samples, valid or not, are decoded and judged as before."""
    bus = MemoryBus("t", links={"command": LinkConfig(delay_ms=10.0)})
    sole = []
    bus.subscribe("master/command", lambda s: sole.append((s.publisher, s.seq)), link="command", sole_publisher=True)
    nan = msgpack.packb({**msgpack.unpackb(_command("x", 5)), "position_m": [float("nan"), 0.0]})
    nan_m = msgpack.packb({**msgpack.unpackb(_command("m", 5)), "position_m": [float("nan"), 0.0]})
    for payload in [_command("m", 0), _command("x", 0), _command("x", 1), nan, _command("m", 1), nan_m,
                    _command("x", 2), _command("m", 2)]:
        bus.inject("master/command", payload)
    bus.run(until_ns=50 * MS)
    assert sole == [("m", 0), ("m", 1), ("m", 2)]
    c = bus.counters()
    assert c["dropped"] == {"master/command": {"second_publisher": 4, "non_finite": 1}}
    # the first was refused by the subscription after decoding; the next three on their publisher
    assert c["refused"] == {"master/command": {"x": 3}}
    assert c["publishers"] == {"master/command": ["m", "x"]}


def test_refuse_drops_a_publishers_samples_on_one_stream_only():
    bus = MemoryBus("t")
    got = []
    bus.subscribe("master/command", lambda s: got.append((s.publisher, s.seq)))
    bus.subscribe("master/state", lambda s: got.append(("state", s.publisher)))
    bus.refuse("master/command", "x", "not_recorded")
    for payload in [_command("x", 0), _command("m", 0), _command("x", 1)]:
        bus.inject("master/command", payload)
    state = wire.encode("master/state", {"publisher": "x", "seq": 0, "t_ns": 0}, wire.example("master/state"))
    bus.inject("master/state", state)
    bus.run(until_ns=10 * MS)
    assert got == [("m", 0), ("state", "x")]
    c = bus.counters()
    assert c["dropped"] == {"master/command": {"not_recorded": 2}} and c["refused"] == {"master/command": {"x": 2}}
    with pytest.raises(wire.WireError):
        bus.refuse("master/command", "", "not_recorded")


def test_a_strangers_first_samples_of_each_stream_pass_and_the_rest_are_refused():
    bus = MemoryBus("t")
    got = []
    bus.subscribe("master/command", lambda s: got.append((s.publisher, s.seq)))
    bus.subscribe("master/state", lambda s: got.append(("state", s.publisher, s.seq)))
    bus.cap_strangers(3, "not_recorded", known=lambda p: p == "m")
    for seq in range(6):
        bus.inject("master/command", _command("x", seq))
        bus.inject("master/command", _command("m", seq))
    state = wire.encode("master/state", {"publisher": "x", "seq": 0, "t_ns": 0}, wire.example("master/state"))
    bus.inject("master/state", state)
    bus.run(until_ns=10 * MS)
    assert [g for g in got if g[0] == "x"] == [("x", 0), ("x", 1), ("x", 2)]
    assert [g for g in got if g[0] == "m"] == [("m", s) for s in range(6)]
    assert ("state", "x", 0) in got  # its own count on each stream
    c = bus.counters()
    assert c["dropped"] == {"master/command": {"not_recorded": 3}} and c["refused"] == {"master/command": {"x": 3}}
    with pytest.raises(ConfigError):
        bus.cap_strangers(0, "not_recorded", known=lambda p: True)


def test_publishing_garbage_raises_in_the_publisher_and_sends_nothing():
    bus = MemoryBus("t")
    got = []
    bus.subscribe("master/command", got.append)
    pub = bus.publisher("master", "command")
    with pytest.raises(WireError):
        pub.put({"position_m": [float("inf"), 0.0], "velocity_m_s": ZERO, "energy_in_J": 0.0})
    pub.put({"position_m": ZERO, "velocity_m_s": ZERO, "energy_in_J": 0.0})
    bus.run(until_ns=MS)
    assert [s.seq for s in got] == [0]  # the refused sample did not use a seq
    assert bus.counters()["sent"] == {"master/command": 1}


def test_a_failing_callback_is_counted_and_the_bus_goes_on(caplog):
    bus = MemoryBus("t")
    pub = bus.publisher("master", "command")
    ok = []

    def broken(sample):
        raise RuntimeError("node bug")

    bus.subscribe("master/command", broken)
    bus.subscribe("master/command", ok.append)
    ticks = []
    bus.timer(0.001, lambda now: (ticks.append(now), 1 / 0))
    bus.timer(0.002, lambda now: pub.put({"position_m": ZERO, "velocity_m_s": ZERO, "energy_in_J": 0.0}))
    bus.run(until_ns=20 * MS)
    assert len(ok) == 10 and len(ticks) == 20
    c = bus.counters()
    assert c["callback_errors"] == {"master/command": 10, "timer": 20}
    # rate-limited: the first 5 of each, not all 30
    assert sum("node callback failed" in r.getMessage() for r in caplog.records) == 10


def test_strict_mode_raises_node_errors_for_tests_of_nodes():
    bus = MemoryBus("t", strict=True)
    bus.timer(0.001, lambda now: 1 / 0)
    with pytest.raises(ZeroDivisionError):
        bus.run(until_ns=5 * MS)


def test_timers_are_fixed_rate_and_call_at_runs_once_in_order():
    bus = MemoryBus("t", start_ns=1_000)
    a, b, calls = [], [], []
    bus.timer(0.003, a.append)
    bus.timer(1 / 1000, b.append)
    bus.call_at(2 * MS, lambda t: calls.append(("x", t)))
    bus.call_at(2 * MS, lambda t: calls.append(("y", t)))
    late = bus.call_at(3 * MS, lambda t: calls.append(("cancelled", t)))
    late.cancel()
    bus.run(until_ns=1_000 + 30 * MS)
    assert a == [1_000 + k * 3 * MS for k in range(1, 11)]
    assert b == [1_000 + k * MS for k in range(1, 31)]
    assert calls == [("x", 2 * MS), ("y", 2 * MS)]
    bus.run(until_ns=1_000 + 33 * MS)  # a second run continues on the same clock
    assert a[-1] == 1_000 + 33 * MS


def test_run_without_events_moves_the_clock_and_config_errors():
    bus = MemoryBus("t")
    bus.run(until_ns=7)
    assert bus.now_ns() == 7
    with pytest.raises(ConfigError):
        bus.subscribe("master/command", print, link="nolink")
    with pytest.raises(ConfigError):
        bus.subscribe("master/nothing", print)
    with pytest.raises(ConfigError):
        bus.publisher("a/b", "master/command")
    with pytest.raises(ConfigError):
        bus.timer(0.0, print)
    with pytest.raises(ConfigError):
        MemoryBus("bad/session")
    with pytest.raises(ConfigError):
        MemoryBus("t", links={"command": {"delay_ms": 3}})


class Recorder(Node):
    name = "recorder"

    def __init__(self, name=None):
        super().__init__(name)
        self.events = []

    def on_run(self, now_ns):
        self.events.append(("run", now_ns, self.trial["condition"]))

    def on_stop(self, reason):
        self.events.append(("stop", self.bus.now_ns(), reason))


def test_node_run_and_stop_through_launcher_trial():
    bus = MemoryBus("t")
    nodes = [Recorder(), Recorder(name="recorder2")]
    for n in nodes:
        n.attach(bus)
    trial = bus.publisher("launcher", "trial")
    bus.call_at(10 * MS, lambda t: trial.put({"state": "run", "condition": "Tk", "reason": "go"}))
    bus.call_at(15 * MS, lambda t: trial.put({"state": "run", "condition": "Tk", "reason": "again"}))
    bus.call_at(50 * MS, lambda t: trial.put({"state": "stop", "condition": "Tk", "reason": "done"}))
    bus.timer(0.001, lambda now: None)  # would run forever without the stop
    bus.run(until_ns=10**12)
    assert bus.now_ns() == 50 * MS  # stopped by the stop sample, at its instant
    for n in nodes:  # both nodes saw the stop, though the first one already stopped the bus
        assert n.events == [("run", 10 * MS, "Tk"), ("stop", 50 * MS, "done")]
        assert n.summary() == {"name": n.name, "running": False, "stop_reason": "done"}
    with pytest.raises(ConfigError):
        Node()
