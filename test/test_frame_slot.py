"""The one-frame mailbox: newest wins, replaced frames are counted, close wakes the worker."""
import threading
import time

from eposenet_ros.frame_slot import LatestFrameSlot


def test_newest_frame_replaces_the_pending_one():
    slot = LatestFrameSlot()
    for i in range(5):
        slot.put(i, time.monotonic())
    item, _ = slot.take(timeout=0)
    assert item == 4 and slot.dropped == 4
    assert slot.take(timeout=0) is None


def test_taken_frames_are_not_counted_as_dropped():
    slot = LatestFrameSlot()
    for i in range(3):
        slot.put(i, 0.0)
        assert slot.take(timeout=0)[0] == i
    assert slot.dropped == 0


def test_close_wakes_a_waiting_worker():
    slot = LatestFrameSlot()
    result = []
    worker = threading.Thread(target=lambda: result.append(slot.take(timeout=10)))
    worker.start()
    time.sleep(0.1)
    slot.close()
    worker.join(timeout=2)
    assert not worker.is_alive() and result == [None] and slot.closed
