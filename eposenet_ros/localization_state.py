"""Whether the localizer is localized now, from the gate's verdicts on recent frames (no ROS imports).

Nav2 users ask for one clear signal instead of watching the poses: the node is
localized once ``threshold`` of the last ``window`` frames passed the confidence
gate, and lost again only once ``threshold`` of the last ``window`` failed it, or
no frame arrived for ``timeout_s``. Between the two the state holds, so one
frame, good or bad, never flips it (docs/node.md, "Localized state").
"""
from __future__ import annotations

from collections import deque
from typing import Deque, Optional


class LocalizationState:
    """Localized or lost, with hysteresis: ``threshold`` of the last ``window`` gate verdicts switch it."""

    def __init__(self, window: int, threshold: int, timeout_s: float = 0.0):
        if not 1 <= threshold <= window:
            raise ValueError(f"the localized threshold ({threshold}) must be within 1..window ({window})")
        if 2 * threshold <= window:
            raise ValueError(f"the localized threshold ({threshold}) must be more than half the window ({window}): "
                             "else passes and failures could both reach it")
        self.window, self.threshold, self.timeout_s = window, threshold, float(timeout_s)
        self.recent: Deque[bool] = deque(maxlen=window)
        self.localized = False
        self.last_frame_s: Optional[float] = None

    def update(self, passed: bool, now_s: float) -> bool:
        """Record one frame's verdict at monotonic time ``now_s``; true when the state changed."""
        before = self.localized
        self.check_timeout(now_s)
        self.recent.append(bool(passed))
        self.last_frame_s = now_s
        passes = sum(self.recent)
        if not self.localized and passes >= self.threshold:
            self.localized = True
        elif self.localized and len(self.recent) - passes >= self.threshold:
            self.localized = False
        return self.localized != before

    def check_timeout(self, now_s: float) -> bool:
        """After no frame for ``timeout_s`` (0: never), lose the state and the verdicts before the gap, which
        say nothing about now; true when the state changed."""
        if not (self.timeout_s > 0 and self.last_frame_s is not None and now_s - self.last_frame_s > self.timeout_s):
            return False
        changed, self.localized = self.localized, False
        self.recent.clear()
        return changed

    def reset(self) -> bool:
        """Lost, with no verdicts kept (a node that stops answering frames); true when the state changed."""
        changed, self.localized = self.localized, False
        self.recent.clear()
        return changed

    def describe(self) -> str:
        """One phrase for /diagnostics: the state and the verdicts behind it."""
        passes = sum(self.recent)
        return (f"{'localized' if self.localized else 'not localized'} ({passes} of the last {len(self.recent)} "
                f"frames passed the gate; {self.threshold} of {self.window} switch it)")
