<?xml version="1.0"?>
<!-- Baxter's two arms on a 150 kg satellite: spacearm's satellite wrapper.

     The satellite is a homogeneous 0.8 x 0.8 x 0.8 m box of 150 kg (inertia 16 kg m^2 about each
     axis), CoM at the origin of its frame 'satellite'. Baxter is the one that the PyPI package
     example-robot-data ships (BSD-3-Clause; its URDF is not copied here): the xacro:include below
     names it by package:// and spacearm reads it from the installed package (docs/robot.md).
     Its root link 'base' is fixed at the centre of the satellite's top face, z up; its torso
     (with the head, the pedestal-less body) is then part of the satellite's rigid body. With
     robot.ee_links = ["left_gripper", "right_gripper"] both arms (14 joints) move; the head pan
     and the four finger joints are locked. -->
<robot name="baxter_on_satellite" xmlns:xacro="http://www.ros.org/wiki/xacro">
  <link name="satellite">
    <inertial>
      <origin xyz="0 0 0" rpy="0 0 0"/>
      <mass value="150.0"/>
      <inertia ixx="16.0" ixy="0" ixz="0" iyy="16.0" iyz="0" izz="16.0"/>
    </inertial>
    <collision>
      <origin xyz="0 0 0" rpy="0 0 0"/>
      <geometry><box size="0.8 0.8 0.8"/></geometry>
    </collision>
  </link>
  <joint name="satellite_to_baxter" type="fixed">
    <parent link="satellite"/>
    <child link="base"/>
    <origin xyz="0 0 0.4" rpy="0 0 0"/>
  </joint>
  <xacro:include filename="package://example-robot-data/robots/baxter_description/urdf/baxter.urdf"/>
</robot>
