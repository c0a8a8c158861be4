"""Reading a trial's ``recording.rrd`` back with Rerun's own reader (``rerun.chunk.RrdReader``).

``Recording(path)`` loads the file's chunks once and answers:

- ``row_counts()``: temporal rows per entity path;
- ``stream_counts()``: samples per wire stream (rows of the stream's header entity);
- ``gaps()``: the sequence gaps the recorder logged, as dicts; ``link_gaps()``: those of the
  delayed streams as received through each link (the link's injected loss);
- ``columns(stream)``: one stream as numpy arrays (``t_ns``, ``seq``, ``publisher``, ``recv_ns`` and
  every field: numbers as float arrays, vectors as ``(n, k)`` arrays, text as object arrays), rows
  in send order; the replay command reads ``master/state`` and ``assist/state`` this way;
- ``blueprints``, ``recording_ids``, ``sessions()``, ``properties()`` (the trial's recording properties).
"""

from __future__ import annotations

from pathlib import Path

import numpy as np
import pyarrow as pa
import pyarrow.compute as pc
from rerun.chunk import RrdReader

from services.common import wire

from .batch import SEND_TIME, SEQ

GAP_FIELDS = ("stream", "publisher", "first_missing_seq", "missing", "at_start")


class Recording:
    def __init__(self, path):
        self.path = Path(path)
        if not self.path.is_file():
            raise FileNotFoundError(f"no recording at {self.path}")
        reader = RrdReader(self.path)
        self.recording_ids = [s.recording_id for s in reader.recordings()]
        self.blueprints = reader.blueprints()
        if not self.recording_ids:
            raise ValueError(f"{self.path} holds no recording")
        self._chunks: dict[str, list] = {}
        self._static: dict[str, list] = {}
        for chunk in reader.stream().to_chunks():
            entity = chunk.entity_path.lstrip("/")
            (self._static if chunk.is_static else self._chunks).setdefault(entity, []).append(chunk)

    # ------------------------------------------------------------------ counts
    def entities(self) -> list[str]:
        return sorted(set(self._chunks) | set(self._static))

    def row_counts(self, prefix: str = "") -> dict[str, int]:
        """Temporal rows per entity (static rows are not samples)."""
        return {e: sum(c.num_rows for c in chunks) for e, chunks in sorted(self._chunks.items())
                if e.startswith(prefix)}

    def properties(self, name: str = "trial") -> dict:
        """A recording property (``rr.send_property``) as ``{field: value}``, ``{}`` if absent."""
        out = {}
        for chunk in self._static.get(f"__properties/{name}", []):
            for column, values in chunk.to_record_batch().to_pydict().items():
                if column != "rerun.controls.RowId" and values and values[-1]:
                    out[column] = values[-1][0]
        return out

    def sessions(self) -> list[str]:
        return sorted({e.split("/")[1] for e in self.entities() if e.startswith(f"{wire.KEY_PREFIX}/") and e.count("/") >= 1})

    def _session(self, session: str | None) -> str:
        if session is not None:
            return session
        found = self.sessions()
        if len(found) != 1:
            raise ValueError(f"{self.path} holds sessions {found}; name one")
        return found[0]

    def stream_counts(self, session: str | None = None) -> dict[str, int]:
        """Samples per wire stream that has any (rows of ``ddteleop/<session>/<stream>``)."""
        session = self._session(session)
        counts = self.row_counts()
        out = {}
        for stream in wire.STREAMS:
            n = counts.get(f"{wire.KEY_PREFIX}/{session}/{stream}", 0)
            if n:
                out[stream] = n
        return out

    # ------------------------------------------------------------------ tables
    def table(self, entity: str) -> pa.Table | None:
        """All temporal rows of ``entity`` as one Arrow table (index and component columns)."""
        chunks = self._chunks.get(entity.lstrip("/"))
        if not chunks:
            return None
        batches = [c.to_record_batch() for c in chunks]
        names = [f.name for f in batches[0].schema if f.name != "rerun.controls.RowId"]
        tables = [pa.Table.from_batches([b.select([n for n in names if n in b.schema.names])]) for b in batches]
        return pa.concat_tables(tables, promote_options="permissive")

    def _sorted_table(self, entity: str) -> pa.Table | None:
        t = self.table(entity)
        if t is None:
            return None
        keys = [(n, "ascending") for n in (SEND_TIME, SEQ) if n in t.column_names]
        return t.sort_by(keys) if keys else t

    def gaps(self, session: str | None = None) -> list[dict]:
        """The recorder's gap events: stream, publisher, first_missing_seq, missing, at_start, t_ns."""
        session = self._session(session)
        t = self._sorted_table(f"{wire.KEY_PREFIX}/{session}/recorder/gaps")
        if t is None:
            return []
        cols = {name: _values(t.column(f"Gap:{name}")) for name in GAP_FIELDS}
        times = _times(t)
        return [{**{k: _py(cols[k][i]) for k in GAP_FIELDS}, "t_ns": int(times[i])} for i in range(t.num_rows)]

    def link_gaps(self, session: str | None = None) -> list[dict]:
        """Gaps per link (``recorder/link_gaps/<link>``): link, the ``gaps()`` keys and at_end, by link and time."""
        session = self._session(session)
        prefix = f"{wire.KEY_PREFIX}/{session}/recorder/link_gaps/"
        out = []
        for entity in sorted(e for e in self._chunks if e.startswith(prefix)):
            t = self._sorted_table(entity)
            cols = {name: _values(t.column(f"Gap:{name}")) for name in GAP_FIELDS + ("at_end",)}
            times = _times(t)
            out += [{"link": entity[len(prefix):], **{k: _py(v[i]) for k, v in cols.items()}, "t_ns": int(times[i])}
                    for i in range(t.num_rows)]
        return out

    def columns(self, stream: str, session: str | None = None) -> dict[str, np.ndarray]:
        """One stream's samples as numpy arrays, in send order (``t_ns``, ``seq``, ...)."""
        session = self._session(session)
        if stream not in wire.STREAMS:
            raise ValueError(f"unknown stream {stream!r}")
        root = f"{wire.KEY_PREFIX}/{session}/{stream}"
        header = self._sorted_table(root)
        if header is None:
            return {"t_ns": np.zeros(0, dtype=np.int64), "seq": np.zeros(0, dtype=np.int64)}
        out = {
            "t_ns": _times(header),
            "seq": np.asarray(header.column(SEQ).to_numpy(), dtype=np.int64),
            "publisher": np.asarray(_values(header.column("Header:publisher")), dtype=object),
            "recv_ns": np.asarray(_values(header.column("Header:recv_ns")), dtype=np.int64),
        }
        for name, kind in wire.STREAMS[stream].fields.items():
            t = self._sorted_table(f"{root}/{name}")
            if t is None:
                continue
            data = [n for n in t.column_names if n not in (SEND_TIME, SEQ)]
            out[name] = _field_array(t.column(data[0]), kind)
        return out


# --------------------------------------------------------------------------- arrow -> numpy
def _times(t: pa.Table) -> np.ndarray:
    col = t.column(SEND_TIME)
    return np.asarray(pc.cast(col, pa.int64()).to_numpy(zero_copy_only=False), dtype=np.int64)


def _values(col):
    """A column of one-element lists -> a list of the elements."""
    flat = pc.list_flatten(col)
    return flat.to_pylist()


def _py(v):
    return v.item() if hasattr(v, "item") else v


def _field_array(col, kind) -> np.ndarray:
    if isinstance(kind, wire.Vec):
        flat = pc.list_flatten(col).to_numpy(zero_copy_only=False)
        return np.asarray(flat, dtype=float).reshape(-1, kind.n)
    if isinstance(kind, wire.Bool):
        return pc.list_flatten(col).to_numpy(zero_copy_only=False) > 0.5
    if isinstance(kind, wire.Int):
        return np.rint(pc.list_flatten(col).to_numpy(zero_copy_only=False)).astype(np.int64)
    if isinstance(kind, wire.Num):
        return np.asarray(pc.list_flatten(col).to_numpy(zero_copy_only=False), dtype=float)
    if isinstance(kind, wire.Text):
        return np.asarray(pc.list_flatten(col).to_pylist(), dtype=object)
    if isinstance(kind, (wire.VecList, wire.TextList)):
        rows = col.to_pylist()
        out = np.empty(len(rows), dtype=object)  # one list per sample, not a 2-D array of its items
        out[:] = rows
        return out
    raise TypeError(type(kind).__name__)
