"""map -> odom from a fix and odometry, without ROS: the composition, the lookup's limits and the smoothing."""
import numpy as np
import pytest

from eposenet_core import geometry
from eposenet_core.data.tf_tree import TfError
from eposenet_ros.map_odom import MapOdom

YAW = geometry.quaternion_from_axis_angle(np.array([0.0, 0.0, 1.0]), 0.3)


def with_odometry(smoothing=0.0):
    map_odom = MapOdom("odom", "base_link", smoothing, max_gap_s=0.1)
    map_odom.tree.add("odom", "base_footprint", 0, (1.0, 0.0, 0.0), YAW)
    map_odom.tree.add("odom", "base_footprint", 10**8, (1.1, 0.0, 0.0), YAW)
    map_odom.tree.add("base_footprint", "base_link", 0, (0.0, 0.0, 0.1), (1.0, 0.0, 0.0, 0.0), static=True)
    return map_odom


def test_map_odom_then_odometry_gives_the_fix_back():
    map_odom = with_odometry()
    fix = (np.array([5.0, 3.0, 0.1]), geometry.quaternion_from_axis_angle(np.array([0.0, 0.0, 1.0]), 1.2))
    held = map_odom.update(5 * 10**7, fix)  # between the two odometry stamps, through a static link
    back = geometry.pose_compose(held, ((1.05, 0.0, 0.1), YAW))
    assert np.allclose(back[0], fix[0]) and geometry.orientation_error_deg(back[1][None], fix[1][None])[0] < 1e-6
    with pytest.raises(TfError, match="no odom -> base_link transform within 0.1 s"):
        map_odom.update(3 * 10**9, fix)  # odometry has nothing near this stamp: never extrapolated
    assert map_odom.current is held


def test_smoothing_moves_the_held_transform_part_of_the_way():
    identity = (1.0, 0.0, 0.0, 0.0)
    first, second = (np.array([1.05, 0.0, 0.1]), YAW), (np.array([2.05, 0.0, 0.1]), YAW)
    plain, smooth = with_odometry(0.0), with_odometry(0.75)
    for map_odom in (plain, smooth):
        map_odom.update(5 * 10**7, first)  # map -> odom is the identity
        map_odom.update(5 * 10**7, second)  # one metre further along: map -> odom moves 1 m in x
    assert np.allclose(plain.current[0], [1.0, 0.0, 0.0]) and np.allclose(smooth.current[0], [0.25, 0.0, 0.0])
    assert np.allclose(np.abs(smooth.current[1]), identity)
    with pytest.raises(ValueError, match="smoothing"):
        MapOdom("odom", "base_link", 1.0)
