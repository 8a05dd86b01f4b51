<?xml version="1.0"?>
<!-- A holonomic base reduced to its planar degrees of freedom: prismatic x, prismatic y and a
     revolute yaw joint, each under velocity control with a force limit. The camera link sits
     on the yaw axis with its optical axis pointing up (+z), so the camera frame is the robot
     frame lifted by camera_height. Masses and inertias follow a KUKA youBot base (about 20 kg,
     0.58 m x 0.38 m footprint); see docs/dynamics.md. -->
<robot name="holonomic_base">
  <link name="world">
    <inertial><mass value="0"/><inertia ixx="0" iyy="0" izz="0" ixy="0" ixz="0" iyz="0"/></inertial>
  </link>
  <link name="slide_x">
    <inertial><mass value="0.01"/><inertia ixx="1e-5" iyy="1e-5" izz="1e-5" ixy="0" ixz="0" iyz="0"/></inertial>
  </link>
  <link name="slide_y">
    <inertial><mass value="0.01"/><inertia ixx="1e-5" iyy="1e-5" izz="1e-5" ixy="0" ixz="0" iyz="0"/></inertial>
  </link>
  <link name="chassis">
    <inertial>
      <origin xyz="0 0 0.05"/>
      <mass value="20.0"/>
      <inertia ixx="0.26" iyy="0.58" izz="0.80" ixy="0" ixz="0" iyz="0"/>
    </inertial>
    <visual>
      <origin xyz="0 0 0.05"/>
      <geometry><box size="0.58 0.38 0.1"/></geometry>
      <material name="grey"><color rgba="0.4 0.4 0.4 1"/></material>
    </visual>
  </link>
  <link name="camera">
    <inertial><mass value="0.01"/><inertia ixx="1e-6" iyy="1e-6" izz="1e-6" ixy="0" ixz="0" iyz="0"/></inertial>
  </link>
  <joint name="x" type="prismatic">
    <parent link="world"/><child link="slide_x"/>
    <axis xyz="1 0 0"/>
    <limit lower="-100" upper="100" effort="1000" velocity="10"/>
  </joint>
  <joint name="y" type="prismatic">
    <parent link="slide_x"/><child link="slide_y"/>
    <axis xyz="0 1 0"/>
    <limit lower="-100" upper="100" effort="1000" velocity="10"/>
  </joint>
  <joint name="yaw" type="continuous">
    <parent link="slide_y"/><child link="chassis"/>
    <axis xyz="0 0 1"/>
    <limit effort="1000" velocity="10"/>
  </joint>
  <joint name="camera_mount" type="fixed">
    <parent link="chassis"/><child link="camera"/>
    <origin xyz="0 0 0.25"/>
  </joint>
</robot>
