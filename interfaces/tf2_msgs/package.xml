<?xml version="1.0"?>
<?xml-model href="http://download.ros.org/schema/package_format3.xsd" schematypens="http://www.w3.org/2001/XMLSchema"?>
<package format="3">
  <name>tf2_msgs</name>
  <version>0.36.4</version>
  <description>
    The tf2_msgs interfaces of ROS 2 Jazzy (TFMessage, TF2Error, FrameGraph, LookupTransform),
    rebuilt by cloudaae_ros where the distribution lacks them. Field for field the upstream
    definitions, so the type hashes match; a real install's tf2_msgs replaces this package.
  </description>
  <maintainer email="maintainers@cloudaae-ros.invalid">cloudaae_ros maintainers</maintainer>
  <license>Apache-2.0</license>

  <buildtool_depend>ament_cmake</buildtool_depend>
  <buildtool_depend>rosidl_default_generators</buildtool_depend>

  <depend>builtin_interfaces</depend>
  <depend>geometry_msgs</depend>

  <exec_depend>rosidl_default_runtime</exec_depend>

  <member_of_group>rosidl_interface_packages</member_of_group>

  <export>
    <build_type>ament_cmake</build_type>
  </export>
</package>
