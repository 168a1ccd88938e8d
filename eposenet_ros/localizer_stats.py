"""Counters and timing windows behind the localizer's /diagnostics (no ROS imports)."""
from __future__ import annotations

import collections
import threading
import time
from typing import Deque, Dict, List, Tuple

import numpy as np

WINDOW = 200


class LocalizerStats:
    """Thread-safe counts of received, localized, dropped and rejected frames, plus timing windows."""

    def __init__(self) -> None:
        self._lock = threading.Lock()
        self.received = 0
        self.processed = 0
        self.rejected: Dict[str, int] = collections.Counter()
        self.inference_s: Deque[float] = collections.deque(maxlen=WINDOW)
        self.latency_s: Deque[float] = collections.deque(maxlen=WINDOW)
        self._last_report = (time.monotonic(), 0, 0)
        self.gated = 0
        self.without_odometry = 0  # confident frames that could not update map -> odom
        self.sources: Dict[str, int] = collections.Counter()  # the answer each localized frame published
        self.fallbacks: Dict[str, int] = collections.Counter()  # why a frame with a map kept the refined pose
        self._trouble_reported = (0, 0)  # (rejected, gated) at the previous trouble_since_last_report

    def frame_received(self) -> None:
        with self._lock:
            self.received += 1

    def frame_rejected(self, reason: str) -> None:
        with self._lock:
            self.rejected[reason] += 1

    def frame_gated(self) -> None:
        """A localized frame above the confidence gate: published with its covariance, not as the pose."""
        with self._lock:
            self.gated += 1

    def frame_without_odometry(self) -> None:
        """A confident frame odometry had no odom -> base for: map -> odom was left as it was."""
        with self._lock:
            self.without_odometry += 1

    def frame_processed(self, inference_s: float, latency_s: float, source: str = "",
                        fallback: str = "") -> None:
        """A localized frame: its times, the answer it published (``source``) and, with a map, why the
        geometric pose was not it (``fallback``)."""
        with self._lock:
            self.processed += 1
            if source:
                self.sources[source] += 1
            if fallback:
                self.fallbacks[fallback] += 1
            self.inference_s.append(inference_s)
            self.latency_s.append(latency_s)

    def trouble_since_last_report(self) -> Tuple[int, int]:
        """Frames rejected and frames gated since the previous call: /diagnostics warns about recent trouble,
        not old."""
        with self._lock:
            totals = (sum(self.rejected.values()), self.gated)
            recent = tuple(now - then for now, then in zip(totals, self._trouble_reported))
            self._trouble_reported = totals
        return recent

    def report(self, dropped: int) -> List[Tuple[str, str]]:
        """Key/value pairs for a DiagnosticStatus; rates cover the time since the previous report."""
        now = time.monotonic()
        with self._lock:
            then, received_then, processed_then = self._last_report
            dt = max(now - then, 1e-9)
            self._last_report = (now, self.received, self.processed)
            inference = np.array(self.inference_s) * 1e3
            latency = np.array(self.latency_s) * 1e3
            values = [
                ("input_rate_hz", f"{(self.received - received_then) / dt:.2f}"),
                ("processed_rate_hz", f"{(self.processed - processed_then) / dt:.2f}"),
                ("frames_received", str(self.received)),
                ("frames_localized", str(self.processed)),
                ("frames_dropped", str(dropped)),
                ("frames_rejected", str(sum(self.rejected.values()))),
                ("frames_gated", str(self.gated)),
                ("frames_without_odometry", str(self.without_odometry)),
            ]
            values += [(f"rejected_{reason}", str(count)) for reason, count in sorted(self.rejected.items())]
            values += [(f"published_{source}", str(count)) for source, count in sorted(self.sources.items())]
            values += [(f"fallback_{reason}", str(count)) for reason, count in sorted(self.fallbacks.items())]
        for name, window in (("inference_ms", inference), ("latency_ms", latency)):
            if window.size:
                values += [(f"{name}_mean", f"{window.mean():.2f}"),
                           (f"{name}_p95", f"{np.percentile(window, 95):.2f}")]
        return values
