<?xml version="1.0"?>
<!-- PT1300 robot description, body set "paper", generated from pt1300.yaml by `pt1300 urdf`: do not edit. Payload not included (a run-time parameter). -->
<robot name="pt1300">
  <link name="base_link" />
  <link name="carrier_turret" />
  <link name="main_arm">
    <inertial>
      <origin xyz="0.5760000000000001 0.0 0.0" rpy="0.0 0.0 0.0" />
      <mass value="120.0" />
      <inertia ixx="2.0" ixy="0.0" ixz="0.0" iyy="18.0" iyz="0.0" izz="18.0" />
    </inertial>
  </link>
  <link name="carrier_3" />
  <link name="forearm">
    <inertial>
      <origin xyz="0.35 0.0 0.0" rpy="0.0 0.0 0.0" />
      <mass value="100.0" />
      <inertia ixx="1.5" ixy="0.0" ixz="0.0" iyy="20.0" iyz="0.0" izz="20.0" />
    </inertial>
  </link>
  <link name="carrier_7" />
  <link name="end_effector">
    <inertial>
      <origin xyz="0.0 0.0 0.0" rpy="0.0 0.0 0.0" />
      <mass value="80.0" />
      <inertia ixx="0.0" ixy="0.0" ixz="0.0" iyy="0.0" iyz="0.0" izz="0.0" />
    </inertial>
  </link>
  <link name="flange" />
  <link name="tool0" />
  <link name="drive_crank">
    <inertial>
      <origin xyz="-0.2 0.0 0.0" rpy="0.0 0.0 0.0" />
      <mass value="40.0" />
      <inertia ixx="0.3" ixy="0.0" ixz="0.0" iyy="1.5" iyz="0.0" izz="1.5" />
    </inertial>
  </link>
  <link name="carrier_5" />
  <link name="drive_link">
    <inertial>
      <origin xyz="0.64 0.0 0.0" rpy="0.0 0.0 0.0" />
      <mass value="25.0" />
      <inertia ixx="0.1" ixy="0.0" ixz="0.0" iyy="3.5" iyz="0.0" izz="3.5" />
    </inertial>
  </link>
  <joint name="joint_1" type="revolute">
    <parent link="base_link" />
    <child link="carrier_turret" />
    <origin xyz="0.0 0.0 0.0" rpy="0.0 0.0 0.0" />
    <axis xyz="0.0 0.0 1.0" />
    <limit lower="-3.141592653589793" upper="3.141592653589793" velocity="2.27" effort="8000.0" />
  </joint>
  <joint name="joint_2" type="revolute">
    <parent link="carrier_turret" />
    <child link="main_arm" />
    <origin xyz="0.3 0.0 0.8" rpy="0.0 0.0 0.0" />
    <axis xyz="0.0 -1.0 0.0" />
    <limit lower="0.5235987755982988" upper="2.443460952792061" velocity="2.27" effort="14000.0" />
  </joint>
  <joint name="joint_2_mimic_carrier_3" type="revolute">
    <parent link="main_arm" />
    <child link="carrier_3" />
    <origin xyz="1.28 0.0 0.0" rpy="0.0 0.0 0.0" />
    <axis xyz="0.0 -1.0 0.0" />
    <limit lower="-2.443460952792061" upper="-0.5235987755982988" velocity="2.27" effort="14000.0" />
    <mimic joint="joint_2" multiplier="-1.0" offset="0.0" />
  </joint>
  <joint name="joint_3" type="revolute">
    <parent link="carrier_3" />
    <child link="forearm" />
    <origin xyz="0.0 0.0 0.0" rpy="0.0 0.0 0.0" />
    <axis xyz="0.0 -1.0 0.0" />
    <limit lower="-1.5707963267948966" upper="0.7853981633974483" velocity="2.27" effort="14000.0" />
  </joint>
  <joint name="joint_3_mimic_carrier_7" type="revolute">
    <parent link="forearm" />
    <child link="carrier_7" />
    <origin xyz="1.35 0.0 0.0" rpy="0.0 0.0 0.0" />
    <axis xyz="0.0 -1.0 0.0" />
    <limit lower="-0.7853981633974483" upper="1.5707963267948966" velocity="2.27" effort="14000.0" />
    <mimic joint="joint_3" multiplier="-1.0" offset="0.0" />
  </joint>
  <joint name="carrier_7-end_effector" type="fixed">
    <parent link="carrier_7" />
    <child link="end_effector" />
    <origin xyz="0.26000000000000006 0.0 -0.247" rpy="0.0 0.0 0.0" />
  </joint>
  <joint name="joint_4" type="revolute">
    <parent link="carrier_7" />
    <child link="flange" />
    <origin xyz="0.26000000000000006 0.0 -0.247" rpy="0.0 1.5707963267948966 0.0" />
    <axis xyz="-1.0 0.0 0.0" />
    <limit lower="-6.283185307179586" upper="6.283185307179586" velocity="5.2" effort="1500.0" />
  </joint>
  <joint name="flange-tool0" type="fixed">
    <parent link="flange" />
    <child link="tool0" />
    <origin xyz="0.0 0.0 0.0" rpy="0.0 1.5707963267948966 0.0" />
  </joint>
  <joint name="joint_3_mimic_drive_crank" type="revolute">
    <parent link="carrier_turret" />
    <child link="drive_crank" />
    <origin xyz="0.3 0.0 0.8" rpy="0.0 0.0 0.0" />
    <axis xyz="0.0 -1.0 0.0" />
    <limit lower="-1.5707963267948966" upper="0.7853981633974483" velocity="2.27" effort="14000.0" />
    <mimic joint="joint_3" multiplier="1.0" offset="0.0" />
  </joint>
  <joint name="joint_3_mimic_carrier_5" type="revolute">
    <parent link="drive_crank" />
    <child link="carrier_5" />
    <origin xyz="-0.4 0.0 0.0" rpy="0.0 0.0 0.0" />
    <axis xyz="0.0 -1.0 0.0" />
    <limit lower="-0.7853981633974483" upper="1.5707963267948966" velocity="2.27" effort="14000.0" />
    <mimic joint="joint_3" multiplier="-1.0" offset="0.0" />
  </joint>
  <joint name="joint_2_mimic_drive_link" type="revolute">
    <parent link="carrier_5" />
    <child link="drive_link" />
    <origin xyz="0.0 0.0 0.0" rpy="0.0 0.0 0.0" />
    <axis xyz="0.0 -1.0 0.0" />
    <limit lower="0.5235987755982988" upper="2.443460952792061" velocity="2.27" effort="14000.0" />
    <mimic joint="joint_2" multiplier="1.0" offset="0.0" />
  </joint>
</robot>
