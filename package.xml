<?xml version="1.0"?>
<?xml-model href="http://download.ros.org/schema/package_format3.xsd" schematypens="http://www.w3.org/2001/XMLSchema"?>
<package format="3">
  <name>dp_walker</name>
  <version>0.1.0</version>
  <description>
    Velocity control of simple walkers (planar compass gait, 3D compass gait
    with roll, planar walker with torso) by control laws designed offline with
    dynamic programming on a Poincare section at TOP: models, a 1 ms simulator,
    the DP solver and policy tables, ROS 2 simulator and controller nodes, and
    rosbag2 MCAP recording and replay.
  </description>
  <maintainer email="maintainers@dp-walker.invalid">dp_walker maintainers</maintainer>
  <license>Apache-2.0</license>

  <exec_depend>rclpy</exec_depend>
  <exec_depend>std_msgs</exec_depend>
  <exec_depend>sensor_msgs</exec_depend>
  <exec_depend>geometry_msgs</exec_depend>
  <exec_depend>rosgraph_msgs</exec_depend>
  <exec_depend>std_srvs</exec_depend>
  <exec_depend>diagnostic_msgs</exec_depend>
  <exec_depend>visualization_msgs</exec_depend>
  <exec_depend>builtin_interfaces</exec_depend>
  <exec_depend>ament_index_python</exec_depend>
  <exec_depend>python3-numpy</exec_depend>
  <exec_depend>python3-scipy</exec_depend>
  <exec_depend>python3-matplotlib</exec_depend>
  <exec_depend>python3-yaml</exec_depend>
  <exec_depend>python3-tqdm</exec_depend>
  <exec_depend>python3-zstandard</exec_depend>
  <exec_depend>python3-mcap-ros2-support-pip</exec_depend>
  <exec_depend>python3-rosbags-pip</exec_depend>
  <!-- walker_dp sweep also needs dask and distributed (same version, pinned in requirements.txt,
       installed with pip): no rosdep key for them is used here -->

  <test_depend>python3-pytest</test_depend>
  <test_depend>python3-hypothesis</test_depend>

  <export>
    <build_type>ament_python</build_type>
  </export>
</package>
