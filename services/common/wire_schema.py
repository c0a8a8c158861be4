"""The wire schema as JSON Schema (draft 2020-12), for clients in other languages.

``ddteleop schema --json`` writes ``json_schema()``: one definition per stream (``$defs``), each a
map with exactly the header (``schema``, ``stream``, ``publisher``, ``seq``, ``t_ns``) and the
stream's fields, and ``oneOf`` over them at the top. A client in C or C++ (zenoh-c, zenoh-cpp)
validates the map it unpacked from a sample's msgpack payload against it; the key a sample is
published on is ``ddteleop/<session>/<stream>`` (``wire.key``).

What JSON Schema cannot say, and ``wire.decode`` still checks: floats are finite (msgpack carries
NaN and infinity, JSON has neither), a payload is at most ``MAX_PAYLOAD_BYTES``, strings are at
most ``MAX_TEXT_LEN`` bytes in UTF-8 and the lists a stream names in ``same_length`` have one
length. Each definition's ``description`` repeats the last two where they apply.
"""

from __future__ import annotations

from . import wire

DRAFT = "https://json-schema.org/draft/2020-12/schema"


def kind_schema(kind) -> dict:
    """One field's JSON Schema, from its ``wire`` kind (and its doc and unit)."""
    out: dict
    if isinstance(kind, wire.Num):
        out = {"type": "number", "minimum": kind.low, "maximum": kind.high}
    elif isinstance(kind, wire.Int):
        out = {"type": "integer", "minimum": kind.low, "maximum": kind.high}
    elif isinstance(kind, wire.Bool):
        out = {"type": "boolean"}
    elif isinstance(kind, wire.Text):
        out = {"type": "string", "maxLength": kind.max_len}
        if kind.choices:
            out["enum"] = list(kind.choices)
    elif isinstance(kind, wire.Vec):
        out = _vector(kind.n, kind.limit)
    elif isinstance(kind, wire.VecList):
        out = {"type": "array", "maxItems": kind.max_items, "items": _vector(kind.n, kind.limit)}
    elif isinstance(kind, wire.TextList):
        out = {"type": "array", "maxItems": kind.max_items, "items": {"type": "string", "maxLength": kind.max_len}}
    else:
        raise TypeError(f"no JSON Schema for wire kind {type(kind).__name__}")
    if getattr(kind, "doc", ""):
        out["description"] = kind.doc + ("" if kind.unit in ("", "-") else f" [{kind.unit}]")
    return out


def _vector(n: int, limit: float) -> dict:
    return {"type": "array", "minItems": n, "maxItems": n,
            "items": {"type": "number", "minimum": -limit, "maximum": limit}}


def stream_schema(spec: wire.StreamSpec) -> dict:
    """One stream's sample: the header and the fields, all required, nothing else."""
    props = {name: kind_schema(kind) for name, kind in wire.HEADER_FIELDS.items()}
    props["schema"]["const"] = wire.SCHEMA_VERSION
    props["stream"]["const"] = spec.name
    props["publisher"]["minLength"] = 1
    props.update({name: kind_schema(kind) for name, kind in spec.fields.items()})
    notes = [f"{spec.doc} Rate: {spec.rate}. Published by {spec.publisher}."]
    if spec.same_length:
        notes.append(f"The lists {', '.join(spec.same_length)} have one length (checked by the decoder).")
    return {"type": "object", "description": " ".join(notes), "properties": props,
            "required": sorted(props), "additionalProperties": False}


def ref(stream: str) -> str:
    """The JSON pointer to ``stream``'s definition (a ``/`` in a pointer's token is ``~1``)."""
    return "#/$defs/" + stream.replace("~", "~0").replace("/", "~1")


def json_schema() -> dict:
    """The whole wire: every stream of ``wire.STREAMS``."""
    return {
        "$schema": DRAFT,
        "$id": f"https://ddteleop.invalid/wire/v{wire.SCHEMA_VERSION}.json",
        "title": f"ddteleop wire schema, version {wire.SCHEMA_VERSION}",
        "description": (f"A msgpack map per sample on key ddteleop/<session>/<stream>, at most "
                        f"{wire.MAX_PAYLOAD_BYTES} bytes; floats finite; strings at most {wire.MAX_TEXT_LEN} "
                        "bytes in UTF-8 (docs/wire.md)."),
        "oneOf": [{"$ref": ref(name)} for name in wire.STREAMS],
        "$defs": {name: stream_schema(spec) for name, spec in wire.STREAMS.items()},
    }
