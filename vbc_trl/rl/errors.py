"""The errors of collection that a recipe turns into one line and an exit code."""

from __future__ import annotations


class RayAddressError(ConnectionError):
    """``collector.ray_address`` cannot be reached, or Ray could not start."""


class CollectorWorkerError(RuntimeError):
    """A collector worker died; ``worker`` is its index, ``pid`` its process id (if known)."""

    def __init__(self, message: str, *, worker: int, pid: int | None = None) -> None:
        super().__init__(message)
        self.worker = worker
        self.pid = pid
