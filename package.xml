<?xml version="1.0"?>
<?xml-model href="http://download.ros.org/schema/package_format3.xsd" schematypens="http://www.w3.org/2001/XMLSchema"?>
<package format="3">
  <name>sph_ros</name>
  <version>0.1.0</version>
  <description>Live Smoothed Particle Hydrodynamics fluid for ROS 2: a Numba SPH core stepped inside an rclpy node, publishing sensor_msgs/PointCloud2.</description>
  <maintainer email="maintainers@sph-ros.org">sph_ros maintainers</maintainer>
  <license>Apache-2.0</license>

  <!-- ROS packages the code imports (rosdistro jazzy/distribution.yaml). -->
  <exec_depend>rclpy</exec_depend>
  <exec_depend>rcl_interfaces</exec_depend>
  <exec_depend>ament_index_python</exec_depend>
  <exec_depend>builtin_interfaces</exec_depend>
  <exec_depend>rosgraph_msgs</exec_depend>
  <exec_depend>sensor_msgs</exec_depend>
  <exec_depend>geometry_msgs</exec_depend>
  <exec_depend>std_msgs</exec_depend>
  <exec_depend>std_srvs</exec_depend>
  <exec_depend>visualization_msgs</exec_depend>
  <exec_depend>diagnostic_msgs</exec_depend>
  <exec_depend>nav_msgs</exec_depend>

  <!-- Python packages, by their keys in rosdistro's rosdep/python.yaml. -->
  <exec_depend>python3-numpy</exec_depend>
  <exec_depend>python3-numba</exec_depend>
  <exec_depend>python3-trimesh-pip</exec_depend>
  <exec_depend>python3-yaml</exec_depend>
  <exec_depend>python3-matplotlib</exec_depend>  <!-- bench report's plots -->
  <!-- mcap (MCAP bags) has no rosdep key: it is installed from requirements.in only. -->

  <test_depend>python3-pytest</test_depend>
  <test_depend>python3-rosbags-pip</test_depend>

  <export>
    <build_type>ament_python</build_type>
  </export>
</package>
