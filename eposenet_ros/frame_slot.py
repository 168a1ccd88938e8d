"""A one-frame mailbox between the subscription callback and the inference worker.

The callback only puts the newest frame here; a frame that arrives while the
previous one still waits replaces it and counts as dropped. So the worker
always localizes the most recent image and latency cannot build up a queue.
"""
from __future__ import annotations

import threading
from typing import Any, Optional, Tuple


class LatestFrameSlot:
    """Thread-safe holder of at most one pending item, with a count of items it replaced."""

    def __init__(self) -> None:
        self._cond = threading.Condition()
        self._item: Optional[Tuple[Any, float]] = None
        self._closed = False
        self.dropped = 0

    def put(self, item: Any, received_at: float) -> None:
        """Offer a new frame; an older pending frame is discarded and counted."""
        with self._cond:
            if self._item is not None:
                self.dropped += 1
            self._item = (item, received_at)
            self._cond.notify()

    def take(self, timeout: Optional[float] = None) -> Optional[Tuple[Any, float]]:
        """Wait for a pending frame and remove it; None on timeout or after :meth:`close`."""
        with self._cond:
            if self._item is None and not self._closed:
                self._cond.wait(timeout)
            item, self._item = self._item, None
            return None if self._closed else item

    @property
    def closed(self) -> bool:
        return self._closed

    def close(self) -> None:
        """Wake the worker so it can exit."""
        with self._cond:
            self._closed = True
            self._cond.notify_all()
