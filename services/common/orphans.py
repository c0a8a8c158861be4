"""No orphans: a child process that ends with its parent, even one killed by SIGKILL.

Its own module, importing only the standard library, so a helper process can call it first thing
without waiting for the bus and its dependencies to import.
"""

from __future__ import annotations

import ctypes
import signal

_PR_SET_PDEATHSIG = 1
try:  # looked up at import: a child between fork and exec should do as little as possible
    _prctl = ctypes.CDLL(None).prctl
except (OSError, AttributeError):  # not Linux
    _prctl = None


def die_with_parent() -> None:
    """SIGTERM to this process when its parent dies (Linux ``PR_SET_PDEATHSIG``); a no-op elsewhere.

    The launcher calls it in each child before exec; a helper process may call it first thing."""
    if _prctl is not None:
        _prctl(_PR_SET_PDEATHSIG, int(signal.SIGTERM))


def processes_matching(*needles: str, exclude: int | None = None) -> list[tuple[int, str]]:
    """Live processes whose command line holds any of ``needles`` (a trial's session, its router's
    port): what a test or a benchmark checks is gone after a trial. Zombies' command lines are empty."""
    import os
    from pathlib import Path

    out = []
    for entry in os.listdir("/proc"):
        if not entry.isdigit() or int(entry) in (os.getpid(), exclude):
            continue
        try:
            cmd = Path(f"/proc/{entry}/cmdline").read_bytes().replace(b"\0", b" ").decode(errors="replace")
        except OSError:
            continue
        if any(n in cmd for n in needles):
            out.append((int(entry), cmd))
    return out


def stop_processes(procs, sig: int = signal.SIGINT, timeout_s: float = 5.0, on_kill=None) -> None:
    """Stop ``procs`` (``subprocess.Popen``s) in order: ``sig`` to every one still running, then
    wait for all of them together at most ``timeout_s``, then SIGKILL whichever is left (a stopped
    process takes no other signal) and reap it. ``on_kill(proc)`` is told of each kill."""
    import subprocess
    import time

    procs = list(procs)
    for proc in procs:
        if proc.poll() is None:
            try:
                proc.send_signal(sig)
            except ProcessLookupError:
                pass
    deadline = time.monotonic() + timeout_s
    for proc in procs:
        try:
            proc.wait(timeout=max(0.0, deadline - time.monotonic()))
        except subprocess.TimeoutExpired:
            if on_kill is not None:
                on_kill(proc)
            proc.kill()
            proc.wait()
