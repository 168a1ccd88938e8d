"""ROS 2 message definitions (ros2msg schema text) for the types eposenet writes into MCAP bags.

rosbag2 stores each channel's schema as the type's .msg text followed, for
every dependency, by a line of 80 '=', ``MSG: pkg/Type`` and that type's
text. These are the Jazzy definitions with comments removed, so the core can
write bags without a ROS installation.
"""
from __future__ import annotations

from typing import Dict, List

_DEFINITIONS: Dict[str, str] = {
    "builtin_interfaces/Time": "int32 sec\nuint32 nanosec\n",
    "std_msgs/Header": "builtin_interfaces/Time stamp\nstring frame_id\n",
    "sensor_msgs/Image": (
        "std_msgs/Header header\nuint32 height\nuint32 width\nstring encoding\n"
        "uint8 is_bigendian\nuint32 step\nuint8[] data\n"
    ),
    "sensor_msgs/CompressedImage": "std_msgs/Header header\nstring format\nuint8[] data\n",
    "sensor_msgs/RegionOfInterest": (
        "uint32 x_offset\nuint32 y_offset\nuint32 height\nuint32 width\nbool do_rectify\n"
    ),
    "sensor_msgs/CameraInfo": (
        "std_msgs/Header header\nuint32 height\nuint32 width\nstring distortion_model\n"
        "float64[] d\nfloat64[9] k\nfloat64[9] r\nfloat64[12] p\nuint32 binning_x\n"
        "uint32 binning_y\nsensor_msgs/RegionOfInterest roi\n"
    ),
    "geometry_msgs/Point": "float64 x\nfloat64 y\nfloat64 z\n",
    "geometry_msgs/Quaternion": "float64 x 0\nfloat64 y 0\nfloat64 z 0\nfloat64 w 1\n",
    "geometry_msgs/Pose": "geometry_msgs/Point position\ngeometry_msgs/Quaternion orientation\n",
    "geometry_msgs/PoseStamped": "std_msgs/Header header\ngeometry_msgs/Pose pose\n",
    "geometry_msgs/PoseWithCovariance": "geometry_msgs/Pose pose\nfloat64[36] covariance\n",
    "geometry_msgs/PoseWithCovarianceStamped": "std_msgs/Header header\ngeometry_msgs/PoseWithCovariance pose\n",
    "geometry_msgs/Vector3": "float64 x\nfloat64 y\nfloat64 z\n",
    "geometry_msgs/Twist": "geometry_msgs/Vector3 linear\ngeometry_msgs/Vector3 angular\n",
    "geometry_msgs/Transform": "geometry_msgs/Vector3 translation\ngeometry_msgs/Quaternion rotation\n",
    "geometry_msgs/TransformStamped": (
        "std_msgs/Header header\nstring child_frame_id\ngeometry_msgs/Transform transform\n"
    ),
    "tf2_msgs/TFMessage": "geometry_msgs/TransformStamped[] transforms\n",
    "geometry_msgs/TwistWithCovariance": "geometry_msgs/Twist twist\nfloat64[36] covariance\n",
    "nav_msgs/Odometry": (
        "std_msgs/Header header\nstring child_frame_id\ngeometry_msgs/PoseWithCovariance pose\n"
        "geometry_msgs/TwistWithCovariance twist\n"
    ),
}


def _dependencies(datatype: str) -> List[str]:
    """Every message type ``datatype`` uses, depth first, each once."""
    seen: List[str] = []

    def visit(name: str) -> None:
        for line in _DEFINITIONS[name].splitlines():
            field_type = line.split()[0].split("[")[0]
            if "/" in field_type and field_type not in seen:
                seen.append(field_type)
                visit(field_type)

    visit(datatype)
    return seen


def schema_text(datatype: str) -> str:
    """The ros2msg schema text of ``datatype`` (for example ``sensor_msgs/Image``)."""
    key = datatype.replace("/msg/", "/")
    if key not in _DEFINITIONS:
        raise KeyError(f"no message definition for {datatype}")
    parts = [_DEFINITIONS[key]]
    for dep in _dependencies(key):
        parts.append("=" * 80 + f"\nMSG: {dep}\n" + _DEFINITIONS[dep])
    return "".join(parts)


def ros_type_name(datatype: str) -> str:
    """The ``pkg/msg/Type`` spelling rosbag2 uses in metadata.yaml."""
    pkg, _, name = datatype.replace("/msg/", "/").partition("/")
    return f"{pkg}/msg/{name}"
