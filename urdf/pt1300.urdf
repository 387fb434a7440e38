<?xml version="1.0"?>
<!-- PT1300 robot description, body set "full", generated from pt1300.yaml by `pt1300 urdf`: do not edit. Payload not included (a run-time parameter). -->
<robot name="pt1300">
  <link name="base_link" />
  <link name="turret">
    <inertial>
      <origin xyz="0.0 0.0 0.4" rpy="0.0 0.0 0.0" />
      <mass value="700.0" />
      <inertia ixx="60.0" ixy="0.0" ixz="0.0" iyy="60.0" iyz="0.0" izz="90.0" />
    </inertial>
  </link>
  <link name="main_arm">
    <inertial>
      <origin xyz="0.5760000000000001 0.0 0.0" rpy="0.0 0.0 0.0" />
      <mass value="120.0" />
      <inertia ixx="2.0" ixy="0.0" ixz="0.0" iyy="18.0" iyz="0.0" izz="18.0" />
    </inertial>
  </link>
  <link name="levelling_plate">
    <inertial>
      <origin xyz="-0.15 0.0 0.0" rpy="0.0 0.0 0.0" />
      <mass value="20.0" />
      <inertia ixx="0.4" ixy="0.0" ixz="0.0" iyy="0.4" iyz="0.0" izz="0.6" />
    </inertial>
  </link>
  <link name="forearm">
    <inertial>
      <origin xyz="0.35 0.0 0.0" rpy="0.0 0.0 0.0" />
      <mass value="100.0" />
      <inertia ixx="1.5" ixy="0.0" ixz="0.0" iyy="20.0" iyz="0.0" izz="20.0" />
    </inertial>
  </link>
  <link name="wrist_housing">
    <inertial>
      <origin xyz="0.1 0.0 -0.1" rpy="0.0 0.0 0.0" />
      <mass value="60.0" />
      <inertia ixx="1.0" ixy="0.0" ixz="0.0" iyy="1.2" iyz="0.0" izz="0.9" />
    </inertial>
  </link>
  <link name="flange_gripper">
    <inertial>
      <origin xyz="0.0 0.0 0.0" rpy="0.0 0.0 0.0" />
      <mass value="80.0" />
      <inertia ixx="4.5" ixy="0.0" ixz="0.0" iyy="4.5" iyz="0.0" izz="8.0" />
    </inertial>
  </link>
  <link name="flange" />
  <link name="tool0" />
  <link name="upper_levelling_rod">
    <inertial>
      <origin xyz="0.675 0.0 0.0" rpy="0.0 0.0 0.0" />
      <mass value="12.0" />
      <inertia ixx="0.05" ixy="0.0" ixz="0.0" iyy="1.8" iyz="0.0" izz="1.8" />
    </inertial>
  </link>
  <link name="lower_levelling_rod">
    <inertial>
      <origin xyz="0.64 0.0 0.0" rpy="0.0 0.0 0.0" />
      <mass value="12.0" />
      <inertia ixx="0.05" ixy="0.0" ixz="0.0" iyy="1.6" iyz="0.0" izz="1.6" />
    </inertial>
  </link>
  <link name="drive_crank">
    <inertial>
      <origin xyz="-0.2 0.0 0.0" rpy="0.0 0.0 0.0" />
      <mass value="40.0" />
      <inertia ixx="0.3" ixy="0.0" ixz="0.0" iyy="1.5" iyz="0.0" izz="1.5" />
    </inertial>
  </link>
  <link name="carrier_9" />
  <link name="drive_link">
    <inertial>
      <origin xyz="0.64 0.0 0.0" rpy="0.0 0.0 0.0" />
      <mass value="25.0" />
      <inertia ixx="0.1" ixy="0.0" ixz="0.0" iyy="3.5" iyz="0.0" izz="3.5" />
    </inertial>
  </link>
  <joint name="joint_1" type="revolute">
    <parent link="base_link" />
    <child link="turret" />
    <origin xyz="0.0 0.0 0.0" rpy="0.0 0.0 0.0" />
    <axis xyz="0.0 0.0 1.0" />
    <limit lower="-3.141592653589793" upper="3.141592653589793" velocity="2.27" effort="8000.0" />
  </joint>
  <joint name="joint_2" type="revolute">
    <parent link="turret" />
    <child link="main_arm" />
    <origin xyz="0.3 0.0 0.8" rpy="0.0 0.0 0.0" />
    <axis xyz="0.0 -1.0 0.0" />
    <limit lower="0.5235987755982988" upper="2.443460952792061" velocity="2.27" effort="14000.0" />
  </joint>
  <joint name="joint_2_mimic_levelling_plate" type="revolute">
    <parent link="main_arm" />
    <child link="levelling_plate" />
    <origin xyz="1.28 0.0 0.0" rpy="0.0 0.0 0.0" />
    <axis xyz="0.0 -1.0 0.0" />
    <limit lower="-2.443460952792061" upper="-0.5235987755982988" velocity="2.27" effort="14000.0" />
    <mimic joint="joint_2" multiplier="-1.0" offset="0.0" />
  </joint>
  <joint name="joint_3" type="revolute">
    <parent link="levelling_plate" />
    <child link="forearm" />
    <origin xyz="0.0 0.0 0.0" rpy="0.0 0.0 0.0" />
    <axis xyz="0.0 -1.0 0.0" />
    <limit lower="-1.5707963267948966" upper="0.7853981633974483" velocity="2.27" effort="14000.0" />
  </joint>
  <joint name="joint_3_mimic_wrist_housing" type="revolute">
    <parent link="forearm" />
    <child link="wrist_housing" />
    <origin xyz="1.35 0.0 0.0" rpy="0.0 0.0 0.0" />
    <axis xyz="0.0 -1.0 0.0" />
    <limit lower="-0.7853981633974483" upper="1.5707963267948966" velocity="2.27" effort="14000.0" />
    <mimic joint="joint_3" multiplier="-1.0" offset="0.0" />
  </joint>
  <joint name="joint_4" type="revolute">
    <parent link="wrist_housing" />
    <child link="flange_gripper" />
    <origin xyz="0.26000000000000006 0.0 -0.247" rpy="0.0 0.0 0.0" />
    <axis xyz="0.0 0.0 1.0" />
    <limit lower="-6.283185307179586" upper="6.283185307179586" velocity="5.2" effort="1500.0" />
  </joint>
  <joint name="flange_gripper-flange" type="fixed">
    <parent link="flange_gripper" />
    <child link="flange" />
    <origin xyz="0.0 0.0 0.0" rpy="0.0 1.5707963267948966 0.0" />
  </joint>
  <joint name="flange-tool0" type="fixed">
    <parent link="flange" />
    <child link="tool0" />
    <origin xyz="0.0 0.0 0.0" rpy="0.0 1.5707963267948966 0.0" />
  </joint>
  <joint name="joint_3_mimic_upper_levelling_rod" type="revolute">
    <parent link="levelling_plate" />
    <child link="upper_levelling_rod" />
    <origin xyz="-0.2 0.0 -0.050000000000000044" rpy="0.0 0.0 0.0" />
    <axis xyz="0.0 -1.0 0.0" />
    <limit lower="-1.5707963267948966" upper="0.7853981633974483" velocity="2.27" effort="14000.0" />
    <mimic joint="joint_3" multiplier="1.0" offset="0.0" />
  </joint>
  <joint name="joint_2_mimic_lower_levelling_rod" type="revolute">
    <parent link="turret" />
    <child link="lower_levelling_rod" />
    <origin xyz="0.04999999999999999 0.0 0.8500000000000001" rpy="0.0 0.0 0.0" />
    <axis xyz="0.0 -1.0 0.0" />
    <limit lower="0.5235987755982988" upper="2.443460952792061" velocity="2.27" effort="14000.0" />
    <mimic joint="joint_2" multiplier="1.0" offset="0.0" />
  </joint>
  <joint name="joint_3_mimic_drive_crank" type="revolute">
    <parent link="turret" />
    <child link="drive_crank" />
    <origin xyz="0.3 0.0 0.8" rpy="0.0 0.0 0.0" />
    <axis xyz="0.0 -1.0 0.0" />
    <limit lower="-1.5707963267948966" upper="0.7853981633974483" velocity="2.27" effort="14000.0" />
    <mimic joint="joint_3" multiplier="1.0" offset="0.0" />
  </joint>
  <joint name="joint_3_mimic_carrier_9" type="revolute">
    <parent link="drive_crank" />
    <child link="carrier_9" />
    <origin xyz="-0.4 0.0 0.0" rpy="0.0 0.0 0.0" />
    <axis xyz="0.0 -1.0 0.0" />
    <limit lower="-0.7853981633974483" upper="1.5707963267948966" velocity="2.27" effort="14000.0" />
    <mimic joint="joint_3" multiplier="-1.0" offset="0.0" />
  </joint>
  <joint name="joint_2_mimic_drive_link" type="revolute">
    <parent link="carrier_9" />
    <child link="drive_link" />
    <origin xyz="0.0 0.0 0.0" rpy="0.0 0.0 0.0" />
    <axis xyz="0.0 -1.0 0.0" />
    <limit lower="0.5235987755982988" upper="2.443460952792061" velocity="2.27" effort="14000.0" />
    <mimic joint="joint_2" multiplier="1.0" offset="0.0" />
  </joint>
</robot>
