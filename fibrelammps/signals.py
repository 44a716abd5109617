"""SIGTERM and SIGINT ask a run to stop after its current chunk, with a checkpoint."""

from __future__ import annotations

import signal
import threading


class SignalCatcher:
    """While active, SIGTERM and SIGINT only record themselves in ``caught``.

    The run loop's checkpoint writer looks at ``caught`` after every chunk. A second signal
    of the same kind restores the default (a user pressing Ctrl-C twice gets out at once).
    """

    SIGNALS = (signal.SIGTERM, signal.SIGINT)

    def __init__(self):
        self.caught: int | None = None
        self._old = {}

    def _handler(self, signum, frame):
        if self.caught == signum:
            signal.signal(signum, self._old.get(signum, signal.SIG_DFL))
            signal.raise_signal(signum)
            return
        self.caught = signum

    def __enter__(self):
        if threading.current_thread() is threading.main_thread():
            for s in self.SIGNALS:
                self._old[s] = signal.signal(s, self._handler)
        return self

    def __exit__(self, *exc):
        for s, old in self._old.items():
            signal.signal(s, old)
        self._old = {}
        return False
