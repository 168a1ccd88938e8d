<?xml version="1.0"?>
<?xml-model href="http://download.ros.org/schema/package_format3.xsd" schematypens="http://www.w3.org/2001/XMLSchema"?>
<package format="3">
  <name>eposenet_ros</name>
  <version>0.1.0</version>
  <description>
    Camera relocalization with E-PoseNet, the rotation-equivariant absolute pose
    regressor (Musallam et al., CVPR 2022): a trainer for recorded images with
    ground-truth poses and a ROS 2 node that turns each image into a PoseStamped.
  </description>
  <maintainer email="dev@eposenet.local">eposenet developers</maintainer>
  <license>Apache-2.0</license>

  <exec_depend>rclpy</exec_depend>
  <exec_depend>sensor_msgs</exec_depend>
  <exec_depend>geometry_msgs</exec_depend>
  <exec_depend>std_msgs</exec_depend>
  <exec_depend>std_srvs</exec_depend>
  <exec_depend>diagnostic_msgs</exec_depend>
  <exec_depend>lifecycle_msgs</exec_depend>
  <!-- for the mounting_from_tf parameter; a PyPI-wheel venv lacks it, which matters only when that is set -->
  <exec_depend>tf2_ros</exec_depend>
  <exec_depend>tf2_msgs</exec_depend>
  <exec_depend>python3-numpy</exec_depend>

  <test_depend>python3-pytest</test_depend>

  <export>
    <build_type>ament_python</build_type>
  </export>
</package>
