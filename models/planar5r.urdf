<?xml version='1.0' encoding='UTF-8'?>
<robot name="planar5r">
  <!--
  planar5r: a 5-link planar arm, written by planner.model.planar_arm.
  The paper's plane (x, y) is the model's (X, Z); every joint turns about -Y
  (positive = counter-clockwise); gravity (0, 0, -9.81) m/s^2 is the paper's -y.
  Link lengths [m]: 0.8 / 0.65 / 0.55 / 0.45 / 0.35.
  Tip point masses [kg] (no rotational inertia): 1 / 0.8 / 0.6 / 0.5 / 0.4.
  Effort limits [N.m]: 60 / 40 / 20 / 12 / 6.
  Frame 'tool' is at the tip of link 5; no collision geometry.
  -->
  <link name="base_link">
    <visual>
      <geometry>
        <box size="0.3 0.3 0.1"/>
      </geometry>
      <origin xyz="0.0 0.0 -0.05" rpy="0.0 0.0 0.0"/>
      <material name="base_grey"/>
    </visual>
  </link>
  <link name="link1">
    <inertial>
      <origin xyz="0.8 0.0 0.0" rpy="0.0 0.0 0.0"/>
      <mass value="1.0"/>
      <inertia ixx="0.0" ixy="0.0" ixz="0.0" iyy="0.0" iyz="0.0" izz="0.0"/>
    </inertial>
    <visual>
      <geometry>
        <cylinder radius="0.024" length="0.8"/>
      </geometry>
      <origin xyz="0.4 0.0 0.0" rpy="0.0 1.5707963267948966 0.0"/>
      <material name="link_blue"/>
    </visual>
    <visual>
      <geometry>
        <cylinder radius="0.042" length="0.072"/>
      </geometry>
      <origin xyz="0.0 0.0 0.0" rpy="1.5707963267948966 0.0 0.0"/>
      <material name="joint_dark"/>
    </visual>
    <visual>
      <geometry>
        <sphere radius="0.048"/>
      </geometry>
      <origin xyz="0.8 0.0 0.0" rpy="0.0 0.0 0.0"/>
      <material name="mass_orange"/>
    </visual>
  </link>
  <link name="link2">
    <inertial>
      <origin xyz="0.65 0.0 0.0" rpy="0.0 0.0 0.0"/>
      <mass value="0.8"/>
      <inertia ixx="0.0" ixy="0.0" ixz="0.0" iyy="0.0" iyz="0.0" izz="0.0"/>
    </inertial>
    <visual>
      <geometry>
        <cylinder radius="0.021" length="0.65"/>
      </geometry>
      <origin xyz="0.325 0.0 0.0" rpy="0.0 1.5707963267948966 0.0"/>
      <material name="link_blue"/>
    </visual>
    <visual>
      <geometry>
        <cylinder radius="0.036" length="0.066"/>
      </geometry>
      <origin xyz="0.0 0.0 0.0" rpy="1.5707963267948966 0.0 0.0"/>
      <material name="joint_dark"/>
    </visual>
    <visual>
      <geometry>
        <sphere radius="0.042"/>
      </geometry>
      <origin xyz="0.65 0.0 0.0" rpy="0.0 0.0 0.0"/>
      <material name="mass_orange"/>
    </visual>
  </link>
  <link name="link3">
    <inertial>
      <origin xyz="0.55 0.0 0.0" rpy="0.0 0.0 0.0"/>
      <mass value="0.6"/>
      <inertia ixx="0.0" ixy="0.0" ixz="0.0" iyy="0.0" iyz="0.0" izz="0.0"/>
    </inertial>
    <visual>
      <geometry>
        <cylinder radius="0.018" length="0.55"/>
      </geometry>
      <origin xyz="0.275 0.0 0.0" rpy="0.0 1.5707963267948966 0.0"/>
      <material name="link_blue"/>
    </visual>
    <visual>
      <geometry>
        <cylinder radius="0.03" length="0.06"/>
      </geometry>
      <origin xyz="0.0 0.0 0.0" rpy="1.5707963267948966 0.0 0.0"/>
      <material name="joint_dark"/>
    </visual>
    <visual>
      <geometry>
        <sphere radius="0.036"/>
      </geometry>
      <origin xyz="0.55 0.0 0.0" rpy="0.0 0.0 0.0"/>
      <material name="mass_orange"/>
    </visual>
  </link>
  <link name="link4">
    <inertial>
      <origin xyz="0.45 0.0 0.0" rpy="0.0 0.0 0.0"/>
      <mass value="0.5"/>
      <inertia ixx="0.0" ixy="0.0" ixz="0.0" iyy="0.0" iyz="0.0" izz="0.0"/>
    </inertial>
    <visual>
      <geometry>
        <cylinder radius="0.015" length="0.45"/>
      </geometry>
      <origin xyz="0.225 0.0 0.0" rpy="0.0 1.5707963267948966 0.0"/>
      <material name="link_blue"/>
    </visual>
    <visual>
      <geometry>
        <cylinder radius="0.024" length="0.054"/>
      </geometry>
      <origin xyz="0.0 0.0 0.0" rpy="1.5707963267948966 0.0 0.0"/>
      <material name="joint_dark"/>
    </visual>
    <visual>
      <geometry>
        <sphere radius="0.03"/>
      </geometry>
      <origin xyz="0.45 0.0 0.0" rpy="0.0 0.0 0.0"/>
      <material name="mass_orange"/>
    </visual>
  </link>
  <link name="link5">
    <inertial>
      <origin xyz="0.35 0.0 0.0" rpy="0.0 0.0 0.0"/>
      <mass value="0.4"/>
      <inertia ixx="0.0" ixy="0.0" ixz="0.0" iyy="0.0" iyz="0.0" izz="0.0"/>
    </inertial>
    <visual>
      <geometry>
        <cylinder radius="0.012" length="0.35"/>
      </geometry>
      <origin xyz="0.175 0.0 0.0" rpy="0.0 1.5707963267948966 0.0"/>
      <material name="link_blue"/>
    </visual>
    <visual>
      <geometry>
        <cylinder radius="0.018" length="0.048"/>
      </geometry>
      <origin xyz="0.0 0.0 0.0" rpy="1.5707963267948966 0.0 0.0"/>
      <material name="joint_dark"/>
    </visual>
    <visual>
      <geometry>
        <sphere radius="0.024"/>
      </geometry>
      <origin xyz="0.35 0.0 0.0" rpy="0.0 0.0 0.0"/>
      <material name="mass_orange"/>
    </visual>
  </link>
  <link name="tool"/>
  <joint name="joint1" type="revolute">
    <parent link="base_link"/>
    <child link="link1"/>
    <origin xyz="0.0 0.0 0.0" rpy="0.0 0.0 0.0"/>
    <axis xyz="0.0 -1.0 0.0"/>
    <limit effort="60.0" velocity="100.0" lower="-6.283185307179586" upper="6.283185307179586"/>
  </joint>
  <joint name="joint2" type="revolute">
    <parent link="link1"/>
    <child link="link2"/>
    <origin xyz="0.8 0.0 0.0" rpy="0.0 0.0 0.0"/>
    <axis xyz="0.0 -1.0 0.0"/>
    <limit effort="40.0" velocity="100.0" lower="-6.283185307179586" upper="6.283185307179586"/>
  </joint>
  <joint name="joint3" type="revolute">
    <parent link="link2"/>
    <child link="link3"/>
    <origin xyz="0.65 0.0 0.0" rpy="0.0 0.0 0.0"/>
    <axis xyz="0.0 -1.0 0.0"/>
    <limit effort="20.0" velocity="100.0" lower="-6.283185307179586" upper="6.283185307179586"/>
  </joint>
  <joint name="joint4" type="revolute">
    <parent link="link3"/>
    <child link="link4"/>
    <origin xyz="0.55 0.0 0.0" rpy="0.0 0.0 0.0"/>
    <axis xyz="0.0 -1.0 0.0"/>
    <limit effort="12.0" velocity="100.0" lower="-6.283185307179586" upper="6.283185307179586"/>
  </joint>
  <joint name="joint5" type="revolute">
    <parent link="link4"/>
    <child link="link5"/>
    <origin xyz="0.45 0.0 0.0" rpy="0.0 0.0 0.0"/>
    <axis xyz="0.0 -1.0 0.0"/>
    <limit effort="6.0" velocity="100.0" lower="-6.283185307179586" upper="6.283185307179586"/>
  </joint>
  <joint name="tool_joint" type="fixed">
    <parent link="link5"/>
    <child link="tool"/>
    <origin xyz="0.35 0.0 0.0" rpy="0.0 0.0 0.0"/>
  </joint>
  <material name="base_grey">
    <color rgba="0.35 0.35 0.38 1.0"/>
  </material>
  <material name="link_blue">
    <color rgba="0.2 0.45 0.8 1.0"/>
  </material>
  <material name="joint_dark">
    <color rgba="0.15 0.15 0.15 1.0"/>
  </material>
  <material name="mass_orange">
    <color rgba="0.95 0.55 0.1 1.0"/>
  </material>
</robot>
