<?xml version="1.0"?>
<!-- Unitree Go2 class quadruped, written for legged-rl from published dimensions and masses
     (hip offsets, 0.213 m thigh and calf, link masses and inertias, joint and torque limits).
     Frames: base x forward, y left, z up. Collision shapes are primitives: box trunk, box thighs,
     cylinder calves, sphere feet (r 0.022). The foot mass (0.04 kg) is merged into the calf so
     that each *_foot link is an empty frame on a fixed joint (the loader drops it, saving a body). -->
<robot name="go2">
  <link name="base">
    <inertial>
      <origin xyz="0.021112 0 -0.005366" rpy="0 0 0"/>
      <mass value="6.921"/>
      <inertia ixx="0.02448" ixy="0.00012166" ixz="0.0014849" iyy="0.098077" iyz="-0.0000312" izz="0.107"/>
    </inertial>
    <collision>
      <origin xyz="0 0 0" rpy="0 0 0"/>
      <geometry><box size="0.3762 0.0935 0.114"/></geometry>
    </collision>
    <collision>
      <origin xyz="0.285 0 0.01" rpy="0 0 0"/>
      <geometry><sphere radius="0.047"/></geometry>
    </collision>
  </link>

  <joint name="FR_hip_joint" type="revolute">
    <origin xyz="0.1934 -0.0465 0" rpy="0 0 0"/>
    <parent link="base"/>
    <child link="FR_hip"/>
    <axis xyz="1 0 0"/>
    <limit lower="-1.0472" upper="1.0472" effort="23.7" velocity="30.1"/>
  </joint>
  <link name="FR_hip">
    <inertial>
      <origin xyz="-0.0054 -0.00194 -0.000105" rpy="0 0 0"/>
      <mass value="0.678"/>
      <inertia ixx="0.00048" ixy="0" ixz="0" iyy="0.000884" iyz="0" izz="0.000596"/>
    </inertial>
  </link>
  <joint name="FR_thigh_joint" type="revolute">
    <origin xyz="0 -0.0955 0" rpy="0 0 0"/>
    <parent link="FR_hip"/>
    <child link="FR_thigh"/>
    <axis xyz="0 1 0"/>
    <limit lower="-1.5708" upper="3.4907" effort="23.7" velocity="30.1"/>
  </joint>
  <link name="FR_thigh">
    <inertial>
      <origin xyz="-0.00374 0.0223 -0.0327" rpy="0 0 0"/>
      <mass value="1.152"/>
      <inertia ixx="0.00584" ixy="0" ixz="0" iyy="0.0058" iyz="0" izz="0.00103"/>
    </inertial>
    <collision>
      <origin xyz="0 0 -0.1065" rpy="0 1.5708 0"/>
      <geometry><box size="0.213 0.0245 0.034"/></geometry>
    </collision>
  </link>
  <joint name="FR_calf_joint" type="revolute">
    <origin xyz="0 0 -0.213" rpy="0 0 0"/>
    <parent link="FR_thigh"/>
    <child link="FR_calf"/>
    <axis xyz="0 1 0"/>
    <limit lower="-2.7227" upper="-0.83776" effort="45.4" velocity="20.07"/>
  </joint>
  <link name="FR_calf">
    <!-- calf 0.154 kg @ (0.00548, -+0.000975, -0.115) merged with the foot 0.04 kg @ (-0.002, 0, -0.213) -->
    <inertial>
      <origin xyz="0.003937 0.000774 -0.13521" rpy="0 0 0"/>
      <mass value="0.194"/>
      <inertia ixx="0.001393" ixy="0" ixz="0" iyy="0.001414" iyz="0" izz="0.0000424"/>
    </inertial>
    <collision>
      <origin xyz="0 0 -0.1" rpy="0 0 0"/>
      <geometry><cylinder radius="0.012" length="0.14"/></geometry>
    </collision>
    <collision>
      <origin xyz="-0.002 0 -0.213" rpy="0 0 0"/>
      <geometry><sphere radius="0.022"/></geometry>
    </collision>
  </link>
  <joint name="FR_foot_joint" type="fixed">
    <origin xyz="0 0 -0.213" rpy="0 0 0"/>
    <parent link="FR_calf"/>
    <child link="FR_foot"/>
  </joint>
  <link name="FR_foot"/>

  <joint name="FL_hip_joint" type="revolute">
    <origin xyz="0.1934 0.0465 0" rpy="0 0 0"/>
    <parent link="base"/>
    <child link="FL_hip"/>
    <axis xyz="1 0 0"/>
    <limit lower="-1.0472" upper="1.0472" effort="23.7" velocity="30.1"/>
  </joint>
  <link name="FL_hip">
    <inertial>
      <origin xyz="-0.0054 0.00194 -0.000105" rpy="0 0 0"/>
      <mass value="0.678"/>
      <inertia ixx="0.00048" ixy="0" ixz="0" iyy="0.000884" iyz="0" izz="0.000596"/>
    </inertial>
  </link>
  <joint name="FL_thigh_joint" type="revolute">
    <origin xyz="0 0.0955 0" rpy="0 0 0"/>
    <parent link="FL_hip"/>
    <child link="FL_thigh"/>
    <axis xyz="0 1 0"/>
    <limit lower="-1.5708" upper="3.4907" effort="23.7" velocity="30.1"/>
  </joint>
  <link name="FL_thigh">
    <inertial>
      <origin xyz="-0.00374 -0.0223 -0.0327" rpy="0 0 0"/>
      <mass value="1.152"/>
      <inertia ixx="0.00584" ixy="0" ixz="0" iyy="0.0058" iyz="0" izz="0.00103"/>
    </inertial>
    <collision>
      <origin xyz="0 0 -0.1065" rpy="0 1.5708 0"/>
      <geometry><box size="0.213 0.0245 0.034"/></geometry>
    </collision>
  </link>
  <joint name="FL_calf_joint" type="revolute">
    <origin xyz="0 0 -0.213" rpy="0 0 0"/>
    <parent link="FL_thigh"/>
    <child link="FL_calf"/>
    <axis xyz="0 1 0"/>
    <limit lower="-2.7227" upper="-0.83776" effort="45.4" velocity="20.07"/>
  </joint>
  <link name="FL_calf">
    <!-- calf 0.154 kg @ (0.00548, -+0.000975, -0.115) merged with the foot 0.04 kg @ (-0.002, 0, -0.213) -->
    <inertial>
      <origin xyz="0.003937 -0.000774 -0.13521" rpy="0 0 0"/>
      <mass value="0.194"/>
      <inertia ixx="0.001393" ixy="0" ixz="0" iyy="0.001414" iyz="0" izz="0.0000424"/>
    </inertial>
    <collision>
      <origin xyz="0 0 -0.1" rpy="0 0 0"/>
      <geometry><cylinder radius="0.012" length="0.14"/></geometry>
    </collision>
    <collision>
      <origin xyz="-0.002 0 -0.213" rpy="0 0 0"/>
      <geometry><sphere radius="0.022"/></geometry>
    </collision>
  </link>
  <joint name="FL_foot_joint" type="fixed">
    <origin xyz="0 0 -0.213" rpy="0 0 0"/>
    <parent link="FL_calf"/>
    <child link="FL_foot"/>
  </joint>
  <link name="FL_foot"/>

  <joint name="RR_hip_joint" type="revolute">
    <origin xyz="-0.1934 -0.0465 0" rpy="0 0 0"/>
    <parent link="base"/>
    <child link="RR_hip"/>
    <axis xyz="1 0 0"/>
    <limit lower="-1.0472" upper="1.0472" effort="23.7" velocity="30.1"/>
  </joint>
  <link name="RR_hip">
    <inertial>
      <origin xyz="0.0054 -0.00194 -0.000105" rpy="0 0 0"/>
      <mass value="0.678"/>
      <inertia ixx="0.00048" ixy="0" ixz="0" iyy="0.000884" iyz="0" izz="0.000596"/>
    </inertial>
  </link>
  <joint name="RR_thigh_joint" type="revolute">
    <origin xyz="0 -0.0955 0" rpy="0 0 0"/>
    <parent link="RR_hip"/>
    <child link="RR_thigh"/>
    <axis xyz="0 1 0"/>
    <limit lower="-0.5236" upper="4.5379" effort="23.7" velocity="30.1"/>
  </joint>
  <link name="RR_thigh">
    <inertial>
      <origin xyz="-0.00374 0.0223 -0.0327" rpy="0 0 0"/>
      <mass value="1.152"/>
      <inertia ixx="0.00584" ixy="0" ixz="0" iyy="0.0058" iyz="0" izz="0.00103"/>
    </inertial>
    <collision>
      <origin xyz="0 0 -0.1065" rpy="0 1.5708 0"/>
      <geometry><box size="0.213 0.0245 0.034"/></geometry>
    </collision>
  </link>
  <joint name="RR_calf_joint" type="revolute">
    <origin xyz="0 0 -0.213" rpy="0 0 0"/>
    <parent link="RR_thigh"/>
    <child link="RR_calf"/>
    <axis xyz="0 1 0"/>
    <limit lower="-2.7227" upper="-0.83776" effort="45.4" velocity="20.07"/>
  </joint>
  <link name="RR_calf">
    <!-- calf 0.154 kg @ (0.00548, -+0.000975, -0.115) merged with the foot 0.04 kg @ (-0.002, 0, -0.213) -->
    <inertial>
      <origin xyz="0.003937 0.000774 -0.13521" rpy="0 0 0"/>
      <mass value="0.194"/>
      <inertia ixx="0.001393" ixy="0" ixz="0" iyy="0.001414" iyz="0" izz="0.0000424"/>
    </inertial>
    <collision>
      <origin xyz="0 0 -0.1" rpy="0 0 0"/>
      <geometry><cylinder radius="0.012" length="0.14"/></geometry>
    </collision>
    <collision>
      <origin xyz="-0.002 0 -0.213" rpy="0 0 0"/>
      <geometry><sphere radius="0.022"/></geometry>
    </collision>
  </link>
  <joint name="RR_foot_joint" type="fixed">
    <origin xyz="0 0 -0.213" rpy="0 0 0"/>
    <parent link="RR_calf"/>
    <child link="RR_foot"/>
  </joint>
  <link name="RR_foot"/>

  <joint name="RL_hip_joint" type="revolute">
    <origin xyz="-0.1934 0.0465 0" rpy="0 0 0"/>
    <parent link="base"/>
    <child link="RL_hip"/>
    <axis xyz="1 0 0"/>
    <limit lower="-1.0472" upper="1.0472" effort="23.7" velocity="30.1"/>
  </joint>
  <link name="RL_hip">
    <inertial>
      <origin xyz="0.0054 0.00194 -0.000105" rpy="0 0 0"/>
      <mass value="0.678"/>
      <inertia ixx="0.00048" ixy="0" ixz="0" iyy="0.000884" iyz="0" izz="0.000596"/>
    </inertial>
  </link>
  <joint name="RL_thigh_joint" type="revolute">
    <origin xyz="0 0.0955 0" rpy="0 0 0"/>
    <parent link="RL_hip"/>
    <child link="RL_thigh"/>
    <axis xyz="0 1 0"/>
    <limit lower="-0.5236" upper="4.5379" effort="23.7" velocity="30.1"/>
  </joint>
  <link name="RL_thigh">
    <inertial>
      <origin xyz="-0.00374 -0.0223 -0.0327" rpy="0 0 0"/>
      <mass value="1.152"/>
      <inertia ixx="0.00584" ixy="0" ixz="0" iyy="0.0058" iyz="0" izz="0.00103"/>
    </inertial>
    <collision>
      <origin xyz="0 0 -0.1065" rpy="0 1.5708 0"/>
      <geometry><box size="0.213 0.0245 0.034"/></geometry>
    </collision>
  </link>
  <joint name="RL_calf_joint" type="revolute">
    <origin xyz="0 0 -0.213" rpy="0 0 0"/>
    <parent link="RL_thigh"/>
    <child link="RL_calf"/>
    <axis xyz="0 1 0"/>
    <limit lower="-2.7227" upper="-0.83776" effort="45.4" velocity="20.07"/>
  </joint>
  <link name="RL_calf">
    <!-- calf 0.154 kg @ (0.00548, -+0.000975, -0.115) merged with the foot 0.04 kg @ (-0.002, 0, -0.213) -->
    <inertial>
      <origin xyz="0.003937 -0.000774 -0.13521" rpy="0 0 0"/>
      <mass value="0.194"/>
      <inertia ixx="0.001393" ixy="0" ixz="0" iyy="0.001414" iyz="0" izz="0.0000424"/>
    </inertial>
    <collision>
      <origin xyz="0 0 -0.1" rpy="0 0 0"/>
      <geometry><cylinder radius="0.012" length="0.14"/></geometry>
    </collision>
    <collision>
      <origin xyz="-0.002 0 -0.213" rpy="0 0 0"/>
      <geometry><sphere radius="0.022"/></geometry>
    </collision>
  </link>
  <joint name="RL_foot_joint" type="fixed">
    <origin xyz="0 0 -0.213" rpy="0 0 0"/>
    <parent link="RL_calf"/>
    <child link="RL_foot"/>
  </joint>
  <link name="RL_foot"/>
</robot>
