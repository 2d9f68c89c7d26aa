<?xml version="1.0"?>
<!-- A Franka Emika Panda on a 300 kg satellite: spacearm's satellite wrapper.

     The satellite is a homogeneous 1.0 x 1.0 x 1.0 m box of 300 kg (inertia 50 kg m^2 about each
     axis), CoM at the origin of its frame 'satellite'. The Panda is the one that the PyPI package
     example-robot-data ships (BSD-3-Clause; its URDF is not copied here): the xacro:include below
     names it by package:// and spacearm reads it from the installed package (docs/robot.md,
     "Put any URDF arm on a satellite"). Its root link panda_link0 is fixed at the centre of the
     satellite's top face, z up. The gripper's two finger joints are locked (closed) when loaded,
     and its massless frame links are read as massless. -->
<robot name="panda_on_satellite" xmlns:xacro="http://www.ros.org/wiki/xacro">
  <link name="satellite">
    <inertial>
      <origin xyz="0 0 0" rpy="0 0 0"/>
      <mass value="300.0"/>
      <inertia ixx="50.0" ixy="0" ixz="0" iyy="50.0" iyz="0" izz="50.0"/>
    </inertial>
    <!-- the satellite's body, for the clearance checks (the Panda brings its own) -->
    <collision>
      <origin xyz="0 0 0" rpy="0 0 0"/>
      <geometry><box size="1.0 1.0 1.0"/></geometry>
    </collision>
  </link>
  <joint name="satellite_to_panda" type="fixed">
    <parent link="satellite"/>
    <child link="panda_link0"/>
    <origin xyz="0 0 0.5" rpy="0 0 0"/>
  </joint>
  <xacro:include filename="package://example-robot-data/robots/panda_description/urdf/panda.urdf"/>
</robot>
