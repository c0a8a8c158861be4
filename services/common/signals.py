"""Signal handlers for a stretch of a process's life: set on entry, the previous ones put back after.

Only the main thread may set a handler (``signal.signal`` raises elsewhere); from another thread
(a test's, a Dask worker's) nothing changes and the stretch runs as it is.
"""

from __future__ import annotations

import signal
import threading
from contextlib import contextmanager
from typing import Callable

STOP_SIGNALS = (signal.SIGINT, signal.SIGTERM)  # what stops a service, the launcher or a trial


def install(handler, signals=STOP_SIGNALS) -> Callable[[], None]:
    """``handler`` for each of ``signals`` from now on; returns ``restore()``, which puts the previous
    handlers back."""
    if threading.current_thread() is not threading.main_thread():
        return lambda: None
    old = {s: signal.signal(s, handler) for s in signals}

    def restore():
        for s, h in old.items():
            signal.signal(s, h)
    return restore


@contextmanager
def handled(handler, signals=STOP_SIGNALS):
    """``install(handler, signals)`` for the ``with`` block."""
    restore = install(handler, signals)
    try:
        yield
    finally:
        restore()
