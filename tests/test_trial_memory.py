"""Whole trials on the in-memory bus: every service's node, a virtual clock, seeded."""

import math

import msgpack
import numpy as np
import pytest

from ddteleop.config import load_config
from ddteleop.trial import run_memory_trial

MEASURE_KEYS = ("rms_on_path_m", "rms_off_path_m", "internal_force_on_N", "internal_force_off_N",
                "pd_diff", "map_effort_W", "pd12_on", "pd12_off")


def short(condition, seconds=3.0, *extra):
    return load_config(overrides=[f'trial.condition="{condition}"', "trial.laps=0", f"trial.duration_s={seconds}", *extra])


@pytest.mark.parametrize("condition", ["nP", "Tk", "In", "Ha", "Na"])
def test_each_condition_closes_the_loop(condition):
    conductor, nodes, bus = run_memory_trial(short(condition, 2.5))
    metrics = conductor.metrics()
    a = conductor.arrays()
    assert metrics["end_reason"].startswith("duration")
    assert 2.4 < metrics["duration_s"] < 2.6
    assert a["progress_m"][-1] > 0.02  # the operator moved the master along the path
    slave = next(n for n in nodes if n.name == "slave").summary()
    assert slave["steps"] > 500 and slave["max_tracking_error_m"] < 0.01  # the slave followed
    master = next(n for n in nodes if n.name == "master").summary()
    assert master["feedback_stale_events"] == 0 and master["assist_stale_events"] == 0  # no watchdog fired
    for key in MEASURE_KEYS:
        assert key in metrics["measures"]
    assert math.isfinite(metrics["measures"]["rms_on_path_m"])
    k = a["stiffness_N_m"]
    if condition in ("Ha", "Na"):
        assert np.all(k == 0)  # no fixture
    else:
        assert np.all((k >= 100) & (k <= 1000))
        assert metrics["assist_steps"] >= 24  # one DD step per 100 ms
    partner = a["partner_force_N"]
    assert (np.abs(partner).max() > 0) == (condition == "Ha")
    assert bus.counters()["dropped"] == {} and bus.counters()["callback_errors"] == {}


def test_same_seed_same_trial_other_seed_other_trial():
    m1 = run_memory_trial(short("Tk", 2.0))[0].metrics()["measures"]
    m2 = run_memory_trial(short("Tk", 2.0))[0].metrics()["measures"]
    m3 = run_memory_trial(short("Tk", 2.0, "trial.seed=7"))[0].metrics()["measures"]
    assert m1 == m2
    assert m1["rms_on_path_m"] != m3["rms_on_path_m"]


def test_injected_delay_shows_in_the_round_trip():
    conductor, _, _ = run_memory_trial(short("nP", 2.0, "links.delay_ms=100"))
    loop = conductor.metrics()["loop"]
    # command and feedback links add 100 ms each; the slave steps at 240 Hz (<= 4.2 ms of waiting)
    assert 200.0 <= loop["round_trip_p50_ms"] <= 205.0


def test_injected_loss_drops_samples_on_the_links():
    conductor, nodes, bus = run_memory_trial(short("nP", 2.0, "links.loss=0.2"))
    dropped = bus.counters()["link_dropped"]
    assert dropped["command"] > 0 and dropped["feedback"] > 0 and dropped["video"] > 0
    assert conductor.metrics()["measures"]["rms_on_path_m"] < 0.01


BAD_PAYLOADS = [
    b"\xc1 not msgpack",
    msgpack.packb([1, 2, 3]),
    msgpack.packb({"schema": 99}),
]


def _bad_samples(stream, fields_good):
    header = {"schema": 1, "stream": stream, "publisher": "intruder", "seq": 0, "t_ns": 1}
    nan = {k: (float("nan") if isinstance(v, float) else [float("nan")] * len(v) if isinstance(v, list) else v)
           for k, v in fields_good.items()}
    wrong_type = {k: ("x" if isinstance(v, (float, list)) else v) for k, v in fields_good.items()}
    out = list(BAD_PAYLOADS)
    out.append(msgpack.packb({**header, **nan}))
    out.append(msgpack.packb({**header, **wrong_type}))
    out.append(msgpack.packb({**header, "stream": "other/thing", **fields_good}))
    out.append(msgpack.packb({**header, **{k: v for k, v in list(fields_good.items())[1:]}}))  # missing field
    return out


INPUTS = {
    "operator/hand_force": {"force_N": [1e6, 0.0], "target_m": [0.0, 0.0], "subject": 0},
    "operator/partner_force": {"force_N": [0.0, 0.0], "target_m": [0.0, 0.0]},
    "assist/state": {"task_performance": 0.5, "interaction_performance": 0.5, "reward_task": 0.0,
                     "reward_interaction": 0.0, "w_task": 0.0, "w_interaction": 0.0, "delta_w": 0.0,
                     "p_interaction": 0.5, "decision": "T", "alpha": 0.5, "stiffness_N_m": 1e9,
                     "window_samples": 100},
    "slave/feedback": {"position_m": [0.0, 0.0], "velocity_m_s": [0.0, 0.0], "contact_force_N": [0.0, 0.0],
                       "command_seq": 0, "command_t_ns": 0, "tracking_error_m": 0.0, "energy_in_J": 0.0, "energy_out_J": 0.0, "channel_observed_J": 0.0, "channel_dissipated_J": 0.0, "passivity_correction_m": [0.0, 0.0], "holding": False},
    "master/command": {"position_m": [0.0, 0.0], "velocity_m_s": [0.0, 0.0], "energy_in_J": 0.0},
    "master/state": None,
    "launcher/trial": {"state": "pause", "condition": "nP", "reason": "x"},
}


def test_bad_input_on_every_key_is_dropped_counted_and_never_applied():
    config = short("Tk", 2.0)
    injected = {}

    class Intruder:
        """Publishes malformed samples on every input key, every 50 ms of the trial."""

        def __init__(self):
            self.payloads = {}
            from services.common import wire
            for stream in wire.STREAMS:
                good = INPUTS.get(stream)
                if good is None:
                    good = {"position_m": [0.0, 0.0]}
                self.payloads[stream] = _bad_samples(stream, good)

        def attach(self, bus):
            self.bus = bus
            bus.timer(0.05, self.fire)

        def fire(self, now_ns):
            for stream, payloads in self.payloads.items():
                for p in payloads:
                    self.bus.inject(stream, p)
                    injected[stream] = injected.get(stream, 0) + 1

    from ddteleop.trial import build_nodes

    task = config.task()
    nodes = build_nodes(config, task)
    conductor, nodes, bus = run_memory_trial(config, nodes=nodes, extra=[Intruder()])
    counters = bus.counters()
    dropped = {s: sum(v.values()) for s, v in counters["dropped"].items()}
    for stream, n in injected.items():
        subscribers = sum(1 for s in bus._all_subs if s.stream == stream)
        if subscribers:
            assert dropped.get(stream, 0) == n, stream
    assert counters["callback_errors"] == {}
    a = conductor.arrays()
    # the 1e9 N/m stiffness and 1e6 N force never reached the master or the robot
    assert np.all(a["stiffness_N_m"] <= 1000)
    assert np.abs(a["hand_force_N"]).max() < 100
    slave = next(n for n in nodes if n.name == "slave").summary()
    assert slave["max_tracking_error_m"] < 0.01
    assert conductor.metrics()["duration_s"] > 1.9  # the trial ran to its end
