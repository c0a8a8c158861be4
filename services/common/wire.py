"""Wire schema v1: the single source of truth for every sample that crosses a bus.

A sample is a msgpack map: the header (``schema``, ``stream``, ``publisher``, ``seq``, ``t_ns``)
plus the stream's fields, all in SI units.  ``STREAMS`` is the table of field specs; adding a stream
is adding an entry.  ``encode`` validates what a node publishes (a node cannot publish garbage) and
``decode`` validates what arrives (a foreign program or a broken node cannot feed garbage to a core);
both raise ``WireError(reason, detail)`` with a short machine ``reason``.  ``docs/wire.md`` is
generated from this table by ``wire_markdown()`` (``python -m services.common.wire > docs/wire.md``).
"""

from __future__ import annotations

import reprlib
import threading
from dataclasses import dataclass, field

import msgpack

from services.common.conditions import CONDITIONS
from services.common.config import ConfigError

SCHEMA_VERSION = 1
KEY_PREFIX = "ddteleop"
MAX_PAYLOAD_BYTES = 32 * 1024
MAX_NAME_LEN = 64
MAX_TEXT_LEN = 256
_INT_MAX = 2**63 - 1

# Reasons a payload is rejected; the buses count drops per stream under these names.
REASONS = (
    "too_large", "not_msgpack", "not_map", "schema_version", "stream_mismatch",
    "missing_field", "unknown_field", "type", "shape", "non_finite", "range",
)

_UNPACK_LIMITS = dict(
    raw=False, strict_map_key=True, use_list=True,
    max_ext_len=0, max_bin_len=0,  # no ext types (incl. timestamps), no raw bytes
    max_str_len=MAX_TEXT_LEN, max_array_len=64, max_map_len=64,
)


class WireError(ValueError):
    """A sample that is not valid wire schema v1; ``reason`` is one of ``REASONS``."""

    def __init__(self, reason: str, detail: str):
        super().__init__(f"{reason}: {detail}")
        self.reason = reason
        self.detail = detail


# --------------------------------------------------------------------------- field kinds
# Each kind has ``check(name, value)`` (strict, for decoded msgpack data; returns the value with
# ints widened to float where a float is expected) and ``coerce(name, value)`` (encode side:
# accepts numpy scalars/arrays and tuples, then checks).


_SHOW = reprlib.Repr()
_SHOW.maxlevel, _SHOW.maxstring, _SHOW.maxother = 2, 80, 40


def _show(v) -> str:
    """A received value, shown in an error message: bounded in depth and length (a sample nested
    1,000 deep must raise ``WireError``, not ``RecursionError`` from ``repr``)."""
    return _SHOW.repr(v)


def _is_int(v) -> bool:
    return type(v) is int  # bool is a subclass of int; on the wire they are different types


def _number(name: str, v) -> float:
    t = type(v)
    if t is float:
        pass
    elif t is int:
        v = float(v)
    else:
        raise WireError("type", f"{name}: expected a number, got {t.__name__}")
    if v - v != 0.0:  # nan - nan and inf - inf are nan
        raise WireError("non_finite", f"{name}: {v!r}")
    return v


def _to_python(v):
    """numpy scalars -> python scalars, arrays/tuples -> lists; anything else unchanged."""
    mod = type(v).__module__
    if mod == "numpy":
        return v.tolist() if hasattr(v, "tolist") else v
    if isinstance(v, tuple):
        return list(v)
    if isinstance(v, float) and type(v) is not float:
        return float(v)
    return v


def _widen(x):
    """An int component of a vector becomes a float; anything else is left for the check."""
    return float(x) if type(x) is int else x


@dataclass(frozen=True)
class Num:
    """A finite float (an int on the wire is accepted and widened); ``low <= x <= high``."""
    low: float
    high: float
    unit: str
    doc: str

    def check(self, name, v):
        v = _number(name, v)
        if not (self.low <= v <= self.high):
            raise WireError("range", f"{name}: {v!r} not in [{self.low}, {self.high}]")
        return v

    def coerce(self, name, v):
        if type(v) is not float:
            v = _to_python(v)
            if _is_int(v):
                v = float(v)
        return self.check(name, v)

    def describe(self):
        return "float", _interval(self.low, self.high)


@dataclass(frozen=True)
class Int:
    """An integer (not a bool, not a float); ``low <= n <= high``."""
    low: int
    high: int
    unit: str
    doc: str

    def check(self, name, v):
        if not _is_int(v):
            raise WireError("type", f"{name}: expected an int, got {type(v).__name__}")
        if not (self.low <= v <= self.high):
            raise WireError("range", f"{name}: {v!r} not in [{self.low}, {self.high}]")
        return v

    def coerce(self, name, v):
        return self.check(name, _to_python(v))

    def describe(self):
        if self.low == self.high:
            return "int", f"= {self.low}"
        return "int", _interval(self.low, self.high)


@dataclass(frozen=True)
class Bool:
    doc: str
    unit: str = "-"

    def check(self, name, v):
        if type(v) is not bool:
            raise WireError("type", f"{name}: expected a bool, got {type(v).__name__}")
        return v

    def coerce(self, name, v):
        return self.check(name, _to_python(v))

    def describe(self):
        return "bool", "true / false"


@dataclass(frozen=True)
class Text:
    """A UTF-8 string of at most ``max_len`` characters, optionally one of ``choices``."""
    doc: str
    choices: tuple[str, ...] = ()
    max_len: int = MAX_TEXT_LEN
    unit: str = "-"

    def check(self, name, v):
        if type(v) is not str:
            raise WireError("type", f"{name}: expected a str, got {type(v).__name__}")
        if self.choices and v not in self.choices:
            raise WireError("range", f"{name}: {v!r} not one of {list(self.choices)}")
        if len(v) > self.max_len:
            raise WireError("shape", f"{name}: longer than {self.max_len} characters")
        if not v.isascii():
            # what decode enforces on any string (msgpack's limit is in UTF-8 bytes), so that
            # encode refuses exactly what decode would reject
            try:
                n = len(v.encode("utf-8"))
            except UnicodeEncodeError:
                raise WireError("type", f"{name}: not encodable as UTF-8") from None
            if n > MAX_TEXT_LEN:
                raise WireError("shape", f"{name}: longer than {MAX_TEXT_LEN} bytes in UTF-8")
        return v

    def coerce(self, name, v):
        return self.check(name, _to_python(v))

    def describe(self):
        if self.choices:
            return "str", "one of " + ", ".join(f'`"{c}"`' for c in self.choices)
        return "str", f"<= {self.max_len} chars"


@dataclass(frozen=True)
class Vec:
    """A list of ``n`` finite floats, each component ``|x| <= limit``."""
    n: int
    limit: float
    unit: str
    doc: str

    def check(self, name, v):
        if type(v) is not list:
            raise WireError("type", f"{name}: expected a list of {self.n} numbers, got {type(v).__name__}")
        if len(v) != self.n:
            raise WireError("shape", f"{name}: expected {self.n} components, got {len(v)}")
        out = v
        limit = self.limit
        for i, x in enumerate(v):
            if type(x) is not float:
                x = _number(f"{name}[{i}]", x)
                if out is v:
                    out = list(v)
                out[i] = x
            elif x - x != 0.0:
                raise WireError("non_finite", f"{name}[{i}]: {x!r}")
            if not (-limit <= x <= limit):
                raise WireError("range", f"{name}[{i}]: |{x!r}| > {limit}")
        return out

    def coerce(self, name, v):
        if type(v) is not list:
            v = _to_python(v)
        if type(v) is list:
            v = [_widen(_to_python(x)) for x in v]
        return self.check(name, v)

    def describe(self):
        return f"vec{self.n}", f"each component in [-{_num(self.limit)}, {_num(self.limit)}]"


@dataclass(frozen=True)
class VecList:
    """A list of at most ``max_items`` ``Vec(n, limit)``."""
    n: int
    limit: float
    max_items: int
    unit: str
    doc: str

    def check(self, name, v):
        if type(v) is not list:
            raise WireError("type", f"{name}: expected a list, got {type(v).__name__}")
        if len(v) > self.max_items:
            raise WireError("shape", f"{name}: more than {self.max_items} items")
        item = Vec(self.n, self.limit, self.unit, "")
        return [item.check(f"{name}[{i}]", x) for i, x in enumerate(v)]

    def coerce(self, name, v):
        v = _to_python(v)
        if type(v) is list:
            item = Vec(self.n, self.limit, self.unit, "")
            return [item.coerce(f"{name}[{i}]", x) for i, x in enumerate(v)]
        return self.check(name, v)

    def describe(self):
        return (f"list[vec{self.n}]",
                f"<= {self.max_items} items, each component in [-{_num(self.limit)}, {_num(self.limit)}]")


@dataclass(frozen=True)
class TextList:
    """A list of at most ``max_items`` strings of at most ``max_len`` characters."""
    max_items: int
    doc: str
    max_len: int = MAX_NAME_LEN
    unit: str = "-"

    def check(self, name, v):
        if type(v) is not list:
            raise WireError("type", f"{name}: expected a list, got {type(v).__name__}")
        if len(v) > self.max_items:
            raise WireError("shape", f"{name}: more than {self.max_items} items")
        item = Text("", max_len=self.max_len)
        for i, x in enumerate(v):
            item.check(f"{name}[{i}]", x)
        return v

    def coerce(self, name, v):
        v = _to_python(v)
        return self.check(name, v)

    def describe(self):
        return "list[str]", f"<= {self.max_items} items of <= {self.max_len} chars"


def _fast_test(kind, var: str) -> str | None:
    """Python source of a test that accepts the common valid values of ``kind`` in ``var`` cheaply.

    Every sample passes a dozen of these, so the valid case must cost one comparison chain;
    anything the test does not accept (ints, numpy, NaN, out of range...) goes to the kind's
    slow check, which converts it or raises the precise ``WireError``. NaN fails every
    comparison and inf fails the range, so neither slips through. (``Vec``: ``_vec_fast``.)
    """
    if isinstance(kind, Num):
        return f"type({var}) is float and {kind.low!r} <= {var} <= {kind.high!r}"
    if isinstance(kind, Int):
        return f"type({var}) is int and {kind.low!r} <= {var} <= {kind.high!r}"
    if isinstance(kind, Bool):
        return f"type({var}) is bool"
    return None


def _vec_fast(kind, var: str, prefix: str) -> tuple[list[str], str, list[str]]:
    """A ``Vec``'s fast test on its components unpacked into locals (cheaper than indexing the
    list twice per component and calling ``len``): ``(prelude lines, test, component names)``.
    A non-list or a list of another length leaves the first component ``None``, so the test
    fails at its first term and the slow check gives the precise reason."""
    lim = float(kind.limit)
    names = [f"{prefix}_{i}" for i in range(kind.n)]
    prelude = [
        f"    if type({var}) is list:",
        "        try:",
        f"            {', '.join(names)}{',' if kind.n == 1 else ''} = {var}",
        "        except ValueError:",
        f"            {names[0]} = None",
        "    else:",
        f"        {names[0]} = None",
    ]
    test = " and ".join([f"type({c}) is float" for c in names] + [f"{-lim!r} <= {c} <= {lim!r}" for c in names])
    return prelude, test, names


def _compile(spec) -> tuple:
    """Per-stream validators generated from the field table: ``check(msg)`` (in place, decode side),
    ``coerce(fields, out)`` (encode side) and ``coerce_owned(fields, out)`` (``coerce`` whose lists
    are fresh copies, for a sample handed on in process without the bytes). Each field costs one
    inlined comparison chain when valid; anything else goes to the kind's ``check``/``coerce``,
    which converts or raises. Same semantics as calling the kinds one by one (``test_wire`` fuzzes
    both), a few times faster.
    """
    slow_check, slow_coerce = [], []
    check_src = ["def check(msg):"]
    coerce_src = ["def coerce(fields, out):"]
    owned_src = ["def coerce_owned(fields, out):"]
    for i, (name, kind) in enumerate(spec.fields.items()):
        slow_check.append(kind.check)
        slow_coerce.append(kind.coerce)
        check_src.append(f"    v = msg[{name!r}]")
        coerce_src.append(f"    v = fields[{name!r}]")
        owned_src.append(f"    v = fields[{name!r}]")
        if isinstance(kind, Vec):
            prelude, test, names = _vec_fast(kind, "v", f"c{i}")
            for src in (check_src, coerce_src, owned_src):
                src.extend(prelude)
            check_src.append(f"    if not ({test}):\n        msg[{name!r}] = _check[{i}]({name!r}, v)")
            coerce_src.append(f"    if not ({test}):\n        v = _coerce[{i}]({name!r}, v)")
            coerce_src.append(f"    out[{name!r}] = v")
            # the fast test passed: the caller's own list of floats, copied from its components
            owned_src.append(f"    if {test}:\n        out[{name!r}] = [{', '.join(names)}]")
            owned_src.append(f"    else:\n        out[{name!r}] = _coerce[{i}]({name!r}, v)")
            continue
        test = _fast_test(kind, "v")
        # a kind's slow coerce builds new lists, except TextList's (its items are immutable str)
        copy = "[:]" if isinstance(kind, TextList) else ""
        if test is None:
            check_src.append(f"    msg[{name!r}] = _check[{i}]({name!r}, v)")
            coerce_src.append(f"    out[{name!r}] = _coerce[{i}]({name!r}, v)")
            owned_src.append(f"    out[{name!r}] = _coerce[{i}]({name!r}, v){copy}")
        else:
            check_src.append(f"    if not ({test}):\n        msg[{name!r}] = _check[{i}]({name!r}, v)")
            coerce_src.append(f"    if not ({test}):\n        v = _coerce[{i}]({name!r}, v)")
            coerce_src.append(f"    out[{name!r}] = v")
            owned_src.append(f"    if not ({test}):\n        v = _coerce[{i}]({name!r}, v)")
            owned_src.append(f"    out[{name!r}] = v")
    check_src.append("    return msg")
    coerce_src.append("    return out")
    # validate(fields): validate_fields in one call: coerce_owned's body behind the dict and
    # field-count checks; anything unusual (and a stream whose lists must match) goes the long way
    validate_src = ["def validate(fields):",
                    f"    if type(fields) is not dict or len(fields) != {len(spec.fields)}{' or True' if spec.same_length else ''}:",
                    "        return _slow(fields)",
                    "    out = {}",
                    "    try:"]
    validate_src += ["    " + line if line else line for line in "\n".join(owned_src[1:]).split("\n")]
    validate_src += ["    except KeyError:  # as many fields as the spec, but other names", "        return _slow(fields)",
                     "    return out"]
    owned_src.append("    return out")
    namespace = {"_check": tuple(slow_check), "_coerce": tuple(slow_coerce)}
    source = "\n\n".join("\n".join(s) for s in (check_src, coerce_src, owned_src, validate_src))
    exec(source, namespace)  # noqa: S102 - source built above from the table
    return namespace["check"], namespace["coerce"], namespace["coerce_owned"], namespace["validate"], namespace


def _compile_copy(list_fields, nested_list_fields):
    """``copy_fields(fields)``: a copy of valid fields down to the lists (the only mutable values
    the wire produces), generated per stream (a bus makes one per extra subscriber of a sample)."""
    src = ["def copy_fields(fields):", "    out = fields.copy()"]
    src += [f"    out[{n!r}] = out[{n!r}][:]" for n in list_fields]
    src += [f"    out[{n!r}] = [x[:] for x in out[{n!r}]]" for n in nested_list_fields]
    src.append("    return out")
    namespace: dict = {}
    exec("\n".join(src), namespace)  # noqa: S102 - source built from the field table
    return namespace["copy_fields"]


def _num(x) -> str:
    if isinstance(x, float) and x.is_integer() and abs(x) < 1e15:
        x = int(x)
    return f"{x:g}" if isinstance(x, float) else str(x)


def _interval(low, high) -> str:
    if high >= _INT_MAX:
        return f">= {_num(low)}"
    return f"[{_num(low)}, {_num(high)}]"


# --------------------------------------------------------------------------- streams

@dataclass(frozen=True)
class StreamSpec:
    """One stream: its fields, who publishes it, and how the Zenoh bus should send it.

    ``priority``: ``real_time`` (express, highest priority), ``interactive`` (express, high
    priority), ``data``, ``display`` (low priority, dropped when congested). All but ``display``
    block rather than drop under congestion: the study's losses must be the ones its links are
    configured with, not whatever a starved Zenoh thread lets fall.
    """
    name: str
    publisher: str
    rate: str
    doc: str
    fields: dict
    priority: str = "data"
    same_length: tuple[str, ...] = ()
    keys: frozenset = field(init=False, repr=False, compare=False)
    check: object = field(init=False, repr=False, compare=False)
    coerce: object = field(init=False, repr=False, compare=False)
    coerce_owned: object = field(init=False, repr=False, compare=False)
    validate: object = field(init=False, repr=False, compare=False)
    list_fields: tuple = field(init=False, repr=False, compare=False)
    nested_list_fields: tuple = field(init=False, repr=False, compare=False)
    copy_fields: object = field(init=False, repr=False, compare=False)

    def __post_init__(self):
        overlap = set(self.fields) & set(HEADER_FIELDS)
        if overlap:
            raise ConfigError(self.name, f"field names clash with the header: {sorted(overlap)}")
        if self.priority not in ("real_time", "interactive", "data", "display"):
            raise ConfigError(self.name, f"unknown priority {self.priority!r}")
        # precomputed: the exact key set of a valid map, and the generated field validators
        object.__setattr__(self, "keys", frozenset(HEADER_FIELDS) | frozenset(self.fields))
        check, coerce, coerce_owned, validate, namespace = _compile(self)
        object.__setattr__(self, "check", check)
        object.__setattr__(self, "coerce", coerce)
        object.__setattr__(self, "coerce_owned", coerce_owned)
        namespace["_slow"] = lambda fields: _coerce_into(self, fields, {}, coerce_owned)
        object.__setattr__(self, "validate", validate)
        # which decoded values are lists (of lists): what a bus copies for a second subscriber
        object.__setattr__(self, "list_fields", tuple(
            n for n, k in self.fields.items() if isinstance(k, (Vec, TextList))))
        object.__setattr__(self, "nested_list_fields", tuple(
            n for n, k in self.fields.items() if isinstance(k, VecList)))
        object.__setattr__(self, "copy_fields", _compile_copy(self.list_fields, self.nested_list_fields))


POS = 5.0     # m, any coordinate of the task/robot workspace
VEL = 10.0    # m/s
FORCE = 500.0  # N, per component: a haptic device or F/T sensor beyond this is saturated or broken
LENGTH = 1e3   # m, arc length along the path
EVIDENCE = 1e6  # rewards and evidence are dimensionless but must stay bounded
ENERGY = 1e6  # J, cumulative port energies (services/common/passivity.py): ~2 W for hours stays far below

TICK_LATE_MAX_MS = 1e4  # a loop's lateness beyond 10 s is out of range (it is hung, not late)

HEADER_FIELDS = {
    "schema": Int(SCHEMA_VERSION, SCHEMA_VERSION, "-", "wire schema version"),
    "stream": Text("`<service>/<stream>`; must equal the key's last two parts"),
    "publisher": Text("service instance name (non-empty)", max_len=MAX_NAME_LEN),
    "seq": Int(0, _INT_MAX, "-", "per-publisher, per-stream counter, +1 per sample, from 0"),
    "t_ns": Int(0, _INT_MAX, "ns", "send time on the bus clock (wall clock on Zenoh, virtual on the memory bus)"),
}


def _vec2(limit, unit, doc):
    return Vec(2, limit, unit, doc)


STREAMS: dict[str, StreamSpec] = {s.name: s for s in [
    StreamSpec(
        "operator/hand_force", "operator", "1 kHz", priority="real_time",
        doc="Force the (emulated) operator's hand applies to the master handle.",
        fields={
            "force_N": _vec2(FORCE, "N", "hand force on the master, task frame [x, y]"),
            "target_m": _vec2(POS, "m", "point the operator is steering toward (on the path or around an obstacle)"),
            "subject": Int(0, 1_000_000, "-", "emulated subject index"),
        }),
    StreamSpec(
        "operator/partner_force", "operator", "1 kHz (Ha only)", priority="real_time",
        doc="Force of the expert human partner in the human-assistance condition (Ha).",
        fields={
            "force_N": _vec2(FORCE, "N", "partner force on the master, task frame [x, y]"),
            "target_m": _vec2(POS, "m", "point the partner is steering toward"),
        }),
    StreamSpec(
        "master/state", "master", "1 kHz", priority="interactive",
        doc="Full state of the admittance-type master (eqs. 8-11) and its guidance fixture, once per tick.",
        fields={
            "position_m": _vec2(POS, "m", "master tip position x_m"),
            "velocity_m_s": _vec2(VEL, "m/s", "master tip velocity"),
            "desired_position_m": _vec2(POS, "m", "closest point on the desired path (nominal task)"),
            "arc_length_m": Num(0.0, LENGTH, "m", "arc-length coordinate of desired_position_m along the path"),
            "progress_m": Num(-LENGTH, LENGTH, "m", "arc length travelled since the start, unwrapped across laps (negative if backwards)"),
            "perpendicular_error_m": Num(-POS, POS, "m", "signed perpendicular error x_perp (left of the path > 0)"),
            "hand_force_N": _vec2(FORCE, "N", "operator hand force used this tick"),
            "partner_force_N": _vec2(FORCE, "N", "expert partner force used this tick (zero unless Ha)"),
            "contact_force_N": _vec2(FORCE, "N", "delayed slave contact force as rendered to the master (with passivity_force_N)"),
            "passivity_force_N": _vec2(FORCE, "N", "the channel's passivity controller at the master: damping force, part of contact_force_N (eq. P4)"),
            "fixture_passivity_force_N": _vec2(FORCE, "N", "the fixture's passivity controller: damping force added at the master (eq. P6)"),
            "channel_energy_in_J": Num(0.0, ENERGY, "J", "energy that entered the channel at the master port, E_in,m (eq. P1)"),
            "channel_energy_out_J": Num(0.0, ENERGY, "J", "energy that left the channel at the master port, E_out,m (eq. P1)"),
            "channel_observed_J": Num(-ENERGY, ENERGY, "J", "master port observer W_m = E_in,s (received) - E_out,m (eq. P3)"),
            "channel_dissipated_J": Num(-ENERGY, ENERGY, "J", "energy taken out by the master port's controller"),
            "fixture_observed_J": Num(-ENERGY, ENERGY, "J", "guidance fixture observer W_a (eq. P6)"),
            "fixture_dissipated_J": Num(-ENERGY, ENERGY, "J", "energy taken out by the fixture's controller"),
            "stiffness_injected_J": Num(-ENERGY, ENERGY, "J", "energy the k_perp changes put in the fixture, sum (k' - k) x_perp^2 / 2"),
            "measured_force_N": _vec2(FORCE, "N", "force at the master tip f_m (eq. 8)"),
            "operator_force_perp_N": Num(-FORCE, FORCE, "N", "perpendicular operator force f_perp (eq. 12)"),
            "assistance_force_perp_N": Num(-FORCE, FORCE, "N", "perpendicular assistance force f_a_perp = -k_perp x_perp"),
            "assistance_force_N": _vec2(FORCE, "N", "assistance force in the task frame"),
            "stiffness_N_m": Num(0.0, 1e5, "N/m", "perpendicular stiffness k_perp in use (eq. 10)"),
            "on_path": Bool("outside every obstacle's arc-length zone (on the path, Sec. 5.2)"),
            "tick_late_ms": Num(0.0, TICK_LATE_MAX_MS, "ms", "how late this tick ran after its deadline"),
            "feedback_holding": Bool("no fresh slave feedback for feedback_timeout_periods beyond the feedback link's jitter: contact is faded out and not rendered"),
            "assist_holding": Bool("no fresh assist state for assist_timeout_periods: k_perp is held at its last value"),
        }),
    StreamSpec(
        "master/command", "master", "1 kHz", priority="real_time",
        doc="Position command to the slave (travels the delayed `command` link).",
        fields={
            "position_m": _vec2(POS, "m", "commanded slave tip position"),
            "velocity_m_s": _vec2(VEL, "m/s", "commanded slave tip velocity"),
            "energy_in_J": Num(0.0, ENERGY, "J", "energy that entered the channel at the master port so far, E_in,m (eq. P2)"),
        }),
    StreamSpec(
        "slave/feedback", "slave", "physics rate", priority="real_time",
        doc="Slave tip state and contact force (delayed `feedback` link to the master, `video` link to the operator).",
        fields={
            "position_m": _vec2(POS, "m", "slave tip position"),
            "velocity_m_s": _vec2(VEL, "m/s", "slave tip velocity"),
            "contact_force_N": _vec2(FORCE, "N", "tip contact force with the environment"),
            "command_seq": Int(-1, _INT_MAX, "-", "seq of the last master/command applied (-1: none yet)"),
            "command_t_ns": Int(0, _INT_MAX, "ns", "t_ns of that command (0: none yet)"),
            "tracking_error_m": Num(0.0, POS, "m", "distance between the commanded and the actual tip position"),
            "energy_in_J": Num(0.0, ENERGY, "J", "energy that entered the channel at the slave port so far, E_in,s (eq. P3)"),
            "energy_out_J": Num(0.0, ENERGY, "J", "energy that left the channel at the slave port, E_out,s (eq. P1)"),
            "channel_observed_J": Num(-ENERGY, ENERGY, "J", "slave port observer W_s = E_in,m (received) - E_out,s (eq. P2)"),
            "channel_dissipated_J": Num(-ENERGY, ENERGY, "J", "energy withheld by the slave port's controller"),
            "passivity_correction_m": _vec2(POS, "m", "the slave port's controller: displacement withheld from the command this step (eq. P5)"),
            "holding": Bool("no fresh command for command_timeout_s beyond the link's jitter: the tip is held where it was"),
        }),
    StreamSpec(
        "slave/links", "slave", "30 Hz", priority="display",
        doc="Poses of the arm's links for display (world frame).",
        same_length=("names", "positions_m", "orientations_xyzw"),
        fields={
            "names": TextList(64, "link names"),
            "positions_m": VecList(3, POS, 64, "m", "link origins [x, y, z]"),
            "orientations_xyzw": VecList(4, 1.0, 64, "-", "link orientations as unit quaternions [x, y, z, w]"),
        }),
    StreamSpec(
        "assist/state", "assist", "10 Hz (one DD step per observation window)", priority="interactive",
        doc="One step of the drift-diffusion assistance (eqs. 1-7) per observation window.",
        fields={
            "task_performance": Num(0.0, 1.0, "-", "normalized task performance T_P"),
            "interaction_performance": Num(0.0, 1.0, "-", "agreement I_P = 1 - f_i,n (eq. 13)"),
            "reward_task": Num(-EVIDENCE, EVIDENCE, "-", "r_T (eq. 2)"),
            "reward_interaction": Num(-EVIDENCE, EVIDENCE, "-", "r_I (eq. 2)"),
            "w_task": Num(-EVIDENCE, EVIDENCE, "-", "evidence w_T (eq. 4)"),
            "w_interaction": Num(-EVIDENCE, EVIDENCE, "-", "evidence w_I (eq. 4)"),
            "delta_w": Num(-EVIDENCE, EVIDENCE, "-", "delta w = w_I - w_T"),
            "p_interaction": Num(0.0, 1.0, "-", "p_I (eq. 3)"),
            "decision": Text("decision z: `T` task, `I` interaction (eq. 5)", choices=("T", "I")),
            "alpha": Num(0.0, 1.0, "-", "assistance scheduling alpha(p_I) (eq. 6)"),
            "stiffness_N_m": Num(0.0, 1e5, "N/m", "k_perp = alpha k_low + (1 - alpha) k_high (eq. 7)"),
            "window_samples": Int(0, 1_000_000, "-", "master/state samples in this observation window"),
        }),
    StreamSpec(
        "launcher/trial", "launcher", "on change", priority="interactive",
        doc="Trial control: every node starts on `run` and stops (and exits) on `stop`.",
        fields={
            "state": Text("`run` or `stop`", choices=("run", "stop")),
            "condition": Text("experimental condition", choices=CONDITIONS),
            "reason": Text("why the state changed (free text)"),
        }),
]}


def _heartbeat(service: str) -> StreamSpec:
    return StreamSpec(
        f"{service}/heartbeat", service, "20 Hz (`[liveness] heartbeat_hz`)", priority="interactive",
        doc="The service's loop is running: a timer of its loop sends it (`services/common/liveness.py`), so "
            "a process whose loop hangs falls silent though its presence token stays.",
        fields={"tick_late_ms": Num(0.0, TICK_LATE_MAX_MS, "ms", "how late this beat ran after its deadline (the loop's lag)"),
                "pid": Int(0, 2**31 - 1, "-", "the sender's process id (0: not known)"),
                "host": Text("the sender's boot id and PID namespace (`liveness.local_host_key`): a watcher "
                             "with the same can read its /proc/<pid> ('' : not known)", max_len=96)})


# Every service that publishes data beats; the recorder's own beat follows the end markers below.
HEARTBEAT_SERVICES: tuple[str, ...] = ("operator", "master", "slave", "assist", "recorder")
for _service in HEARTBEAT_SERVICES:
    if _service != "recorder":
        STREAMS[f"{_service}/heartbeat"] = _heartbeat(_service)

# The data streams, before the end-of-stream markers are added to STREAMS below.
DATA_STREAMS: tuple[str, ...] = tuple(STREAMS)


def end_stream(stream: str) -> str:
    """The end-of-stream marker stream of ``stream``'s service: ``master/state`` -> ``master/end``."""
    return f"{STREAMS[stream].publisher}/end"


# One end-of-stream stream per publishing service, under that service's own keys (so the secure
# profile's per-identity access control covers it unchanged). A consumer that falls behind (the
# recorder) learns from it how many samples are still in flight, and waits for exactly those
# instead of guessing from a quiet spell, which a starved process mistakes for the end.
END_STREAMS: tuple[str, ...] = tuple(sorted({f"{STREAMS[s].publisher}/end" for s in DATA_STREAMS}))
for _name in END_STREAMS:
    STREAMS[_name] = StreamSpec(
        _name, _name.split("/")[0], "once per stream, after its last sample", priority="data",
        doc="End of stream: sent once per stream a publisher published, after the stream's last sample, "
            "when the publisher stops (`services/common/bus.py` `Bus.publish_ends`).",
        fields={
            "of_stream": Text("the stream that ended",
                              choices=tuple(s for s in DATA_STREAMS if STREAMS[s].publisher == _name.split("/")[0])),
            "sent": Int(0, _INT_MAX, "-", "samples the publisher sent on it (its last seq + 1)"),
            "streams": Int(1, 64, "-", "how many end markers this publisher sends (one per stream it published)"),
        })
del _name

# The recorder's answer to a publisher's end markers: it holds every sample they counted. A
# publisher keeps its session open until then, because closing a Zenoh session discards what is
# still queued for a subscriber that is behind (a CPU-starved recorder lost the tail of streams so).
STREAMS["recorder/ack"] = StreamSpec(
    "recorder/ack", "recorder", "once per publisher, after its end markers", priority="interactive",
    doc="The recorder holds every sample a publisher's end markers counted: the publisher may close its session.",
    fields={
        "of_publisher": Text("the publisher whose streams are complete", max_len=MAX_NAME_LEN),
        "recorded": Int(0, _INT_MAX, "-", "samples of that publisher recorded, all its streams"),
    })

# Not a data stream: the recorder does not count what it records of itself (no end marker, no ack)
STREAMS["recorder/heartbeat"] = _heartbeat("recorder")
del _service


def heartbeat_stream(service: str) -> str | None:
    """``<service>/heartbeat`` if ``service`` beats, else None."""
    name = f"{service}/heartbeat"
    return name if name in STREAMS else None


# --------------------------------------------------------------------------- keys

_FORBIDDEN = set("/*$#?") | {" "}


def check_name(kind: str, name) -> str:
    """A session or service name usable as one key chunk: non-empty, no ``/ * $ # ?`` or spaces."""
    if not isinstance(name, str) or not name or len(name) > MAX_NAME_LEN:
        raise ConfigError(kind, f"must be a non-empty string of <= {MAX_NAME_LEN} chars, got {name!r}")
    bad = sorted(set(name) & _FORBIDDEN)
    if bad:
        raise ConfigError(kind, f"{name!r} must not contain {''.join(bad)!r}")
    return name


def key(session: str, stream: str) -> str:
    """``ddteleop/<session>/<service>/<stream>``."""
    check_name("session", session)
    if stream not in STREAMS:
        raise ConfigError("stream", f"unknown stream {stream!r} (known: {', '.join(STREAMS)})")
    return f"{KEY_PREFIX}/{session}/{stream}"


def presence_key(session: str, service: str) -> str:
    """Liveliness token key ``ddteleop/<session>/presence/<service>``; ``service='*'`` matches all."""
    check_name("session", session)
    if service != "*":
        check_name("service", service)
    return f"{KEY_PREFIX}/{session}/presence/{service}"


# --------------------------------------------------------------------------- codec


def encode(stream: str, header: dict, fields: dict) -> bytes:
    """Validate ``header`` + ``fields`` against ``stream``'s spec and pack them.

    ``header`` holds ``publisher``, ``seq``, ``t_ns`` (``schema`` and ``stream`` are filled in).
    Vectors may be numpy arrays or tuples; they go on the wire as lists of floats.
    """
    spec = STREAMS.get(stream)
    if spec is None:
        raise WireError("stream_mismatch", f"unknown stream {stream!r}")
    publisher = check_publisher(_to_python(header.get("publisher")))
    seq = HEADER_FIELDS["seq"].coerce("seq", header.get("seq"))
    t_ns = HEADER_FIELDS["t_ns"].coerce("t_ns", header.get("t_ns"))
    return encode_fields(spec, publisher, seq, t_ns, fields)


def encode_fields(spec: StreamSpec, publisher: str, seq: int, t_ns: int, fields: dict) -> bytes:
    """``encode`` for a caller whose header is valid by construction (the buses' publishers:
    checked name, own counter, own clock); the fields are validated all the same."""
    msg = {"schema": SCHEMA_VERSION, "stream": spec.name, "publisher": publisher, "seq": seq, "t_ns": t_ns}
    _coerce_into(spec, fields, msg, spec.coerce)
    payload = _packer().pack(msg)
    if len(payload) > MAX_PAYLOAD_BYTES:
        raise WireError("too_large", f"{len(payload)} bytes > {MAX_PAYLOAD_BYTES}")
    return payload


def validate_fields(spec: StreamSpec, fields: dict) -> dict:
    """The fields exactly as ``decode`` would return them after ``encode_fields`` (same checks,
    same ``WireError``; ints widened, numpy and tuples converted, every list a fresh copy), without
    the bytes: for a bus that hands samples on inside one process.

    Equal to the round trip because every value that passes the encode-side checks packs and
    unpacks to itself (finite floats, bounded ints, bools, short strings, short lists) and passes the
    decode-side checks unchanged; the payload size limit cannot be reached by valid fields of any
    stream (``tests/test_wire.py`` checks both on every stream).
    """
    return spec.validate(fields)  # generated: _coerce_into(spec, fields, {}, spec.coerce_owned) in one call


def _coerce_into(spec: StreamSpec, fields: dict, out: dict, coerce) -> dict:
    if not isinstance(fields, dict):
        raise WireError("not_map", f"fields must be a dict, got {type(fields).__name__}")
    known = spec.fields
    if len(fields) != len(known):
        for name in fields:
            if name not in known:
                raise WireError("unknown_field", f"{spec.name}.{name}")
        missing = [name for name in known if name not in fields]
        raise WireError("missing_field", f"{spec.name}: {', '.join(missing)}")
    try:
        coerce(fields, out)
    except KeyError:  # as many fields as the spec, but other names
        unknown = sorted(set(fields) - set(known))
        raise WireError("unknown_field", f"{spec.name}: {', '.join(unknown)}") from None
    if spec.same_length:
        _check_lengths(spec, out)
    return out


_local = threading.local()


def _packer() -> msgpack.Packer:
    """A Packer per thread (reusing one saves a third of the packing time; it is not thread-safe)."""
    try:
        return _local.packer
    except AttributeError:
        _local.packer = msgpack.Packer(use_bin_type=True, autoreset=True)
        return _local.packer


def decode(expected_stream: str | None, payload) -> tuple[dict, dict]:
    """``payload`` bytes -> ``(header, fields)``, or ``WireError``.

    ``expected_stream`` is the stream of the key the payload arrived on; ``None`` accepts any known
    stream (for tools that listen to everything).
    """
    stream, publisher, seq, t_ns, fields = decode_sample(expected_stream, payload)
    header = {"schema": SCHEMA_VERSION, "stream": stream, "publisher": publisher, "seq": seq, "t_ns": t_ns}
    return header, fields


def peek_publisher(payload) -> str | None:
    """The ``publisher`` of a payload, read without decoding the rest (a bus refuses a known
    stranger's samples for about a fifth of a decode's cost), or ``None`` if it cannot be read
    that far: such a payload is left to ``decode_sample`` to refuse with its reason."""
    if len(payload) > MAX_PAYLOAD_BYTES:
        return None
    unpacker = msgpack.Unpacker(max_buffer_size=len(payload) or 1, **_UNPACK_LIMITS)
    try:
        unpacker.feed(payload)
        for _ in range(min(unpacker.read_map_header(), _PEEK_KEYS_MAX)):
            if unpacker.unpack() == "publisher":
                publisher = unpacker.unpack()
                return publisher if type(publisher) is str else None
            unpacker.skip()
    except (ValueError, TypeError, msgpack.UnpackException, msgpack.OutOfData):
        return None
    return None


# the header's keys come first from every encoder here (encode_fields); a payload that puts them
# further than this is decoded in full instead
_PEEK_KEYS_MAX = 8


def decode_sample(expected_stream: str | None, payload) -> tuple[str, str, int, int, dict]:
    """``decode`` as the buses use it: ``(stream, publisher, seq, t_ns, fields)``, no header dict."""
    if len(payload) > MAX_PAYLOAD_BYTES:
        raise WireError("too_large", f"{len(payload)} bytes > {MAX_PAYLOAD_BYTES}")
    try:
        msg = msgpack.unpackb(payload, **_UNPACK_LIMITS)
    except (ValueError, TypeError, msgpack.UnpackException) as exc:
        raise WireError("not_msgpack", str(exc) or type(exc).__name__) from None
    if type(msg) is not dict:
        raise WireError("not_map", f"top level is {type(msg).__name__}")
    schema = msg.get("schema")
    if schema != SCHEMA_VERSION or not _is_int(schema):
        raise WireError("schema_version", f"expected {SCHEMA_VERSION}, got {_show(schema)}")
    stream = msg.get("stream")
    if stream is None:
        raise WireError("missing_field", "stream")
    if expected_stream is None:
        if type(stream) is not str or stream not in STREAMS:
            raise WireError("stream_mismatch", f"unknown stream {_show(stream)}")
    elif stream != expected_stream:
        raise WireError("stream_mismatch", f"expected {expected_stream!r}, got {_show(stream)}")
    spec = STREAMS[stream]
    if msg.keys() != spec.keys:
        missing = spec.keys - msg.keys()
        if missing:
            raise WireError("missing_field", f"{stream}: {', '.join(sorted(missing))}")
        raise WireError("unknown_field", f"{stream}: {', '.join(sorted(msg.keys() - spec.keys))}")
    publisher = msg.pop("publisher")
    if type(publisher) is not str or not 0 < len(publisher) <= MAX_NAME_LEN:
        publisher = check_publisher(publisher)
    seq = _header_int("seq", msg.pop("seq"))
    t_ns = _header_int("t_ns", msg.pop("t_ns"))
    del msg["schema"], msg["stream"]
    spec.check(msg)
    if spec.same_length:
        _check_lengths(spec, msg)
    return stream, publisher, seq, t_ns, msg


def _header_int(name: str, v) -> int:
    if type(v) is int and 0 <= v <= _INT_MAX:
        return v
    return HEADER_FIELDS[name].check(name, v)


def check_publisher(v) -> str:
    """A header's ``publisher``: a str of 1..MAX_NAME_LEN chars, or ``WireError``."""
    if type(v) is not str:
        raise WireError("type", f"publisher: expected a str, got {type(v).__name__}")
    if not 0 < len(v) <= MAX_NAME_LEN:
        raise WireError("shape", f"publisher: must be 1..{MAX_NAME_LEN} chars")
    return v


def _check_lengths(spec: StreamSpec, msg: dict) -> None:
    if spec.same_length:
        lengths = {name: len(msg[name]) for name in spec.same_length}
        if len(set(lengths.values())) > 1:
            raise WireError("shape", f"{spec.name}: lengths differ {lengths}")


def example(stream: str) -> dict:
    """Valid fields for ``stream`` (zeros, or the low end of each range): a template for tests and tools."""
    out = {}
    for name, kind in STREAMS[stream].fields.items():
        if isinstance(kind, Num):
            out[name] = min(max(0.0, kind.low), kind.high)
        elif isinstance(kind, Int):
            out[name] = min(max(0, kind.low), kind.high)
        elif isinstance(kind, Bool):
            out[name] = False
        elif isinstance(kind, Text):
            out[name] = kind.choices[0] if kind.choices else ""
        elif isinstance(kind, Vec):
            out[name] = [0.0] * kind.n
        elif isinstance(kind, (VecList, TextList)):
            out[name] = []
        else:  # a new kind must say what a valid value is
            raise TypeError(f"no example for {type(kind).__name__}")
    return out


# --------------------------------------------------------------------------- docs


def wire_markdown() -> str:
    """The text of ``docs/wire.md``, generated from ``STREAMS``."""
    out = [
        "# Wire schema v1",
        "",
        "Generated from `services/common/wire.py` by `python -m services.common.wire > docs/wire.md`",
        "(or `ddteleop schema`); `tests/test_wire.py` fails when this file is stale. Do not edit by hand.",
        "",
        "Any program can stand in for a service (a real haptic device for the master, a logger, a",
        "replay tool) by publishing or subscribing these samples on Zenoh. `ddteleop schema --json`",
        "writes the same schema as JSON Schema (draft 2020-12, `services/common/wire_schema.py`) for",
        "clients in other languages; what JSON Schema cannot say (finite floats, the payload and UTF-8",
        "byte limits, lists of one length) is said in it and checked by the decoder.",
        "",
        "## Keys",
        "",
        f"- Samples: `{KEY_PREFIX}/<session>/<service>/<stream>`, e.g. `{KEY_PREFIX}/trial01/master/state`.",
        f"- Presence (Zenoh liveliness tokens): `{KEY_PREFIX}/<session>/presence/<service>`.",
        "- `<session>` and `<service>` are non-empty, at most "
        f"{MAX_NAME_LEN} characters, without `/ * $ # ?` or spaces.",
        "- End of stream: when a publisher stops, after its last sample it sends one `<service>/end`",
        "  sample per stream it published (`of_stream`, `sent` = its last seq + 1, `streams` = how many",
        "  such markers it sends). A consumer that falls behind (the recorder) waits for exactly that many;",
        "  a stand-in that sends none is waited for until its presence token goes, or at most the",
        "  recorder's `drain_max_s`. Once the recorder holds them all it answers `recorder/ack`",
        "  (`of_publisher`), and only then does the publisher close its session (closing a Zenoh session",
        "  discards what is still queued for a subscriber that is behind); it waits at most 5 s.",
        "",
        "## Encoding",
        "",
        "- One sample = one Zenoh payload = one msgpack **map** with string keys.",
        "- Strings are msgpack `str` (UTF-8); no `bin`, no `ext` types (msgpack timestamps included).",
        f"- Payload at most {MAX_PAYLOAD_BYTES} bytes; strings at most {MAX_TEXT_LEN} bytes; arrays and maps at most 64 entries.",
        "- `float` fields must be finite (no NaN/inf); an integer is accepted where a float is expected.",
        "  `int` fields must be msgpack integers; booleans are not integers and integers are not booleans.",
        "- `vecN` is an array of exactly N numbers (finite); ranges of vectors apply per component.",
        "- Vectors are in the horizontal plane `[x, y]` of the task frame unless stated otherwise.",
        "- The map holds exactly the header fields plus the stream's fields: a missing or an extra",
        "  field rejects the sample.",
        "",
        "## Header (every sample)",
        "",
    ]
    out += _field_table(HEADER_FIELDS)
    out += [
        "",
        "## Rejections",
        "",
        "A sample that fails decoding is dropped by the receiving bus, counted per stream under one of",
        "these reasons (`bus.counters()['dropped'][stream][reason]`) and logged (rate-limited); no node",
        "ever sees it:",
        "",
        "| reason | meaning |",
        "|---|---|",
    ]
    meanings = {
        "too_large": f"payload longer than {MAX_PAYLOAD_BYTES} bytes",
        "not_msgpack": "not decodable msgpack (also: bin/ext types, over-long strings/arrays, trailing bytes)",
        "not_map": "top level is not a map",
        "schema_version": f"`schema` missing or not {SCHEMA_VERSION}",
        "stream_mismatch": "`stream` differs from the key the sample arrived on",
        "missing_field": "a header or stream field is absent",
        "unknown_field": "a field the stream does not define",
        "type": "wrong type (e.g. a bool for an int, a str for a number)",
        "shape": "wrong vector length, too many items, lists of different lengths, string too long",
        "non_finite": "NaN or infinity",
        "range": "outside the documented range or choices",
    }
    out += [f"| `{r}` | {meanings[r]} |" for r in REASONS]
    out += [
        "",
        "A valid sample is then held to its sequence: per publisher and stream, one whose `seq` is not",
        "above the last one accepted (a duplicate, a replay, a reordering) is dropped as `stale_seq`;",
        "`seq` 0 again is accepted as the publisher starting over (`bus.counters()['restarts']`); every",
        "publisher heard on a stream is listed (`bus.counters()['publishers']`), and a second one is logged.",
        "",
        "## Standing in for a service",
        "",
        "- Open a Zenoh session in `client` mode to the router (default `tcp/127.0.0.1:7447`), multicast",
        "  scouting off.",
        "- Declare your subscribers first, then the liveliness token `ddteleop/<session>/presence/<service>`:",
        "  the launcher starts the trial once every service's token is there.",
        "- Publish each stream on its key with `seq` counting from 0 and `t_ns = time.time_ns()` (the",
        "  services compare `t_ns` with their own clock: same host, or clocks synchronised by PTP).",
        "- QoS (column below): `real_time` = express, priority REAL_TIME; `interactive` = express,",
        "  INTERACTIVE_HIGH; `data` = DATA; all three congestion control BLOCK. `display` = DATA_LOW, DROP.",
        "- Start on `launcher/trial` `state = \"run\"`, stop (and exit) on `state = \"stop\"`.",
        "- The emulated delay, jitter and loss of the `command`, `feedback` and `video` links are applied",
        "  by the *receiving* bus; a stand-in publishes at its own rate, undelayed.",
        "",
        "```python",
        "import time, msgpack, zenoh",
        "conf = zenoh.Config()",
        "conf.insert_json5(\"mode\", '\"client\"')",
        "conf.insert_json5(\"connect/endpoints\", '[\"tcp/127.0.0.1:7447\"]')",
        "conf.insert_json5(\"scouting/multicast/enabled\", \"false\")",
        "session = zenoh.open(conf)",
        "pub = session.declare_publisher(\"ddteleop/trial01/operator/hand_force\", express=True,",
        "                                priority=zenoh.Priority.REAL_TIME)",
        "token = session.liveliness().declare_token(\"ddteleop/trial01/presence/operator\")",
        "pub.put(msgpack.packb({\"schema\": 1, \"stream\": \"operator/hand_force\", \"publisher\": \"my-device\",",
        "                      \"seq\": 0, \"t_ns\": time.time_ns(), \"force_N\": [1.5, -0.2],",
        "                      \"target_m\": [0.1, 0.05], \"subject\": 0}))",
        "session.close()",
        "```",
    ]
    out += ["", "## Streams", ""]
    out += ["| stream | publisher | rate | Zenoh QoS |", "|---|---|---|---|"]
    out += [f"| `{s.name}` | {s.publisher} | {s.rate} | {s.priority} |" for s in STREAMS.values()]
    for spec in STREAMS.values():
        out += ["", f"### `{spec.name}`", "", spec.doc, ""]
        out += _field_table(spec.fields)
        if spec.same_length:
            out += ["", "Fields " + ", ".join(f"`{n}`" for n in spec.same_length) + " have the same length."]
    return "\n".join(out) + "\n"


def _field_table(fields: dict) -> list[str]:
    rows = ["| field | type | unit | range | meaning |", "|---|---|---|---|---|"]
    for name, kind in fields.items():
        type_, range_ = kind.describe()
        rows.append(f"| `{name}` | {type_} | {kind.unit} | {range_} | {kind.doc} |")
    return rows


if __name__ == "__main__":
    print(wire_markdown(), end="")
