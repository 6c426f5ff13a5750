<?xml version="1.0"?>
<!--
  planar3r: the 3-link planar redundant arm of the seed paper (section 5).

  Frame convention (used throughout the planner package):
    the paper's plane (x, y) is the model's (X, Z) plane: paper x -> model X,
    paper y -> model Z (up), and the paper's out-of-plane axis -> model -Y.
    Every joint turns about -Y, so a positive joint angle turns +X towards +Z,
    which is the paper's counter-clockwise positive angle.  Gravity is
    Pinocchio's default (0, 0, -9.81) m/s^2, i.e. the paper's -y.

  Link i runs from joint i along its own +X axis for l_i metres:
    l = 1.2 / 0.9 / 0.7 m.
  Each link carries a point mass at its distal end (no rotational inertia):
    m = 1.1 / 0.8 / 0.6 kg.
  Effort limits are the paper's torque limits: 50 / 30 / 10 N.m.
  Joint range is +-2*pi rad ("all joints rotate 2*pi freely").
  The velocity limit is a required URDF attribute; the planner does not use it.

  Frame "tool" is the end effector E at the tip of link 3.
-->
<robot name="planar3r">
  <material name="base_grey"><color rgba="0.35 0.35 0.38 1.0"/></material>
  <material name="link_blue"><color rgba="0.20 0.45 0.80 1.0"/></material>
  <material name="joint_dark"><color rgba="0.15 0.15 0.15 1.0"/></material>
  <material name="mass_orange"><color rgba="0.95 0.55 0.10 1.0"/></material>

  <link name="base_link">
    <visual>
      <origin xyz="0 0 -0.05" rpy="0 0 0"/>
      <geometry><box size="0.3 0.3 0.1"/></geometry>
      <material name="base_grey"/>
    </visual>
  </link>

  <joint name="joint1" type="revolute">
    <parent link="base_link"/>
    <child link="link1"/>
    <origin xyz="0 0 0" rpy="0 0 0"/>
    <axis xyz="0 -1 0"/>
    <limit lower="-6.283185307179586" upper="6.283185307179586" effort="50" velocity="100"/>
  </joint>

  <link name="link1">
    <inertial>
      <origin xyz="1.2 0 0" rpy="0 0 0"/>
      <mass value="1.1"/>
      <inertia ixx="0" ixy="0" ixz="0" iyy="0" iyz="0" izz="0"/>
    </inertial>
    <visual>
      <origin xyz="0.6 0 0" rpy="0 1.5707963267948966 0"/>
      <geometry><cylinder radius="0.04" length="1.2"/></geometry>
      <material name="link_blue"/>
    </visual>
    <visual>
      <origin xyz="0 0 0" rpy="1.5707963267948966 0 0"/>
      <geometry><cylinder radius="0.07" length="0.12"/></geometry>
      <material name="joint_dark"/>
    </visual>
    <visual>
      <origin xyz="1.2 0 0" rpy="0 0 0"/>
      <geometry><sphere radius="0.08"/></geometry>
      <material name="mass_orange"/>
    </visual>
  </link>

  <joint name="joint2" type="revolute">
    <parent link="link1"/>
    <child link="link2"/>
    <origin xyz="1.2 0 0" rpy="0 0 0"/>
    <axis xyz="0 -1 0"/>
    <limit lower="-6.283185307179586" upper="6.283185307179586" effort="30" velocity="100"/>
  </joint>

  <link name="link2">
    <inertial>
      <origin xyz="0.9 0 0" rpy="0 0 0"/>
      <mass value="0.8"/>
      <inertia ixx="0" ixy="0" ixz="0" iyy="0" iyz="0" izz="0"/>
    </inertial>
    <visual>
      <origin xyz="0.45 0 0" rpy="0 1.5707963267948966 0"/>
      <geometry><cylinder radius="0.035" length="0.9"/></geometry>
      <material name="link_blue"/>
    </visual>
    <visual>
      <origin xyz="0 0 0" rpy="1.5707963267948966 0 0"/>
      <geometry><cylinder radius="0.06" length="0.11"/></geometry>
      <material name="joint_dark"/>
    </visual>
    <visual>
      <origin xyz="0.9 0 0" rpy="0 0 0"/>
      <geometry><sphere radius="0.07"/></geometry>
      <material name="mass_orange"/>
    </visual>
  </link>

  <joint name="joint3" type="revolute">
    <parent link="link2"/>
    <child link="link3"/>
    <origin xyz="0.9 0 0" rpy="0 0 0"/>
    <axis xyz="0 -1 0"/>
    <limit lower="-6.283185307179586" upper="6.283185307179586" effort="10" velocity="100"/>
  </joint>

  <link name="link3">
    <inertial>
      <origin xyz="0.7 0 0" rpy="0 0 0"/>
      <mass value="0.6"/>
      <inertia ixx="0" ixy="0" ixz="0" iyy="0" iyz="0" izz="0"/>
    </inertial>
    <visual>
      <origin xyz="0.35 0 0" rpy="0 1.5707963267948966 0"/>
      <geometry><cylinder radius="0.03" length="0.7"/></geometry>
      <material name="link_blue"/>
    </visual>
    <visual>
      <origin xyz="0 0 0" rpy="1.5707963267948966 0 0"/>
      <geometry><cylinder radius="0.05" length="0.1"/></geometry>
      <material name="joint_dark"/>
    </visual>
    <visual>
      <origin xyz="0.7 0 0" rpy="0 0 0"/>
      <geometry><sphere radius="0.06"/></geometry>
      <material name="mass_orange"/>
    </visual>
  </link>

  <joint name="tool_joint" type="fixed">
    <parent link="link3"/>
    <child link="tool"/>
    <origin xyz="0.7 0 0" rpy="0 0 0"/>
  </joint>
  <link name="tool"/>
</robot>
