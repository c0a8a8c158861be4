"""Liveness: a service whose heartbeat stops is hung (services/common/liveness.py, the conductor).

The watch alone, on synthetic arrival times; then the conductor on the memory bus's virtual
clock, with a service whose loop stops beating mid-trial. The Zenoh side (a SIGSTOPped process
keeps its token) is in tests/test_faults.py.
"""

from __future__ import annotations

import pytest

from ddteleop.config import load_config
from ddteleop.trial import Conductor, build_nodes, run_memory_trial
from services.common import wire
from services.common.config import ConfigError
from services.common.liveness import ALL, LivenessConfig, LivenessWatch, failure_record

MS = 1_000_000
CHECK_MS = 50


def beat_all(watch, services):
    for s in services:
        watch.heard(s)


def test_regular_beats_are_never_a_hang_and_a_silent_service_is_named_after_its_silence():
    watch = LivenessWatch(silence_s=0.5, check_period_s=CHECK_MS / 1e3)
    services = ("master", "slave", "recorder")
    found = []
    for k in range(1, 200):
        t = k * CHECK_MS * MS
        beat_all(watch, services if k < 100 else services[:2])  # the recorder stops at 5 s
        found = watch.check(t)
        if found:
            break
        assert k < 110, "a 0.5 s silence went unnoticed"
    assert found[0][0] == "recorder"
    assert 0.5 <= found[0][1] <= 0.5 + CHECK_MS / 1e3
    assert k in (109, 110)  # 10 checks of 50 ms after its last beat
    watch.heard("recorder")
    assert watch.check((k + 1) * CHECK_MS * MS) == []  # heard again: its silence starts over
    assert watch.stats()["services"]["recorder"]["beats"] == 100


def test_a_whole_host_stall_is_not_a_hang_of_whoever_beats_last_after_it():
    """Every process frozen for 2 s, the watcher too: its next check comes 2 s late, after the
    master's first beat but before the recorder's. A stall counts at most MAX_STEP check periods."""
    watch = LivenessWatch(silence_s=0.5, check_period_s=CHECK_MS / 1e3)
    services = ("master", "recorder")
    t = 0
    for k in range(1, 20):
        t = k * CHECK_MS * MS
        beat_all(watch, services)
        assert watch.check(t) == []
    t += 2000 * MS
    watch.heard("master")
    assert watch.check(t) == []
    for k in range(1, 5):  # the recorder is back 30 ms later
        t += CHECK_MS * MS
        beat_all(watch, services if k > 1 else ("master",))
        assert watch.check(t) == []
    assert watch.stats()["services"]["recorder"]["max_silence_s"] <= 3 * CHECK_MS / 1e3


def test_silence_of_everyone_while_the_watcher_runs_on_time_is_the_medium():
    watch = LivenessWatch(silence_s=0.5, check_period_s=CHECK_MS / 1e3)
    beat_all(watch, ("master", "slave"))
    assert watch.check(0) == []
    found = []
    for k in range(1, 20):
        found = watch.check(k * CHECK_MS * MS)
        if found:
            break
    assert found == [(ALL, 0.5)] and k == 10


def test_an_expected_service_that_never_beats_is_hung():
    watch = LivenessWatch(silence_s=0.5, check_period_s=CHECK_MS / 1e3)
    watch.watch("assist")
    assert watch.check(0) == []
    for k in range(1, 12):
        watch.heard("master")
        found = watch.check(k * CHECK_MS * MS)
        if found:
            break
    assert found and found[0][0] == "assist" and watch.stats()["services"]["assist"]["beats"] == 0


def test_the_liveness_config_is_checked_and_settable():
    with pytest.raises(ConfigError, match="silence_s"):
        LivenessConfig(heartbeat_hz=20.0, silence_s=0.1)  # shorter than 3 beats
    with pytest.raises(ConfigError, match="heartbeat_hz"):
        LivenessConfig(heartbeat_hz=0.0)
    with pytest.raises(ConfigError, match="silence_s"):
        load_config(None, ["liveness.silence_s=0.01"])
    config = load_config(None, ["liveness.silence_s=2.0", "liveness.heartbeat_hz=10"])
    assert config.liveness.silence_s == 2.0 and config.as_dict()["liveness"]["heartbeat_hz"] == 10.0
    with pytest.raises(ValueError, match="unknown failure kind"):
        failure_record("slow", "x")


def short_trial(*overrides):
    return load_config(None, ["trial.duration_s=3", "trial.laps=0", 'trial.condition="Tk"', *overrides])


class HangAt:
    """Stops ``node``'s heartbeat at ``t_s`` into the trial: its loop hung (the rest of it keeps
    running here, which is what a hung loop's token does too: looks present)."""

    def __init__(self, node, t_s):
        self.node, self.t_s = node, t_s

    def attach(self, bus):
        bus.call_at(bus.now_ns() + int(self.t_s * 1e9), lambda _t: self.node._beat_timer.cancel())


@pytest.mark.parametrize("service", ["master", "operator"])
def test_the_conductor_stops_the_trial_when_a_service_stops_beating(service):
    config = short_trial()
    nodes = build_nodes(config, config.task())
    node = next(n for n in nodes if n.name == service)
    conductor, _, bus = run_memory_trial(config, nodes=nodes, extra=[HangAt(node, 1.0)])
    m = conductor.metrics()
    f = m["failure"]
    assert f["kind"] == "hung" and f["service"] == service, f
    period = config.liveness.check_period_s
    assert 0.5 <= f["detected_after_s"] <= 0.5 + period + 1e-9
    assert "hung" in m["end_reason"]
    # stopped at the detection: the last beat (within one period of 1 s) plus the silence plus a check
    stopped_s = (bus.now_ns() - conductor.start_ns) / 1e9
    assert stopped_s <= 1.0 + config.liveness.heartbeat_period_s + 0.5 + 2 * period
    assert m["liveness"]["services"][service]["max_silence_s"] >= 0.5


def test_a_trial_whose_services_all_beat_has_no_failure_and_reports_each_beat():
    config = short_trial("liveness.heartbeat_hz=10")
    conductor, nodes, bus = run_memory_trial(config)
    m = conductor.metrics()
    assert m["failure"] is None and m["end_reason"].startswith("duration")
    for node in nodes:
        stats = m["liveness"]["services"][node.name]
        assert 29 <= stats["beats"] <= 31, (node.name, stats)  # 10 Hz for 3 s
        assert stats["max_silence_s"] < 0.5
    assert bus.counters()["sent"][wire.heartbeat_stream("master")] >= 30


def test_the_recorder_is_given_its_own_longer_silence():
    live = LivenessConfig()
    watch = LivenessWatch(live.silence_s, CHECK_MS / 1e3, {"recorder": live.recorder_silence_s})
    found = []
    for k in range(1, 100):
        watch.heard("master")
        found = watch.check(k * CHECK_MS * MS)
        if k == 1:
            watch.watch("recorder")
        if found:
            break
    assert found[0][0] == "recorder" and live.recorder_silence_s <= found[0][1] < live.recorder_silence_s + 0.1
    with pytest.raises(ConfigError, match="recorder_silence_s"):
        LivenessConfig(recorder_silence_s=0.2)


def test_a_starved_service_is_excused_up_to_starved_max_s_and_then_it_is_hung():
    config = short_trial("trial.duration_s=8")
    nodes = build_nodes(config, config.task())
    master = next(n for n in nodes if n.name == "master")
    asked = []

    def starved(service, window_s):  # as the launcher would say of a loop kept off the CPUs
        asked.append((service, window_s))
        return 0.9 if service == "master" else 0.0

    conductor = Conductor(config, config.task())
    conductor.cpu_wait_share = starved
    conductor, _, bus = run_memory_trial(config, nodes=nodes, extra=[HangAt(master, 1.0)], conductor=conductor)
    m = conductor.metrics()
    f = m["failure"]
    assert f["kind"] == "hung" and f["service"] == "master"
    limit = config.liveness.starved_max_s
    assert limit <= f["detected_after_s"] <= limit + config.liveness.check_period_s + 1e-9
    assert 0.5 <= asked[0][1] < 0.6 and {s for s, _ in asked} == {"master"}
    assert limit - 0.1 <= m["liveness"]["starved_s"]["master"] < limit


def _spin_child(cpu: int):
    import subprocess
    import sys

    code = f"import os\nos.sched_setaffinity(0, {{{cpu}}})\nwhile True: pass\n"
    return subprocess.Popen([sys.executable, "-c", code])


def test_run_queue_wait_tells_a_starved_process_from_a_stopped_one():
    """Two busy loops on one CPU wait for it about half the time each; a stopped process waits for
    none (it is not runnable). Read from /proc/<pid>/task/*/schedstat, as the conductor does."""
    import os
    import signal
    import time

    from services.common.liveness import STARVED_SHARE, RunQueueWait

    cpu = sorted(os.sched_getaffinity(0))[0]
    procs = [_spin_child(cpu), _spin_child(cpu)]
    try:
        waits = RunQueueWait()
        t0 = time.monotonic()
        for _ in range(11):
            waits.sample("spinning", procs[0].pid, time.monotonic() - t0)
            time.sleep(0.1)
        assert waits.share("spinning", 0.8) >= STARVED_SHARE  # its twin takes the CPU half the time
        os.kill(procs[0].pid, signal.SIGSTOP)
        time.sleep(0.05)
        stopped = RunQueueWait()
        for k in range(6):
            stopped.sample("stopped", procs[0].pid, k * 0.1)
            time.sleep(0.1)
        assert stopped.share("stopped", 0.4) == 0.0
        assert stopped.share("nobody", 0.4) is None
        stopped.forget("stopped")
        assert stopped.share("stopped", 0.4) is None
    finally:
        for p in procs:
            p.kill()
            p.wait()


def test_a_heartbeat_says_where_its_sender_runs_so_the_conductor_can_read_its_proc():
    config = short_trial("trial.duration_s=1")
    conductor, nodes, bus = run_memory_trial(config)
    import os

    from services.common.liveness import local_host_key

    assert local_host_key() and conductor.local_pids == {n.name: os.getpid() for n in nodes}
