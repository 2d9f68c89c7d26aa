<?xml version="1.0"?>
<!--
  7-DOF free-floating space robot after Zhou et al. (IJAC 2017), RECONSTRUCTED parameters.
  The paper's Table 1 is missing; see docs/robot.md and docs/paper-notes.md (notes R1-R8).
  SI units.

  Conventions
  - The root link base_link is the free-floating base; its frame is at the base CoM.
  - The reconstruction tables geometry at q0 = (0, -90, 0, 0, 0, 0, 0) deg. The URDF zero is
    q = 0, so the -90 deg of joint 2 is baked into joint2's origin (rpy = +90 deg about x;
    joint 2 turns about x, so the two rotations commute). With that, at q0 every link frame
    below the base is parallel to the base frame, and every joint origin, inertial origin and
    inertia tensor below is the tabled value expressed in base axes.
  - At q = 0 the TCP is at (0.985, -0.850, 0.800) m (stowed pose); at q0 at (0.985, 0, 1.65) m.
  - Joint limits (+-270 deg, 0.5 rad/s, 200 N m) are assumptions; the paper gives none.
  - Visuals are primitive cylinders (radius 0.07 m) of the massive link segments only.
-->
<robot name="zhou2017_7dof">

  <!-- MuJoCo reads this URDF directly; keep the massless tcp body and drop visual geoms.
       Each link's <collision> is its <visual> shape (spacearm's clearance checks,
       src/spacearm/model/collision.py; MuJoCo runs with contacts disabled). -->
  <mujoco>
    <compiler discardvisual="true" fusestatic="false" balanceinertia="false"/>
  </mujoco>

  <!-- ===================== base: box 1.0 x 1.0 x 1.1 m, 300 kg ===================== -->
  <link name="base_link">
    <inertial>
      <origin xyz="0 0 0" rpy="0 0 0"/>
      <mass value="300.0"/>
      <inertia ixx="55.25" ixy="0" ixz="0" iyy="55.25" iyz="0" izz="50.0"/>
    </inertial>
    <visual>
      <origin xyz="0 0 0" rpy="0 0 0"/>
      <geometry><box size="1.0 1.0 1.1"/></geometry>
    </visual>
    <collision>
      <origin xyz="0 0 0" rpy="0 0 0"/>
      <geometry><box size="1.0 1.0 1.1"/></geometry>
    </collision>
  </link>

  <!-- ===================== joint 1: z at (-0.30, 0, 0.55) ===================== -->
  <joint name="joint1" type="revolute">
    <parent link="base_link"/>
    <child link="link1"/>
    <origin xyz="-0.30 0 0.55" rpy="0 0 0"/>
    <axis xyz="0 0 1"/>
    <limit lower="-4.7124" upper="4.7124" velocity="2.0" effort="200"/>
  </joint>
  <link name="link1">
    <inertial>
      <origin xyz="0 0 0.125" rpy="0 0 0"/>
      <mass value="10.0"/>
      <inertia ixx="0.0643" ixy="0" ixz="0" iyy="0.0643" iyz="0" izz="0.0245"/>
    </inertial>
    <visual>
      <origin xyz="0 0 0.125" rpy="0 0 0"/>
      <geometry><cylinder radius="0.07" length="0.25"/></geometry>
    </visual>
    <collision>
      <origin xyz="0 0 0.125" rpy="0 0 0"/>
      <geometry><cylinder radius="0.07" length="0.25"/></geometry>
    </collision>
  </link>

  <!-- ===================== joint 2: x at (-0.30, 0, 0.80); -90 deg baked in ===================== -->
  <joint name="joint2" type="revolute">
    <parent link="link1"/>
    <child link="link2"/>
    <origin xyz="0 0 0.25" rpy="1.5707963267948966 0 0"/>
    <axis xyz="1 0 0"/>
    <limit lower="-4.7124" upper="4.7124" velocity="2.0" effort="200"/>
  </joint>
  <link name="link2">
    <inertial>
      <origin xyz="0.10 0 0" rpy="0 0 0"/>
      <mass value="8.0"/>
      <inertia ixx="0.0196" ixy="0" ixz="0" iyy="0.0365" iyz="0" izz="0.0365"/>
    </inertial>
    <visual>
      <origin xyz="0.10 0 0" rpy="0 1.5707963267948966 0"/>
      <geometry><cylinder radius="0.07" length="0.20"/></geometry>
    </visual>
    <collision>
      <origin xyz="0.10 0 0" rpy="0 1.5707963267948966 0"/>
      <geometry><cylinder radius="0.07" length="0.20"/></geometry>
    </collision>
  </link>

  <!-- ===================== joint 3: y at (-0.10, 0, 0.80) ===================== -->
  <joint name="joint3" type="revolute">
    <parent link="link2"/>
    <child link="link3"/>
    <origin xyz="0.20 0 0" rpy="0 0 0"/>
    <axis xyz="0 1 0"/>
    <limit lower="-4.7124" upper="4.7124" velocity="2.0" effort="200"/>
  </joint>
  <link name="link3">
    <!-- mass is the 0.70 m z cylinder at y = +0.20; the 0.20 m y offset is massless -->
    <inertial>
      <origin xyz="0 0.20 0.35" rpy="0 0 0"/>
      <mass value="14.0"/>
      <inertia ixx="0.5888" ixy="0" ixz="0" iyy="0.5888" iyz="0" izz="0.0343"/>
    </inertial>
    <visual>
      <origin xyz="0 0.20 0.35" rpy="0 0 0"/>
      <geometry><cylinder radius="0.07" length="0.70"/></geometry>
    </visual>
    <collision>
      <origin xyz="0 0.20 0.35" rpy="0 0 0"/>
      <geometry><cylinder radius="0.07" length="0.70"/></geometry>
    </collision>
  </link>

  <!-- ===================== joint 4: y at (-0.10, 0.20, 1.50) ===================== -->
  <joint name="joint4" type="revolute">
    <parent link="link3"/>
    <child link="link4"/>
    <origin xyz="0 0.20 0.70" rpy="0 0 0"/>
    <axis xyz="0 1 0"/>
    <limit lower="-4.7124" upper="4.7124" velocity="2.0" effort="200"/>
  </joint>
  <link name="link4">
    <inertial>
      <origin xyz="0.45 0 0" rpy="0 0 0"/>
      <mass value="12.0"/>
      <inertia ixx="0.0294" ixy="0" ixz="0" iyy="0.8247" iyz="0" izz="0.8247"/>
    </inertial>
    <visual>
      <origin xyz="0.45 0 0" rpy="0 1.5707963267948966 0"/>
      <geometry><cylinder radius="0.07" length="0.90"/></geometry>
    </visual>
    <collision>
      <origin xyz="0.45 0 0" rpy="0 1.5707963267948966 0"/>
      <geometry><cylinder radius="0.07" length="0.90"/></geometry>
    </collision>
  </link>

  <!-- ===================== joint 5: y at (0.80, 0.20, 1.50) ===================== -->
  <joint name="joint5" type="revolute">
    <parent link="link4"/>
    <child link="link5"/>
    <origin xyz="0.90 0 0" rpy="0 0 0"/>
    <axis xyz="0 1 0"/>
    <limit lower="-4.7124" upper="4.7124" velocity="2.0" effort="200"/>
  </joint>
  <link name="link5">
    <inertial>
      <origin xyz="0 -0.10 0" rpy="0 0 0"/>
      <mass value="8.0"/>
      <inertia ixx="0.0365" ixy="0" ixz="0" iyy="0.0196" iyz="0" izz="0.0365"/>
    </inertial>
    <visual>
      <origin xyz="0 -0.10 0" rpy="1.5707963267948966 0 0"/>
      <geometry><cylinder radius="0.07" length="0.20"/></geometry>
    </visual>
    <collision>
      <origin xyz="0 -0.10 0" rpy="1.5707963267948966 0 0"/>
      <geometry><cylinder radius="0.07" length="0.20"/></geometry>
    </collision>
  </link>

  <!-- ===================== joint 6: z at (0.80, 0, 1.50) ===================== -->
  <joint name="joint6" type="revolute">
    <parent link="link5"/>
    <child link="link6"/>
    <origin xyz="0 -0.20 0" rpy="0 0 0"/>
    <axis xyz="0 0 1"/>
    <limit lower="-4.7124" upper="4.7124" velocity="2.0" effort="200"/>
  </joint>
  <link name="link6">
    <inertial>
      <origin xyz="0 0 0.075" rpy="0 0 0"/>
      <mass value="6.0"/>
      <inertia ixx="0.0186" ixy="0" ixz="0" iyy="0.0186" iyz="0" izz="0.0147"/>
    </inertial>
    <visual>
      <origin xyz="0 0 0.075" rpy="0 0 0"/>
      <geometry><cylinder radius="0.07" length="0.15"/></geometry>
    </visual>
    <collision>
      <origin xyz="0 0 0.075" rpy="0 0 0"/>
      <geometry><cylinder radius="0.07" length="0.15"/></geometry>
    </collision>
  </link>

  <!-- ===================== joint 7: x at (0.80, 0, 1.65) ===================== -->
  <joint name="joint7" type="revolute">
    <parent link="link6"/>
    <child link="link7"/>
    <origin xyz="0 0 0.15" rpy="0 0 0"/>
    <axis xyz="1 0 0"/>
    <limit lower="-4.7124" upper="4.7124" velocity="2.0" effort="200"/>
  </joint>
  <link name="link7">
    <inertial>
      <origin xyz="0.0925 0 0" rpy="0 0 0"/>
      <mass value="8.0"/>
      <inertia ixx="0.0196" ixy="0" ixz="0" iyy="0.0326" iyz="0" izz="0.0326"/>
    </inertial>
    <visual>
      <origin xyz="0.0925 0 0" rpy="0 1.5707963267948966 0"/>
      <geometry><cylinder radius="0.07" length="0.185"/></geometry>
    </visual>
    <collision>
      <origin xyz="0.0925 0 0" rpy="0 1.5707963267948966 0"/>
      <geometry><cylinder radius="0.07" length="0.185"/></geometry>
    </collision>
  </link>

  <!-- ===================== tool centre point (massless) at (0.985, 0, 1.65) ===================== -->
  <joint name="tcp_joint" type="fixed">
    <parent link="link7"/>
    <child link="tcp"/>
    <origin xyz="0.185 0 0" rpy="0 0 0"/>
  </joint>
  <link name="tcp"/>

</robot>
