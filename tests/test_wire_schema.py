"""``ddteleop schema --json``: the wire as JSON Schema accepts every stream's real samples and
refuses what the decoder refuses where JSON Schema can say it."""

import json

import jsonschema
import pytest

from ddteleop.cli import main
from ddteleop.config import load_config
from ddteleop.trial import run_memory_trial
from services.common import wire
from services.common.wire_schema import json_schema, ref


class EveryStream:
    """Keeps the first samples of each stream a trial publishes, as the maps on the wire."""

    def __init__(self, keep=20):
        self.keep, self.maps = keep, {}

    def attach(self, bus):
        for stream in wire.STREAMS:
            bus.subscribe(stream, self._on)

    def _on(self, sample):
        got = self.maps.setdefault(sample.stream, [])
        if len(got) < self.keep:
            got.append({"schema": wire.SCHEMA_VERSION, "stream": sample.stream, "publisher": sample.publisher,
                        "seq": sample.seq, "t_ns": sample.t_ns, **sample.fields})


@pytest.fixture(scope="module")
def validator():
    schema = json_schema()
    jsonschema.Draft202012Validator.check_schema(schema)
    return jsonschema.Draft202012Validator(schema)


def test_every_streams_real_samples_validate(validator):
    config = load_config(None, ["trial.duration_s=2", "trial.laps=0", 'trial.condition="Ha"'])
    seen = EveryStream()
    run_memory_trial(config, extra=[seen])
    published = {s for s in wire.DATA_STREAMS if not s.startswith("recorder/")}
    assert published <= set(seen.maps), published - set(seen.maps)
    for stream in wire.STREAMS:  # and the example of every stream, those of a trial without a recorder too
        seen.maps.setdefault(stream, []).append(
            {"schema": wire.SCHEMA_VERSION, "stream": stream, "publisher": "p", "seq": 0, "t_ns": 0,
             **wire.example(stream)})
    for stream, maps in seen.maps.items():
        for m in maps:
            errors = list(validator.iter_errors(m))
            assert not errors, (stream, errors[0].message)
            # and the map is one definition's alone: the stream's
            assert validator.evolve(schema={"$ref": ref(stream), **_defs(validator)}).is_valid(m)


def _defs(validator):
    return {"$defs": validator.schema["$defs"], "$schema": validator.schema["$schema"]}


def test_what_the_decoder_refuses_is_refused(validator):
    good = {"schema": wire.SCHEMA_VERSION, "stream": "master/command", "publisher": "master", "seq": 1, "t_ns": 5,
            **wire.example("master/command")}
    assert validator.is_valid(good)
    spec = wire.STREAMS["master/command"]
    bad = [
        {**good, "schema": 2},
        {**good, "stream": "slave/feedback"},
        {**good, "publisher": ""},
        {**good, "seq": -1},
        {**good, "seq": 1.5},
        {**good, "position_m": [0.0]},
        {**good, "position_m": [0.0, spec.fields["position_m"].limit * 2]},
        {**good, "position_m": ["0", 0.0]},
        {**good, "extra": 1},
        {k: v for k, v in good.items() if k != "velocity_m_s"},
    ]
    for m in bad:
        assert not validator.is_valid(m), m
        with pytest.raises(wire.WireError):
            wire.decode("master/command", _pack(m))


def _pack(m):
    import msgpack

    return msgpack.packb(m, use_bin_type=True)


def test_the_command_writes_the_schema_and_the_markdown(tmp_path, capsys):
    out = tmp_path / "wire.json"
    assert main(["schema", "--json", "--out", str(out)]) == 0
    assert json.loads(out.read_text()) == json_schema()
    assert main(["schema"]) == 0
    assert capsys.readouterr().out == wire.wire_markdown()
