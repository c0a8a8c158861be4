"""MemoryBus(wire_bytes=False): the samples nodes see are exactly the ones the bytes round trip
gives (same values, same rejections, own copies), inject still decodes bytes, and a whole trial is
bit-identical in both modes."""

import numpy as np
import pytest
from hypothesis import given, settings, strategies as st

from services.common import wire
from services.common.memory_bus import MemoryBus
from services.common.wire import WireError

MS = 1_000_000


def round_trip(stream, fields):
    """What a subscriber gets through the bytes: ``decode(encode_fields(...))``, or the WireError reason."""
    spec = wire.STREAMS[stream]
    try:
        return wire.decode(stream, wire.encode_fields(spec, "p", 0, 0, fields))[1]
    except WireError as exc:
        return exc.reason


def validated(stream, fields):
    try:
        return wire.validate_fields(wire.STREAMS[stream], fields)
    except WireError as exc:
        return exc.reason


_values = st.recursive(
    st.none() | st.booleans() | st.integers(-2**70, 2**70) | st.floats(allow_nan=True)
    | st.text(max_size=300) | st.just("é" * 200) | st.just("\udc80"),
    lambda inner: st.lists(inner, max_size=70) | st.tuples(inner, inner) | st.dictionaries(st.text(max_size=4), inner, max_size=3),
    max_leaves=80)


@settings(max_examples=300, deadline=None)
@given(st.sampled_from(list(wire.STREAMS)), st.data())
def test_validate_fields_equals_the_bytes_round_trip(stream, data):
    fields = wire.example(stream)
    for _ in range(data.draw(st.integers(1, 3))):
        fields[data.draw(st.sampled_from(sorted(fields) + ["extra"]))] = data.draw(_values)
    try:
        expected = round_trip(stream, fields)
    except (OverflowError, ValueError, TypeError):
        return  # the packer cannot even represent it (not a WireError on either path)
    assert validated(stream, fields) == expected


def test_numpy_tuples_and_ints_convert_as_on_the_wire():
    fields = wire.example("master/state")
    fields.update(position_m=np.array([0.1, 0.2]), velocity_m_s=(1, np.float32(0.5)), arc_length_m=np.float64(0.3),
                  progress_m=2, on_path=np.bool_(True))
    out = validated("master/state", fields)
    assert out == round_trip("master/state", fields)
    assert type(out["velocity_m_s"][0]) is float and type(out["progress_m"]) is float


def test_the_largest_valid_sample_of_every_stream_fits_the_payload_limit():
    """Why the value mode may skip the size check: no valid sample can reach it."""
    spec_values = {
        wire.Num: lambda k: -k.high if k.low < 0 else k.high, wire.Int: lambda k: k.high, wire.Bool: lambda k: True,
        wire.Text: lambda k: max(k.choices, key=len) if k.choices else "é" * min(k.max_len, wire.MAX_TEXT_LEN // 2),
        wire.Vec: lambda k: [-float(k.limit) / 3] * k.n,
        wire.VecList: lambda k: [[-float(k.limit) / 3] * k.n] * k.max_items,
        wire.TextList: lambda k: ["é" * (k.max_len)] * k.max_items,
    }
    for stream, spec in wire.STREAMS.items():
        fields = {name: spec_values[type(kind)](kind) for name, kind in spec.fields.items()}
        payload = wire.encode_fields(spec, "p" * wire.MAX_NAME_LEN, 2**63 - 1, 2**63 - 1, fields)
        assert len(payload) < wire.MAX_PAYLOAD_BYTES, stream


def _bus_pair():
    bus = MemoryBus("t", wire_bytes=False)
    seen = []

    def vandal(s):
        s.fields["position_m"][0] = 99.0
        s.fields["velocity_m_s"] = None

    bus.subscribe("master/command", vandal)
    bus.subscribe("master/command", lambda s: seen.append((s.publisher, s.seq, s.t_ns, s.recv_ns, s.fields)))
    return bus, seen


def test_each_subscriber_and_the_publisher_own_their_lists():
    bus, seen = _bus_pair()
    pub = bus.publisher("master", "command")
    position = [0.5, 0.0]
    bus.call_at(2 * MS, lambda t: (pub.put({"position_m": position, "velocity_m_s": [0, 0], "energy_in_J": 0}), position.append(7.0)))
    bus.run(until_ns=3 * MS)
    assert seen == [("master", 0, 2 * MS, 2 * MS, {"position_m": [0.5, 0.0], "velocity_m_s": [0.0, 0.0], "energy_in_J": 0.0})]


def test_garbage_raises_in_the_publisher_and_injected_bytes_are_still_decoded():
    bus, seen = _bus_pair()
    pub = bus.publisher("master", "command")
    with pytest.raises(WireError) as info:
        pub.put({"position_m": [float("nan"), 0.0], "velocity_m_s": [0.0, 0.0], "energy_in_J": 0.0})
    assert info.value.reason == "non_finite"
    good = wire.encode_fields(wire.STREAMS["master/command"], "x", 5, 0, {"position_m": [0.1, 0.2], "velocity_m_s": [0.0, 0.0], "energy_in_J": 0.0})
    bus.inject("master/command", b"junk")
    bus.inject("master/command", good)
    bus.run(until_ns=MS)
    c = bus.counters()
    assert c["sent"] == {} and c["dropped"] == {"master/command": {"not_msgpack": 1}}
    assert seen == [("x", 5, 0, 0, {"position_m": [0.1, 0.2], "velocity_m_s": [0.0, 0.0], "energy_in_J": 0.0})]


def test_a_trial_is_bit_identical_with_and_without_the_bytes():
    from ddteleop.config import load_config
    from ddteleop.trial import run_memory_trial

    config = load_config(overrides=['trial.condition="Ha"', "trial.laps=0", "trial.duration_s=1.5",
                                    "links.delay_ms=20", "links.jitter_ms=5", "links.loss=0.05"])
    runs = [run_memory_trial(config, wire_bytes=b) for b in (True, False)]
    (c1, _, b1), (c2, _, b2) = runs
    for k, v in c1.arrays().items():
        assert np.array_equal(v, c2.arrays()[k]), k
    for k, v in c1.assist_arrays().items():
        assert np.array_equal(v, c2.assist_arrays()[k]), k
    assert c1.round_trip_ms == c2.round_trip_ms
    assert b1.counters() == b2.counters()
    assert not b2.wire_bytes and b1.wire_bytes
