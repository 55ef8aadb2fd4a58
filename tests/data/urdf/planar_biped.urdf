<?xml version="1.0"?>
<!-- snapopt test: a planar biped, every revolute joint about +y -->
<robot name="planar_biped">
  <link name="pelvis">
    <inertial>
      <origin xyz="0 0 0.05" rpy="0 0 0"/>
      <mass value="10"/>
      <inertia ixx="0.1" ixy="0" ixz="0" iyy="0.1" iyz="0" izz="0.1"/>
    </inertial>
  </link>
  <link name="torso">
    <inertial>
      <origin xyz="0 0 0.3" rpy="0 0 0"/>
      <mass value="20"/>
      <inertia ixx="0.5" ixy="0" ixz="0" iyy="0.5" iyz="0" izz="0.5"/>
    </inertial>
  </link>
  <joint name="torso_pitch" type="revolute">
    <parent link="pelvis"/>
    <child link="torso"/>
    <origin xyz="0 0 0.1" rpy="0 0 0"/>
    <axis xyz="0 1 0"/>
    <limit lower="-0.5" upper="0.5" effort="100" velocity="10"/>
  </joint>
  <link name="l_thigh">
    <inertial>
      <origin xyz="0 0.0 -0.2" rpy="0 0 0"/>
      <mass value="5"/>
      <inertia ixx="0.05" ixy="0" ixz="0" iyy="0.05" iyz="0" izz="0.05"/>
    </inertial>
  </link>
  <joint name="l_hip" type="revolute">
    <parent link="pelvis"/>
    <child link="l_thigh"/>
    <origin xyz="0 0.1 0" rpy="0 0 0"/>
    <axis xyz="0 1 0"/>
    <limit lower="-1.5" upper="1.0" effort="100" velocity="10"/>
  </joint>
  <link name="l_shank">
    <inertial>
      <origin xyz="0 0 -0.2" rpy="0 0 0"/>
      <mass value="3"/>
      <inertia ixx="0.03" ixy="0" ixz="0" iyy="0.03" iyz="0" izz="0.03"/>
    </inertial>
  </link>
  <joint name="l_knee" type="revolute">
    <parent link="l_thigh"/>
    <child link="l_shank"/>
    <origin xyz="0 0 -0.4" rpy="0 0 0"/>
    <axis xyz="0 1 0"/>
    <limit lower="0.0" upper="2.5" effort="100" velocity="10"/>
  </joint>
  <link name="l_foot">
    <inertial>
      <origin xyz="0.03 0 -0.04" rpy="0 0 0"/>
      <mass value="1"/>
      <inertia ixx="0.004" ixy="0" ixz="0" iyy="0.004" iyz="0" izz="0.004"/>
    </inertial>
    <collision>
      <origin xyz="0.03 0 -0.055" rpy="0 0 0"/>
      <geometry><box size="0.2 0.1 0.05"/></geometry>
    </collision>
  </link>
  <joint name="l_ankle" type="revolute">
    <parent link="l_shank"/>
    <child link="l_foot"/>
    <origin xyz="0 0 -0.4" rpy="0 0 0"/>
    <axis xyz="0 1 0"/>
    <limit lower="-0.8" upper="0.6" effort="100" velocity="10"/>
  </joint>
  <link name="l_sole">

  </link>
  <joint name="l_sole_fix" type="fixed">
    <parent link="l_foot"/>
    <child link="l_sole"/>
    <origin xyz="0 0 -0.08" rpy="0 0 0"/>
  </joint>
  <link name="r_thigh">
    <inertial>
      <origin xyz="0 0.0 -0.2" rpy="0 0 0"/>
      <mass value="5"/>
      <inertia ixx="0.05" ixy="0" ixz="0" iyy="0.05" iyz="0" izz="0.05"/>
    </inertial>
  </link>
  <joint name="r_hip" type="revolute">
    <parent link="pelvis"/>
    <child link="r_thigh"/>
    <origin xyz="0 -0.1 0" rpy="0 0 0"/>
    <axis xyz="0 1 0"/>
    <limit lower="-1.5" upper="1.0" effort="100" velocity="10"/>
  </joint>
  <link name="r_shank">
    <inertial>
      <origin xyz="0 0 -0.2" rpy="0 0 0"/>
      <mass value="3"/>
      <inertia ixx="0.03" ixy="0" ixz="0" iyy="0.03" iyz="0" izz="0.03"/>
    </inertial>
  </link>
  <joint name="r_knee" type="revolute">
    <parent link="r_thigh"/>
    <child link="r_shank"/>
    <origin xyz="0 0 -0.4" rpy="0 0 0"/>
    <axis xyz="0 1 0"/>
    <limit lower="0.0" upper="2.5" effort="100" velocity="10"/>
  </joint>
  <link name="r_foot">
    <inertial>
      <origin xyz="0.03 0 -0.04" rpy="0 0 0"/>
      <mass value="1"/>
      <inertia ixx="0.004" ixy="0" ixz="0" iyy="0.004" iyz="0" izz="0.004"/>
    </inertial>
    <collision>
      <origin xyz="0.03 0 -0.055" rpy="0 0 0"/>
      <geometry><box size="0.2 0.1 0.05"/></geometry>
    </collision>
  </link>
  <joint name="r_ankle" type="revolute">
    <parent link="r_shank"/>
    <child link="r_foot"/>
    <origin xyz="0 0 -0.4" rpy="0 0 0"/>
    <axis xyz="0 1 0"/>
    <limit lower="-0.8" upper="0.6" effort="100" velocity="10"/>
  </joint>
  <link name="r_sole">

  </link>
  <joint name="r_sole_fix" type="fixed">
    <parent link="r_foot"/>
    <child link="r_sole"/>
    <origin xyz="0 0 -0.08" rpy="0 0 0"/>
  </joint>
</robot>
