"""Whether the camera's frames are of a size the middleware loses when sent best effort (no ROS imports).

Fast DDS (rmw_fastrtps, the Jazzy default) passes messages between processes on one machine through a
shared-memory segment of 512 KB per participant unless an XML profile says otherwise; larger messages sent
best effort are lost often (ros2/rmw_fastrtps#739), and a 640x480 rgb8 frame is 900 KB. The node cannot
count frames it never received, so it says so when it receives one that large (docs/node.md, "Large raw
frames over best effort").
"""
from __future__ import annotations

from typing import Optional

FASTDDS_SHM_SEGMENT_BYTES = 512 * 1024  # Fast DDS's default shared-memory segment


def large_frame_warning(frame_bytes: int, best_effort: bool, rmw: str) -> Optional[str]:
    """One line when a raw frame of ``frame_bytes`` over a ``best_effort`` subscription through ``rmw`` is of
    the size Fast DDS's default segment loses, else None."""
    if not best_effort or not rmw.startswith("rmw_fastrtps") or frame_bytes <= FASTDDS_SHM_SEGMENT_BYTES:
        return None
    return (f"raw frames of {frame_bytes / 1024:.0f} KB arrive best effort through Fast DDS, whose default "
            f"shared-memory segment is {FASTDDS_SHM_SEGMENT_BYTES // 1024} KB: many such frames are lost before "
            "the node sees them; subscribe to image/compressed, set image_qos:=reliable, or give Fast DDS a "
            "larger segment (docs/node.md, 'Large raw frames over best effort')")
