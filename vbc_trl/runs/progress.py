"""Progress of a long command (a training run's epochs, an evaluation's cycles) on stderr, in a
form that reads well where it lands: a ``tqdm`` bar when the stream is a terminal; elsewhere
(a file or a pipe: ``nohup``, a cluster job, CI) one plain line each time the count passes
another ``LINE_EVERY_FRACTION`` of its total or ``LINE_EVERY_S`` seconds have gone by since the
last line, and one at the end, never a refresh frame (``\\r``). A log then holds some twenty
progress lines per command, plus one every five minutes of a slow one.

``progress`` gives either; both take ``update(n)``, ``set_postfix(**values)`` and ``close()``
and work as context managers, so a command calls it as it would call ``tqdm.tqdm``.
``ProgressBar`` shows a training job's epochs through it."""

from __future__ import annotations

import math
import sys
import time
from collections.abc import Callable, Iterator, Mapping, Sequence
from typing import TextIO

#: A plain progress line each time the count passes another this fraction of its total.
LINE_EVERY_FRACTION = 0.05
#: ... or when this many seconds went by since the last line (the only rule without a total).
LINE_EVERY_S = 300.0


class LineSchedule:
    """When a plain progress line is due: the count ``count`` at time ``now`` (seconds, any
    monotonic clock) passes the next multiple of ``fraction`` of ``total`` (the multiples
    fixed from 0, so a total gives at most ``1 / fraction`` of them, however the count
    jumps), or ``interval_s`` went by since the last line (or since ``start``). ``initial``:
    the count already done at ``start`` (a resumed run)."""

    def __init__(self, total: int | None, *, start: float, initial: int = 0,
                 fraction: float = LINE_EVERY_FRACTION, interval_s: float = LINE_EVERY_S) -> None:
        self.step = fraction * total if total else None
        self.interval_s = float(interval_s)
        self.last_count, self.last_time = int(initial), float(start)

    def due(self, count: int, now: float) -> bool:
        """Whether a line is due at ``count`` and ``now``; if so it counts as written."""
        passed = self.step is not None and math.floor(count / self.step) > math.floor(self.last_count / self.step)
        if not passed and now - self.last_time < self.interval_s:
            return False
        self.last_count, self.last_time = int(count), float(now)
        return True


def _clock(seconds: float) -> str:
    seconds = int(seconds)
    return f"{seconds // 3600}:{seconds // 60 % 60:02d}:{seconds % 60:02d}"


class ProgressLines:
    """The plain-line form of a progress bar: ``<desc>: <n>/<total> <unit>s (<p>%), <h:mm:ss>
    elapsed[, key value, ...]`` on ``file`` when ``LineSchedule`` says a line is due, and at
    ``close`` when the count moved since the last line. ``clock``: the time in seconds."""

    def __init__(self, total: int | None = None, *, desc: str = "", unit: str = "it", initial: int = 0,
                 file: TextIO | None = None, clock: Callable[[], float] = time.monotonic) -> None:
        self.total, self.desc, self.unit = total, desc, unit
        self.n = int(initial)
        self.file = sys.stderr if file is None else file
        self.clock = clock
        self.start = clock()
        self.schedule = LineSchedule(total, start=self.start, initial=self.n)
        self.postfix: dict[str, object] = {}
        self.closed = False

    def update(self, n: int = 1) -> None:
        self.n += int(n)
        now = self.clock()
        if self.schedule.due(self.n, now):
            self._write(now)

    def set_postfix(self, refresh: bool = True, **values) -> None:
        """The values shown at the end of the next line (``refresh``: as tqdm's, ignored)."""
        self.postfix = dict(values)

    def line(self, now: float) -> str:
        unit = self.unit if self.unit.endswith("s") else f"{self.unit}s"
        done = f"{self.n:,}/{self.total:,} {unit}" if self.total else f"{self.n:,} {unit}"
        if self.total:
            done += f" ({100 * self.n / self.total:.0f}%)"
        parts = [done, f"{_clock(now - self.start)} elapsed", *(f"{k} {v}" for k, v in self.postfix.items())]
        return f"{self.desc}: {', '.join(parts)}" if self.desc else ", ".join(parts)

    def _write(self, now: float) -> None:
        print(self.line(now), file=self.file, flush=True)

    def close(self) -> None:
        """The last line, unless the last one written already shows the count (once)."""
        if self.closed:
            return
        self.closed = True
        if self.n != self.schedule.last_count:
            self._write(self.clock())

    def __enter__(self) -> ProgressLines:
        return self

    def __exit__(self, *exc) -> None:
        self.close()


def is_terminal(file: TextIO) -> bool:
    """Whether ``file`` is a terminal (a stream without ``isatty`` is not)."""
    try:
        return bool(file.isatty())
    except (AttributeError, ValueError, OSError):
        return False


def progress(total: int | None = None, *, desc: str = "", unit: str = "it", initial: int = 0,
             file: TextIO | None = None):
    """A progress bar of ``total`` (``None``: unknown) on ``file`` (default: stderr): tqdm's
    on a terminal, else ``ProgressLines``."""
    file = sys.stderr if file is None else file
    if is_terminal(file):
        import tqdm

        return tqdm.tqdm(total=total, initial=initial, desc=desc or None, unit=unit, file=file,
                         dynamic_ncols=True)
    return ProgressLines(total, desc=desc, unit=unit, initial=initial, file=file)


class ProgressBar:
    """A job's epochs ``start`` to ``epochs`` through ``progress``, named ``desc`` (the
    learner), with the last epoch's return, success rate and LR (the means over the job's
    seeds): iterate it for the epochs, ``show`` each epoch's metrics at its end."""

    def __init__(self, start: int, epochs: int, desc: str, file: TextIO | None = None) -> None:
        self.start, self.epochs = int(start), int(epochs)
        self.bar = progress(self.epochs, initial=self.start, desc=desc, unit="epoch", file=file)

    def __iter__(self) -> Iterator[int]:
        try:
            for epoch in range(self.start, self.epochs):
                yield epoch
                self.bar.update(1)
        finally:
            self.bar.close()

    def show(self, metrics: Sequence[Mapping]) -> None:
        def mean(key: str) -> float:
            values = [float(m[key]) for m in metrics if math.isfinite(float(m[key]))]
            return sum(values) / len(values) if values else math.nan

        self.bar.set_postfix(ret=f"{mean('train/return'):.2f}", success=f"{mean('train/success_rate'):.2f}",
                             lr=f"{float(metrics[0]['train/lr']):.3g}")
