"""The trainer's handler of SIGINT and SIGTERM, from before a run is recorded ``running`` to
its end: a signal is a request to stop, which the session acts on where it can (as soon as
the collector's workers are up, or between epochs).

Until the main loop arms it (``arm``) a signal is only recorded, however many come: the
session acts on the first once the collector stands. Armed, it keeps the contract of
TorchRL's ``StopOnSignal``: the first signal is the request, a second one raises
``KeyboardInterrupt`` so that a loop which cannot reach its next check still stops.

While the collector's worker processes start (``spawning``), SIGINT is blocked in the
trainer's main thread. A process inherits the blocked set of the thread that starts it, but
not a Python handler (exec resets it), so the workers start with SIGINT blocked: the Ctrl-C of
a terminal, which reaches the whole process group, stays pending in them for good and never
raises there, while in the trainer it is delivered to the handler (through another thread,
or when the block ends) and recorded. SIGTERM is left unblocked, so a worker can still be
terminated. multiprocessing's resource tracker is started first: starting it unblocks the
signals of the thread that starts it.
"""

from __future__ import annotations

import signal
from collections.abc import Iterator
from contextlib import contextmanager

SIGNALS = (signal.SIGINT, signal.SIGTERM)


class StopRequests:
    """A recording handler of ``SIGNALS``: ``signal_name`` is the first signal's name
    (``requested`` once one came). Install with :meth:`install`, give the previous handlers
    back with :meth:`restore`."""

    def __init__(self) -> None:
        self.signal_name: str | None = None
        self.armed = False
        self._previous: dict[int, object] = {}

    @property
    def requested(self) -> bool:
        return self.signal_name is not None

    def __call__(self, signum: int, frame) -> None:
        name = signal.Signals(signum).name
        if self.signal_name is not None and self.armed:
            raise KeyboardInterrupt(f"Received {name} twice; interrupting.")
        self.signal_name = self.signal_name or name

    def install(self) -> StopRequests:
        for signum in SIGNALS:
            self._previous[signum] = signal.signal(signum, self)
        return self

    def restore(self) -> None:
        """The handlers in place before :meth:`install` back (once)."""
        for signum, handler in self._previous.items():
            signal.signal(signum, signal.SIG_DFL if handler is None else handler)
        self._previous.clear()

    def arm(self) -> StopRequests:
        """From now on a second signal raises ``KeyboardInterrupt``."""
        self.armed = True
        return self


@contextmanager
def signals_ignored() -> Iterator[None]:
    """``SIGNALS`` ignored inside (while a stopped run writes its last checkpoint and state),
    the handlers restored after."""
    previous = {signum: signal.signal(signum, signal.SIG_IGN) for signum in SIGNALS}
    try:
        yield
    finally:
        for signum, handler in previous.items():
            signal.signal(signum, handler)


@contextmanager
def spawning() -> Iterator[None]:
    """Around starting worker processes: SIGINT blocked in this thread (so in the processes
    it starts), the previous blocked set back after (a SIGINT that came meanwhile is then
    handled)."""
    from multiprocessing import resource_tracker

    resource_tracker.ensure_running()
    previous = signal.pthread_sigmask(signal.SIG_BLOCK, {signal.SIGINT})
    try:
        yield
    finally:
        signal.pthread_sigmask(signal.SIG_SETMASK, previous)
