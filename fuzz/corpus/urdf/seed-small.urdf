<?xml version="1.0"?>
<robot name="small">
  <link name="base"/>
  <link name="arm">
    <inertial><origin xyz="0 0 0.1" rpy="0 0 0"/><mass value="1"/><inertia ixx="0.01" ixy="0" ixz="0" iyy="0.01" iyz="0" izz="0.01"/></inertial>
    <collision><origin xyz="0 0 0.1"/><geometry><capsule radius="0.05" length="0.2"/></geometry></collision>
  </link>
  <link name="slider">
    <inertial><mass value="0.5"/><inertia ixx="0.002" ixy="0" ixz="0" iyy="0.002" iyz="0" izz="0.003"/></inertial>
    <collision><geometry><cylinder radius="0.03" length="0.1"/></geometry></collision>
  </link>
  <link name="tool"/>
  <joint name="j1" type="continuous"><parent link="base"/><child link="arm"/><origin xyz="0 0 0.1" rpy="0 0 0"/><axis xyz="0 0 1"/><limit effort="10" velocity="2"/><dynamics damping="0.1" friction="0"/></joint>
  <joint name="j2" type="prismatic"><parent link="arm"/><child link="slider"/><origin xyz="0 0 0.2" rpy="0.1 0 0"/><axis xyz="1 0 0"/><limit lower="-0.1" upper="0.1" effort="20" velocity="0.5"/></joint>
  <joint name="j3" type="fixed"><parent link="slider"/><child link="tool"/><origin xyz="0 0 0.05"/></joint>
</robot>
