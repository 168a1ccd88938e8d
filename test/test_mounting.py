"""The mounting reads ROS's (x, y, z, w) order by name: checked with a quaternion whose two orders differ,
against scipy's independent (x, y, z, w) reading."""
import numpy as np
from geometry_msgs.msg import Transform
from scipy.spatial.transform import Rotation

from eposenet_core import geometry
from eposenet_core.runtime.mounting import Mounting
from eposenet_ros.tf_mounting import mounting_from_transform

# (x, y, z, w) of an optical frame on a base, turned 20 deg: reading it as (w, x, y, z) is another rotation
XYZW = Rotation.from_euler("zyx", [-70.0, 0.0, -90.0], degrees=True).as_quat()
LEVER = np.array([0.2, -0.1, 0.5])


def test_the_two_orders_of_this_quaternion_are_different_rotations():
    swapped = Rotation.from_quat([*XYZW[1:], XYZW[0]])  # the w, x, y, z reading of the same four numbers
    assert np.degrees((swapped.inv() * Rotation.from_quat(XYZW)).magnitude()) > 30


def test_camera_mounting_parameter_is_read_as_x_y_z_w():
    mounting = Mounting.from_parameter([*LEVER, *XYZW])
    assert np.allclose(geometry.quaternion_to_matrix(mounting.quaternion), Rotation.from_quat(XYZW).as_matrix())
    assert np.allclose(mounting.position, LEVER)


def test_a_tf_transform_is_read_by_field_name():
    transform = Transform()
    transform.translation.x, transform.translation.y, transform.translation.z = LEVER
    transform.rotation.x, transform.rotation.y, transform.rotation.z, transform.rotation.w = XYZW
    mounting = mounting_from_transform(transform)
    assert np.allclose(geometry.quaternion_to_matrix(mounting.quaternion), Rotation.from_quat(XYZW).as_matrix())
    # the camera's optical axis (z) in the base frame, as scipy turns it
    camera_z = geometry.rotate(mounting.quaternion, np.array([0.0, 0.0, 1.0]))
    assert np.allclose(camera_z, Rotation.from_quat(XYZW).apply([0.0, 0.0, 1.0]))
