<?xml version="1.0"?>
<robot name="pneutrunk_3">
  <link name="base">
    <inertial><origin xyz="0 0 0" rpy="0 0 0"/><mass value="1"/><inertia ixx="0.01" ixy="0" ixz="0" iyy="0.01" iyz="0" izz="0.01"/></inertial>
    <visual name="base_plate"><origin xyz="0 0 -0.005" rpy="0 0 0"/><geometry><cylinder radius="0.125" length="0.01"/></geometry><material name="base_plate_mat"><color rgba="0.6 0.6 0.65 1"/></material></visual>
    <visual name="m1_bellows1"><origin xyz="6.55186e-18 0.107 0.08" rpy="0 0 0"/><geometry><cylinder radius="0.035" length="0.16"/></geometry><material name="m1_bellows1_mat"><color rgba="0.2 0.4 0.9 0.8"/></material></visual>
    <visual name="m1_bellows2"><origin xyz="-0.0926647 -0.0535 0.08" rpy="0 0 0"/><geometry><cylinder radius="0.035" length="0.16"/></geometry><material name="m1_bellows2_mat"><color rgba="0.2 0.4 0.9 0.8"/></material></visual>
    <visual name="m1_bellows3"><origin xyz="0.0926647 -0.0535 0.08" rpy="0 0 0"/><geometry><cylinder radius="0.035" length="0.16"/></geometry><material name="m1_bellows3_mat"><color rgba="0.2 0.4 0.9 0.8"/></material></visual>
  </link>
  <link name="m1_cross">
    <inertial><origin xyz="0 0 0" rpy="0 0 0"/><mass value="0.05"/><inertia ixx="5e-06" ixy="0" ixz="0" iyy="5e-06" iyz="0" izz="5e-06"/></inertial>
    <visual name="m1_joint"><origin xyz="0 0 0" rpy="1.5708 0 0"/><geometry><cylinder radius="0.015" length="0.05"/></geometry><material name="m1_joint_mat"><color rgba="0.9 0.7 0.1 1"/></material></visual>
  </link>
  <link name="m1_upper">
    <inertial><origin xyz="0 0 0" rpy="0 0 0"/><mass value="1e-06"/><inertia ixx="1e-10" ixy="0" ixz="0" iyy="1e-10" iyz="0" izz="1e-10"/></inertial>
  </link>
  <link name="m1_top">
    <inertial><origin xyz="0 0 0.005" rpy="0 0 0"/><mass value="1.2"/><inertia ixx="0.0046975" ixy="0" ixz="0" iyy="0.0046975" iyz="0" izz="0.009375"/></inertial>
    <visual name="m1_plate"><origin xyz="0 0 0.005" rpy="0 0 0"/><geometry><cylinder radius="0.125" length="0.01"/></geometry><material name="m1_plate_mat"><color rgba="0.6 0.6 0.65 1"/></material></visual>
    <visual name="m2_bellows1"><origin xyz="6.55186e-18 0.107 0.08" rpy="0 0 0"/><geometry><cylinder radius="0.035" length="0.16"/></geometry><material name="m2_bellows1_mat"><color rgba="0.2 0.4 0.9 0.8"/></material></visual>
    <visual name="m2_bellows2"><origin xyz="-0.0926647 -0.0535 0.08" rpy="0 0 0"/><geometry><cylinder radius="0.035" length="0.16"/></geometry><material name="m2_bellows2_mat"><color rgba="0.2 0.4 0.9 0.8"/></material></visual>
    <visual name="m2_bellows3"><origin xyz="0.0926647 -0.0535 0.08" rpy="0 0 0"/><geometry><cylinder radius="0.035" length="0.16"/></geometry><material name="m2_bellows3_mat"><color rgba="0.2 0.4 0.9 0.8"/></material></visual>
  </link>
  <joint name="m1_ry" type="revolute"><parent link="base"/><child link="m1_cross"/><origin xyz="0 0 0.08" rpy="0 0 0"/><axis xyz="0 1 0"/><limit lower="-0.345575" upper="0.322886" effort="100" velocity="10"/><dynamics damping="0.3"/></joint>
  <joint name="m1_rx" type="revolute"><parent link="m1_cross"/><child link="m1_upper"/><origin xyz="0 0 0" rpy="0 0 0"/><axis xyz="1 0 0"/><limit lower="-0.401426" upper="0.258309" effort="100" velocity="10"/><dynamics damping="0.3"/></joint>
  <joint name="m1_plate" type="fixed"><parent link="m1_upper"/><child link="m1_top"/><origin xyz="0 0 0.08" rpy="0 0 0"/></joint>
  <link name="m2_cross">
    <inertial><origin xyz="0 0 0" rpy="0 0 0"/><mass value="0.05"/><inertia ixx="5e-06" ixy="0" ixz="0" iyy="5e-06" iyz="0" izz="5e-06"/></inertial>
    <visual name="m2_joint"><origin xyz="0 0 0" rpy="1.5708 0 0"/><geometry><cylinder radius="0.015" length="0.05"/></geometry><material name="m2_joint_mat"><color rgba="0.9 0.7 0.1 1"/></material></visual>
  </link>
  <link name="m2_upper">
    <inertial><origin xyz="0 0 0" rpy="0 0 0"/><mass value="1e-06"/><inertia ixx="1e-10" ixy="0" ixz="0" iyy="1e-10" iyz="0" izz="1e-10"/></inertial>
  </link>
  <link name="m2_top">
    <inertial><origin xyz="0 0 0.005" rpy="0 0 0"/><mass value="1.2"/><inertia ixx="0.0046975" ixy="0" ixz="0" iyy="0.0046975" iyz="0" izz="0.009375"/></inertial>
    <visual name="m2_plate"><origin xyz="0 0 0.005" rpy="0 0 0"/><geometry><cylinder radius="0.125" length="0.01"/></geometry><material name="m2_plate_mat"><color rgba="0.6 0.6 0.65 1"/></material></visual>
    <visual name="m3_bellows1"><origin xyz="6.55186e-18 0.107 0.08" rpy="0 0 0"/><geometry><cylinder radius="0.035" length="0.16"/></geometry><material name="m3_bellows1_mat"><color rgba="0.2 0.4 0.9 0.8"/></material></visual>
    <visual name="m3_bellows2"><origin xyz="-0.0926647 -0.0535 0.08" rpy="0 0 0"/><geometry><cylinder radius="0.035" length="0.16"/></geometry><material name="m3_bellows2_mat"><color rgba="0.2 0.4 0.9 0.8"/></material></visual>
    <visual name="m3_bellows3"><origin xyz="0.0926647 -0.0535 0.08" rpy="0 0 0"/><geometry><cylinder radius="0.035" length="0.16"/></geometry><material name="m3_bellows3_mat"><color rgba="0.2 0.4 0.9 0.8"/></material></visual>
  </link>
  <joint name="m2_ry" type="revolute"><parent link="m1_top"/><child link="m2_cross"/><origin xyz="0 0 0.08" rpy="0 0 0"/><axis xyz="0 1 0"/><limit lower="-0.345575" upper="0.322886" effort="100" velocity="10"/><dynamics damping="0.3"/></joint>
  <joint name="m2_rx" type="revolute"><parent link="m2_cross"/><child link="m2_upper"/><origin xyz="0 0 0" rpy="0 0 0"/><axis xyz="1 0 0"/><limit lower="-0.401426" upper="0.258309" effort="100" velocity="10"/><dynamics damping="0.3"/></joint>
  <joint name="m2_plate" type="fixed"><parent link="m2_upper"/><child link="m2_top"/><origin xyz="0 0 0.08" rpy="0 0 0"/></joint>
  <link name="m3_cross">
    <inertial><origin xyz="0 0 0" rpy="0 0 0"/><mass value="0.05"/><inertia ixx="5e-06" ixy="0" ixz="0" iyy="5e-06" iyz="0" izz="5e-06"/></inertial>
    <visual name="m3_joint"><origin xyz="0 0 0" rpy="1.5708 0 0"/><geometry><cylinder radius="0.015" length="0.05"/></geometry><material name="m3_joint_mat"><color rgba="0.9 0.7 0.1 1"/></material></visual>
  </link>
  <link name="m3_upper">
    <inertial><origin xyz="0 0 0" rpy="0 0 0"/><mass value="1e-06"/><inertia ixx="1e-10" ixy="0" ixz="0" iyy="1e-10" iyz="0" izz="1e-10"/></inertial>
  </link>
  <link name="m3_top">
    <inertial><origin xyz="0 0 0.005" rpy="0 0 0"/><mass value="1.2"/><inertia ixx="0.0046975" ixy="0" ixz="0" iyy="0.0046975" iyz="0" izz="0.009375"/></inertial>
    <visual name="m3_plate"><origin xyz="0 0 0.005" rpy="0 0 0"/><geometry><cylinder radius="0.125" length="0.01"/></geometry><material name="m3_plate_mat"><color rgba="0.6 0.6 0.65 1"/></material></visual>
  </link>
  <joint name="m3_ry" type="revolute"><parent link="m2_top"/><child link="m3_cross"/><origin xyz="0 0 0.08" rpy="0 0 0"/><axis xyz="0 1 0"/><limit lower="-0.345575" upper="0.322886" effort="100" velocity="10"/><dynamics damping="0.3"/></joint>
  <joint name="m3_rx" type="revolute"><parent link="m3_cross"/><child link="m3_upper"/><origin xyz="0 0 0" rpy="0 0 0"/><axis xyz="1 0 0"/><limit lower="-0.401426" upper="0.258309" effort="100" velocity="10"/><dynamics damping="0.3"/></joint>
  <joint name="m3_plate" type="fixed"><parent link="m3_upper"/><child link="m3_top"/><origin xyz="0 0 0.08" rpy="0 0 0"/></joint>
  <link name="tip">
  </link>
  <joint name="tool" type="fixed"><parent link="m3_top"/><child link="tip"/><origin xyz="0 0 0" rpy="0 0 0"/></joint>
</robot>
