"""Nothing lost, as an invariant: where every sample each service sent went.

Per data stream, summed over the publishers that are the trial's own services (the conductor's
``launcher`` included), from each publisher's own count (its bus's ``sent``) and what the recorder
received of it (``RecorderNode.stream_stats``):

    sent = recorded + before_recorder + congestion_dropped + inbox_full + unexplained

- ``before_recorder``: the seqs below the first one the recorder received of that publisher, sent
  before the recorder's subscription had reached it (the operator publishes before the trial runs);
  a publisher of which it received nothing counts as lost, not as early;
- ``congestion_dropped``: gaps after the first sample on a ``display``-priority stream, the one
  kind Zenoh is told to drop under congestion (``wire.StreamSpec.priority``);
- ``inbox_full``: samples the recorder's own bus dropped because its inbox was at its bound
  (``services/common/zenoh_bus.py`` ``INBOX_MAX``), up to what the other terms leave unexplained:
  the count is per stream and also holds a stranger's samples, so it explains at most the gaps.
  Explained, but not recorded: on a stream other than ``display`` ones it fails the trial too;
- ``unexplained``: the rest (a gap in a lossless stream, a tail the recorder never received, a
  duplicate), which must be 0: ``failure()`` says so and the conductor fails the trial.

Reported beside it, outside the sum (they are losses of other receivers, or samples no service
sent): ``lost_on_link``, the injected loss of each delayed link as its subscribers suffered it
(the recorder's view through the same link, ``link_gaps``), and ``rejected``, samples on the stream's
key the recorder's decoder refused, by reason (a stranger's or a broken stand-in's), and
``dropped_by``, what each other service's bus did not hand on, by service and reason (its bounded
inbox or delay lines, stale seqs, a second publisher's samples, invalid payloads).
"""

from __future__ import annotations

from services.common import wire
from services.common.bus import INBOX_FULL


def accounting(node_summaries: dict, conductor_counters: dict | None = None, recorder: str = "recorder") -> dict:
    """``{"checked": bool, "streams": {stream: {...}}, "unexplained": total}`` from the services'
    summaries (``metrics.json`` ``services``) and the conductor's bus counters; ``checked`` is False
    (with ``why``) when there is no recorder summary to hold the counts against."""
    rec = (node_summaries.get(recorder) or {}).get("node") or {}
    seen = rec.get("streams")
    if seen is None:
        return {"checked": False, "why": f"no {recorder} summary with per-publisher counts", "streams": {},
                "unexplained": 0}
    sent_by: dict[str, dict[str, int]] = {}  # stream -> publisher -> sent
    for name, summary in node_summaries.items():
        if name == recorder or not isinstance(summary, dict):
            continue
        for stream, n in ((summary.get("bus") or {}).get("sent") or {}).items():
            sent_by.setdefault(stream, {})[summary.get("service", name)] = n
    for stream, n in ((conductor_counters or {}).get("sent") or {}).items():
        sent_by.setdefault(stream, {})[wire.STREAMS[stream].publisher] = n
    dropped_by: dict[str, dict[str, dict[str, int]]] = {}  # stream -> service -> reason -> n
    for name, summary in node_summaries.items():
        if name == recorder or not isinstance(summary, dict):
            continue
        for stream, per in ((summary.get("bus") or {}).get("dropped") or {}).items():
            dropped_by.setdefault(stream, {})[summary.get("service", name)] = dict(per)
    link_gaps = rec.get("link_gaps") or {}
    rejected = (rec.get("bus_dropped") or {})
    streams, total = {}, 0
    for stream in wire.DATA_STREAMS:
        publishers = sent_by.get(stream, {})
        row = {"sent": 0, "recorded": 0, "before_recorder": 0, "congestion_dropped": 0, "inbox_full": 0,
               "unexplained": 0}
        display = wire.STREAMS[stream].priority == "display"
        for publisher, sent in publishers.items():
            got = (seen.get(stream) or {}).get(publisher) or {}
            received = got.get("received", 0)
            first = got.get("first_seq")
            # nothing received at all is a loss, not a late subscription: the recorder is up
            # before the trial runs, and every stream published during it
            before = 0 if first is None else min(first, sent)
            within = got.get("missing_within", 0) if display else 0
            row["sent"] += sent
            row["recorded"] += received
            row["before_recorder"] += before
            row["congestion_dropped"] += within
            row["unexplained"] += sent - received - before - within
        full = (rejected.get(stream) or {}).get(INBOX_FULL, 0)
        if full and row["unexplained"] > 0:
            row["inbox_full"] = min(full, row["unexplained"])
            row["unexplained"] -= row["inbox_full"]
        lost = {link: per[stream]["missing"] for link, per in link_gaps.items() if stream in per}
        if lost:
            row["lost_on_link"] = lost
        if rejected.get(stream):
            row["rejected"] = dict(rejected[stream])
        if dropped_by.get(stream):
            row["dropped_by"] = dropped_by[stream]
        if row["sent"] or row["recorded"] or len(row) > 6:
            streams[stream] = row
            total += abs(row["unexplained"])
    return {"checked": True, "streams": streams, "unexplained": total}


def failure(acc: dict) -> str | None:
    """A failure message when samples are unaccounted for, or when the recorder's full inbox
    dropped samples of a stream that may lose none (explained, but the recording lacks them), else
    None."""
    if not acc.get("checked"):
        return None
    why = []
    if acc.get("unexplained"):
        bad = ", ".join(f"{s} {r['unexplained']:+d}" for s, r in acc["streams"].items() if r["unexplained"])
        why.append(f"samples unaccounted for (sent - recorded - before the recorder - dropped): {bad}")
    full = ", ".join(f"{s} {r['inbox_full']}" for s, r in acc["streams"].items()
                     if r.get("inbox_full") and wire.STREAMS[s].priority != "display")
    if full:
        why.append(f"samples not recorded, dropped by the recorder's full inbox (a flood on its keys, or a "
                   f"recorder far behind): {full}")
    return "; ".join(why) or None
