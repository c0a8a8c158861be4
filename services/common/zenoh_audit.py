"""The secure router's count of access-control denials, read from Zenoh's own log.

zenoh 1.10's Python wheel counts nothing it drops: its ``stats`` feature is not built (the admin
space's ``@/<zid>/router/metrics`` holds only the build's version), the low-pass filter drops
oversize samples without a word, and the access control reports its decisions only as ``trace``
events of one target, ``zenoh::net::routing::interceptor::access_control``: every decision,
allowed and denied, one line per message (``<zid> on <subject> is [un]authorized to Put
(ingress) on <key>``, or ``Using cached result: <zid> is ...`` once a key's decisions are cached),
plus, when Zenoh fills a key's cache, one line per message type for that key whether or not such
a message ever comes.

``start_audit(path)``, called before the process's first session, turns that target (and no
other) on at trace with ``zenoh.init_log_from_env_or`` (Zenoh's log goes to the process's stdout),
puts a pipe under the process's stdout, and counts in a thread the denials per certificate name,
message and flow; every line that is not the access control's goes on to the real stdout, and
Python's own prints go there directly. A cache fill's lines (the ``caching permissions for `K` ``
line and the same thread's decisions on ``K`` after it) are not counted: a denial decided while
Zenoh fills the cache is not told apart from them, so a count may fall short of the messages
denied by at most one per link and key. ``path`` gets the counts as JSON every ``WRITE_PERIOD_S``
and at ``stop()``.
"""

from __future__ import annotations

import fcntl
import json
import os
import re
import sys
import threading
import time
from pathlib import Path

TARGET = "zenoh::net::routing::interceptor::access_control"
TARGET_BYTES = TARGET.encode()
WRITE_PERIOD_S = 0.5
PIPE_BYTES = 1 << 20  # the log's backlog (~4 000 lines) before lines are lost rather than wait
DRAIN_MAX_S = 2.0  # at the stop: how long the rest of the log may take (the launcher waits 3 s)
_END = b"ddteleop zenoh_audit: end of the log"
# the message types a cache fill decides, in its order (zenoh 1.10 access_control.rs, compute_keyexpr_cache)
FILL_ORDER = (b"Query", b"Reply", b"Put", b"Delete", b"Declare/Undeclare Subscriber", b"Declare/Undeclare Queryable",
              b"Declare/Undeclare Liveliness Token", b"Liveliness Query", b"Declare Liveliness Subscriber")
FILL_WINDOW_LINES = 100  # lines of other threads a fill's may be interleaved with
_ANSI = re.compile(rb"\x1b\[[0-9;]*m")
_THREAD = re.compile(rb"ThreadId\((\d+)\)")
_DECISION = re.compile(rb"(?P<cached>Using cached result: )?(?P<zid>[0-9a-f]+)(?: on (?P<subject>\S+))? is "
                       rb"(?P<verdict>authorized|unauthorized) to (?P<message>.+?) \((?P<flow>ingress|egress)\) "
                       rb"on (?P<key>\S+)\s*$")
_CACHING = re.compile(rb"ACL \((?:ingress|egress)\): caching permissions for `(?P<key>[^`]*)`")
_CN = re.compile(rb"CertCommonName\(([^)]*)\)")


class DenialCounter:
    """Counts the denied decisions in the access control's trace lines (bytes), fed one at a time.

    A cache fill is one call on one thread: its decisions are that thread's next lines, on its key,
    in ``FILL_ORDER`` (one per subject of the link; none for a link of no subject). Most lines are
    allowed decisions, only looked at while a fill is open (rare: at a key's declaration)."""

    def __init__(self):
        self.denied: dict[str, dict[str, int]] = {}  # certificate name -> "Put (ingress)" -> n
        self.lines = 0
        self._names: dict[bytes, str] = {}  # zid -> certificate name, learnt from uncached decisions
        self._fills: dict[bytes, list] = {}  # thread -> [key, index in FILL_ORDER of its next decision, line]

    def feed(self, line: bytes) -> None:
        self.lines += 1
        if b"caching permissions" in line:
            m, t = _CACHING.search(line), _THREAD.search(line)
            if m and t:
                self._fills[t.group(1)] = [m.group("key"), 0, self.lines]
            return
        if self._fills:  # a fill's lines come at once: one still open this much later had none left
            self._fills = {k: f for k, f in self._fills.items() if self.lines - f[2] <= FILL_WINDOW_LINES}
        if not self._fills and b"unauthorized" not in line:
            return
        line = _ANSI.sub(b"", line)
        m = _DECISION.search(line)
        t = _THREAD.search(line)
        thread = t.group(1) if t else b""
        fill = self._fills.pop(thread, None)
        if m is None:
            return
        zid = m.group("zid")
        if m.group("subject"):
            cn = _CN.search(m.group("subject"))
            self._names[zid] = (cn.group(1) if cn else m.group("subject")).decode(errors="replace")
        if (fill is not None and not m.group("cached") and fill[0] == m.group("key")
                and m.group("message") == FILL_ORDER[fill[1]]):
            if fill[1] + 1 < len(FILL_ORDER):  # the fill goes on with its next message type
                self._fills[thread] = [fill[0], fill[1] + 1, fill[2]]
            return  # one of a cache fill's decisions: no message was decided
        if m.group("verdict") != b"unauthorized":
            return
        what = f"{m.group('message').decode(errors='replace')} ({m.group('flow').decode()})"
        per = self.denied.setdefault(self._names.get(zid, zid.decode()), {})
        per[what] = per.get(what, 0) + 1

    def summary(self) -> dict:
        return {"source": f"zenoh trace log, {TARGET}", "lines": self.lines,
                "denied": {name: dict(sorted(d.items())) for name, d in sorted(self.denied.items())},
                "denied_total": sum(n for d in self.denied.values() for n in d.values())}


class Audit:
    """The running audit of this process (``start_audit``)."""

    def __init__(self, path: Path, read_fd: int, out_fd: int):
        self.path, self.counter = Path(path), DenialCounter()
        self._fd, self._out_fd = read_fd, out_fd
        self._lock = threading.Lock()
        self._done = threading.Event()
        self._drained = threading.Event()
        self._reader = threading.Thread(target=self._read, name="zenoh-audit", daemon=True)
        self._writer = threading.Thread(target=self._write_every, name="zenoh-audit-write", daemon=True)
        self._reader.start()
        self._writer.start()

    def _read(self) -> None:
        rest = b""
        while True:
            chunk = os.read(self._fd, 1 << 16)
            if not chunk:
                return
            lines = (rest + chunk).split(b"\n")
            rest = lines.pop()
            passed = []
            with self._lock:
                for line in lines:
                    if TARGET_BYTES in line:
                        self.counter.feed(line)
                    elif line == _END:
                        self._drained.set()
                    else:  # Zenoh's other messages (errors, warnings): passed on
                        passed.append(line + b"\n")
            if passed:
                os.write(self._out_fd, b"".join(passed))

    def _write_every(self) -> None:
        while not self._done.wait(WRITE_PERIOD_S):
            self.write()

    def summary(self) -> dict:
        with self._lock:
            return self.counter.summary()

    def write(self) -> None:
        tmp = self.path.with_suffix(".tmp")
        tmp.write_text(json.dumps(self.summary(), indent=1))
        os.replace(tmp, self.path)  # a reader never sees half a file

    def stop(self) -> None:
        """Read what the log still holds, then write the final counts (after the session closed:
        a line of our own after Zenoh's last one marks the end)."""
        self._done.set()
        deadline = time.monotonic() + DRAIN_MAX_S
        while time.monotonic() < deadline:
            try:
                os.write(1, _END + b"\n")
                break
            except BlockingIOError:  # the pipe is full: the reader is making room
                time.sleep(0.01)
        self._drained.wait(max(0.0, deadline - time.monotonic()))
        self.write()


def start_audit(path) -> Audit:
    """Count this process's access-control denials into ``path``; before its first Zenoh session."""
    import zenoh

    path = Path(path)
    path.parent.mkdir(parents=True, exist_ok=True)
    user = os.environ.get("RUST_LOG", "")
    os.environ["RUST_LOG"] = ",".join((user or "error", f"{TARGET}=trace"))
    sys.stdout.flush()
    real_out = os.dup(1)
    read_fd, write_fd = os.pipe()
    try:
        fcntl.fcntl(write_fd, fcntl.F_SETPIPE_SZ, PIPE_BYTES)
    except (AttributeError, OSError):  # not Linux, or above /proc/sys/fs/pipe-max-size: the default
        pass
    # Zenoh writes its log in its own threads, the ones that route samples: on a full pipe a write
    # fails (the line is lost) instead of holding up the router until the count catches up
    os.set_blocking(write_fd, False)
    os.dup2(write_fd, 1)  # Zenoh's log writes to fd 1
    os.close(write_fd)
    sys.stdout = open(real_out, "w", buffering=1, closefd=False)  # Python's own prints: the real stdout
    audit = Audit(path, read_fd, real_out)
    zenoh.init_log_from_env_or("error")
    return audit
