"""When the node warns that the camera's raw frames are of a size Fast DDS loses best effort."""
from eposenet_ros.frame_transport import FASTDDS_SHM_SEGMENT_BYTES, large_frame_warning

VGA_RGB8 = 640 * 480 * 3


def test_only_large_raw_frames_best_effort_through_fast_dds_are_warned_about():
    warning = large_frame_warning(VGA_RGB8, True, "rmw_fastrtps_cpp")
    assert warning is not None and "900 KB" in warning and "512 KB" in warning and "\n" not in warning
    assert large_frame_warning(320 * 240 * 3, True, "rmw_fastrtps_cpp") is None  # 225 KB fits the segment
    assert large_frame_warning(FASTDDS_SHM_SEGMENT_BYTES, True, "rmw_fastrtps_cpp") is None
    assert large_frame_warning(VGA_RGB8, False, "rmw_fastrtps_cpp") is None  # reliable retransmits
    assert large_frame_warning(VGA_RGB8, True, "rmw_cyclonedds_cpp") is None  # another middleware
