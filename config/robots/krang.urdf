<robot name="krang">
  <link name="LWheel">
    <inertial>
      <origin xyz="0 0 0" rpy="0 0 0" />
      <mass value="4.66" />
      <inertia ixx="0.0848827" ixy="0" ixz="0" iyy="0.102019" iyz="0" izz="0.0848827" />
    </inertial>
    <visual>
      <origin xyz="0 0 0" rpy="1.5707963268 0 3.673205e-06" />
      <geometry>
        <cylinder length="0.08" radius="0.275" />
      </geometry>
    </visual>
    <collision>
      <origin xyz="0 0 0" rpy="1.5707963268 0 3.673205e-06" />
      <geometry>
        <cylinder length="0.08" radius="0.275" />
      </geometry>
    </collision>
  </link>
  <link name="RWheel">
    <inertial>
      <origin xyz="0 0 0" rpy="0 0 0" />
      <mass value="4.66" />
      <inertia ixx="0.0848827" ixy="0" ixz="0" iyy="0.102019" iyz="0" izz="0.0848827" />
    </inertial>
    <visual>
      <origin xyz="0 0 0" rpy="1.5707963268 0 3.673205e-06" />
      <geometry>
        <cylinder length="0.08" radius="0.275" />
      </geometry>
    </visual>
    <collision>
      <origin xyz="0 0 0" rpy="1.5707963268 0 3.673205e-06" />
      <geometry>
        <cylinder length="0.08" radius="0.275" />
      </geometry>
    </collision>
  </link>
  <link name="base_link">
    <inertial>
      <origin xyz="-0.076721 0.004128 0.00194" rpy="0 0 0" />
      <mass value="75.767" />
      <inertia ixx="1.2335" ixy="0.0037" ixz="0.0113" iyy="2.9427" iyz="-0.0001" izz="2.4034" />
    </inertial>
    <visual>
      <origin xyz="-0.0063 0.00125 0.2097395" rpy="1.5707963268 0 -1.5707963268" />
      <geometry>
        <box size="0.6 0.71048 0.32860" />
      </geometry>
    </visual>
    <collision>
      <origin xyz="-0.0063 0.00125 0.2097395" rpy="1.5707963268 0 -1.5707963268" />
      <geometry>
        <box size="0.6 0.71048 0.32860" />
      </geometry>
    </collision>
  </link>
  <link name="Spine">
    <inertial>
      <origin xyz="-0.080526 0.051222 0.000345" rpy="0 0 0" />
      <mass value="14.006" />
      <inertia ixx="0.2328" ixy="0.1548" ixz="0.006" iyy="0.5601" iyz="-0.0003" izz="0.53" />
    </inertial>
    <visual>
      <origin xyz="-0.103887 0.026 0.23" rpy="1.5707963268 0 -1.5707963268" />
      <geometry>
        <box size="0.1340 0.60000 0.14097" />
      </geometry>
    </visual>
    <collision>
      <origin xyz="-0.103887 0.026 0.23" rpy="1.5707963268 0 -1.5707963268" />
      <geometry>
        <box size="0.1340 0.60000 0.14097" />
      </geometry>
    </collision>
  </link>
  <link name="Bracket">
    <inertial>
      <origin xyz="0.005972 0 0.076445" rpy="0 0 0" />
      <mass value="6.533" />
      <inertia ixx="0.0987" ixy="0" ixz="0" iyy="0.1003" iyz="0" izz="0.0214" />
    </inertial>
    <visual>
      <origin xyz="0.028053 -0.0012875 0.0882" rpy="1.5707963268 0 -1.5707963268" />
      <geometry>
        <box size="0.2815 0.18 0.22611" />
      </geometry>
    </visual>
    <collision>
      <origin xyz="0.028053 -0.0012875 0.0882" rpy="1.5707963268 0 -1.5707963268" />
      <geometry>
        <box size="0.2815 0.18 0.22611" />
      </geometry>
    </collision>
  </link>
  <link name="L1">
    <inertial>
      <origin xyz="0 -0.0217 -0.0691" rpy="0 0 0" />
      <mass value="7.35" />
      <inertia ixx="0.043" ixy="0" ixz="0" iyy="0.0381" iyz="-0.0104" izz="0.0187" />
    </inertial>
    <visual>
      <origin xyz="0 -0.015 -0.080866" rpy="1.5707963268 0 -1.5707963268" />
      <geometry>
        <box size="0.16 0.29367 0.13188" />
      </geometry>
    </visual>
    <collision>
      <origin xyz="0 -0.015 -0.080866" rpy="1.5707963268 0 -1.5707963268" />
      <geometry>
        <box size="0.16 0.29367 0.13188" />
      </geometry>
    </collision>
  </link>
  <link name="L2">
    <inertial>
      <origin xyz="0 -0.0269 -0.0548" rpy="0 0 0" />
      <mass value="6.1405" />
      <inertia ixx="0.035" ixy="0" ixz="0" iyy="0.032" iyz="-0.0097" izz="0.0134" />
    </inertial>
    <visual>
      <origin xyz="0 -0.017042 -0.058309" rpy="1.5707963268 0 -1.5707963268" />
      <geometry>
        <box size="0.14591 0.24658 0.13" />
      </geometry>
    </visual>
    <collision>
      <origin xyz="0 -0.017042 -0.058309" rpy="1.5707963268 0 -1.5707963268" />
      <geometry>
        <box size="0.14591 0.24658 0.13" />
      </geometry>
    </collision>
  </link>
  <link name="L3">
    <inertial>
      <origin xyz="0 -0.0188 -0.00619" rpy="0 0 0" />
      <mass value="4.531" />
      <inertia ixx="0.0204" ixy="0" ixz="0" iyy="0.018" iyz="-0.005" izz="0.0084" />
    </inertial>
    <visual>
      <origin xyz="0 -0.014 -0.075113" rpy="1.5707963268 0 -1.5707963268" />
      <geometry>
        <box size="0.13800 0.26217 0.11189" />
      </geometry>
    </visual>
    <collision>
      <origin xyz="0 -0.014 -0.075113" rpy="1.5707963268 0 -1.5707963268" />
      <geometry>
        <box size="0.13800 0.26217 0.11189" />
      </geometry>
    </collision>
  </link>
  <link name="L4">
    <inertial>
      <origin xyz="0 -0.0238 -0.0484" rpy="0 0 0" />
      <mass value="3.2245" />
      <inertia ixx="0.0145" ixy="0" ixz="0" iyy="0.0133" iyz="-0.004" izz="0.0049" />
    </inertial>
    <visual>
      <origin xyz="0 -0.0182 -0.05205" rpy="1.5707963268 0 -1.5707963268" />
      <geometry>
        <box size="0.12960 0.2141 0.11" />
      </geometry>
    </visual>
    <collision>
      <origin xyz="0 -0.0182 -0.05205" rpy="1.5707963268 0 -1.5707963268" />
      <geometry>
        <box size="0.12960 0.2141 0.11" />
      </geometry>
    </collision>
  </link>
  <link name="L5">
    <inertial>
      <origin xyz="0 -0.0166 -0.0494" rpy="0 0 0" />
      <mass value="2.318" />
      <inertia ixx="0.0072" ixy="0" ixz="0" iyy="0.0063" iyz="-0.0017" izz="0.0029" />
    </inertial>
    <visual>
      <origin xyz="-4.25e-05 -0.0145115 -0.0571105" rpy="1.5707963268 0 -1.5707963268" />
      <geometry>
        <box size="0.117977 0.204179 0.089915" />
      </geometry>
    </visual>
    <collision>
      <origin xyz="-4.25e-05 -0.0145115 -0.0571105" rpy="1.5707963268 0 -1.5707963268" />
      <geometry>
        <box size="0.117977 0.204179 0.089915" />
      </geometry>
    </collision>
  </link>
  <link name="L6">
    <inertial>
      <origin xyz="0 -0.0232 -0.0377" rpy="0 0 0" />
      <mass value="2.318" />
      <inertia ixx="0.008" ixy="0" ixz="0" iyy="0.0071" iyz="-0.002" izz="0.0029" />
    </inertial>
    <visual>
      <origin xyz="0 -0.0175015 -0.0481615" rpy="1.5707963268 0 -1.5707963268" />
      <geometry>
        <box size="0.111977 0.185277 0.089" />
      </geometry>
    </visual>
    <collision>
      <origin xyz="0 -0.0175015 -0.0481615" rpy="1.5707963268 0 -1.5707963268" />
      <geometry>
        <box size="0.111977 0.185277 0.089" />
      </geometry>
    </collision>
  </link>
  <link name="lGripper">
    <inertial>
      <origin xyz="-0.1055 0 0" rpy="0 0 0" />
      <mass value="2.3838" />
      <inertia ixx="0.0027" ixy="0" ixz="0" iyy="0.0104" iyz="0" izz="0.0108" />
    </inertial>
    <visual>
      <origin xyz="-0.02615 0 0" rpy="-1.5707963268 -1.57079265359 1.5707963268" />
      <geometry>
        <box size="0.08 0.112 0.2025" />
      </geometry>
    </visual>
    <collision>
      <origin xyz="-0.02615 0 0" rpy="-1.5707963268 -1.57079265359 1.5707963268" />
      <geometry>
        <box size="0.08 0.112 0.2025" />
      </geometry>
    </collision>
  </link>
  <link name="R1">
    <inertial>
      <origin xyz="0 -0.0217 -0.0691" rpy="0 0 0" />
      <mass value="7.35" />
      <inertia ixx="0.043" ixy="0" ixz="0" iyy="0.0381" iyz="-0.0104" izz="0.0187" />
    </inertial>
    <visual>
      <origin xyz="0 -0.015 -0.080866" rpy="1.5707963268 0 -1.5707963268" />
      <geometry>
        <box size="0.16 0.29367 0.13188" />
      </geometry>
    </visual>
    <collision>
      <origin xyz="0 -0.015 -0.080866" rpy="1.5707963268 0 -1.5707963268" />
      <geometry>
        <box size="0.16 0.29367 0.13188" />
      </geometry>
    </collision>
  </link>
  <link name="R2">
    <inertial>
      <origin xyz="0 -0.0269 -0.0548" rpy="0 0 0" />
      <mass value="6.1405" />
      <inertia ixx="0.035" ixy="0" ixz="0" iyy="0.032" iyz="-0.0097" izz="0.0134" />
    </inertial>
    <visual>
      <origin xyz="0 -0.017042 -0.058309" rpy="1.5707963268 0 -1.5707963268" />
      <geometry>
        <box size="0.14591 0.24658 0.13" />
      </geometry>
    </visual>
    <collision>
      <origin xyz="0 -0.017042 -0.058309" rpy="1.5707963268 0 -1.5707963268" />
      <geometry>
        <box size="0.14591 0.24658 0.13" />
      </geometry>
    </collision>
  </link>
  <link name="R3">
    <inertial>
      <origin xyz="0 -0.0188 -0.00619" rpy="0 0 0" />
      <mass value="4.531" />
      <inertia ixx="0.0204" ixy="0" ixz="0" iyy="0.018" iyz="-0.005" izz="0.0084" />
    </inertial>
    <visual>
      <origin xyz="0 -0.014 -0.075113" rpy="1.5707963268 0 -1.5707963268" />
      <geometry>
        <box size="0.13800 0.26217 0.11189" />
      </geometry>
    </visual>
    <collision>
      <origin xyz="0 -0.014 -0.075113" rpy="1.5707963268 0 -1.5707963268" />
      <geometry>
        <box size="0.13800 0.26217 0.11189" />
      </geometry>
    </collision>
  </link>
  <link name="R4">
    <inertial>
      <origin xyz="0 -0.0238 -0.0484" rpy="0 0 0" />
      <mass value="3.2245" />
      <inertia ixx="0.0145" ixy="0" ixz="0" iyy="0.0133" iyz="-0.004" izz="0.0049" />
    </inertial>
    <visual>
      <origin xyz="0 -0.0182 -0.05205" rpy="1.5707963268 0 -1.5707963268" />
      <geometry>
        <box size="0.12960 0.2141 0.11" />
      </geometry>
    </visual>
    <collision>
      <origin xyz="0 -0.0182 -0.05205" rpy="1.5707963268 0 -1.5707963268" />
      <geometry>
        <box size="0.12960 0.2141 0.11" />
      </geometry>
    </collision>
  </link>
  <link name="R5">
    <inertial>
      <origin xyz="0 -0.0166 -0.0494" rpy="0 0 0" />
      <mass value="2.318" />
      <inertia ixx="0.0072" ixy="0" ixz="0" iyy="0.0063" iyz="-0.0017" izz="0.0029" />
    </inertial>
    <visual>
      <origin xyz="-4.25e-05 -0.0145115 -0.0571105" rpy="1.5707963268 0 -1.5707963268" />
      <geometry>
        <box size="0.117977 0.204179 0.089915" />
      </geometry>
    </visual>
    <collision>
      <origin xyz="-4.25e-05 -0.0145115 -0.0571105" rpy="1.5707963268 0 -1.5707963268" />
      <geometry>
        <box size="0.117977 0.204179 0.089915" />
      </geometry>
    </collision>
  </link>
  <link name="R6">
    <inertial>
      <origin xyz="0 -0.0232 -0.0377" rpy="0 0 0" />
      <mass value="2.318" />
      <inertia ixx="0.008" ixy="0" ixz="0" iyy="0.0071" iyz="-0.002" izz="0.0029" />
    </inertial>
    <visual>
      <origin xyz="0 -0.0175015 -0.0481615" rpy="1.5707963268 0 -1.5707963268" />
      <geometry>
        <box size="0.111977 0.185277 0.089" />
      </geometry>
    </visual>
    <collision>
      <origin xyz="0 -0.0175015 -0.0481615" rpy="1.5707963268 0 -1.5707963268" />
      <geometry>
        <box size="0.111977 0.185277 0.089" />
      </geometry>
    </collision>
  </link>
  <link name="rGripper">
    <inertial>
      <origin xyz="-0.1055 0 0" rpy="0 0 0" />
      <mass value="2.3838" />
      <inertia ixx="0.0027" ixy="0" ixz="0" iyy="0.0104" iyz="0" izz="0.0108" />
    </inertial>
    <visual>
      <origin xyz="-0.02615 0 0" rpy="-1.5707963268 -1.57079265359 1.5707963268" />
      <geometry>
        <box size="0.08 0.112 0.2025" />
      </geometry>
    </visual>
    <collision>
      <origin xyz="-0.02615 0 0" rpy="-1.5707963268 -1.57079265359 1.5707963268" />
      <geometry>
        <box size="0.08 0.112 0.2025" />
      </geometry>
    </collision>
  </link>
  <joint name="JLWheel" type="continuous">
    <parent link="base_link" />
    <child link="LWheel" />
    <origin xyz="0 0.3575 0" rpy="0 0 0" />
    <axis xyz="0 1 0" />
    <limit effort="150" velocity="12" />
  </joint>
  <joint name="JRWheel" type="continuous">
    <parent link="base_link" />
    <child link="RWheel" />
    <origin xyz="0 -0.3575 0" rpy="0 0 0" />
    <axis xyz="0 1 0" />
    <limit effort="150" velocity="12" />
  </joint>
  <joint name="JWaist" type="revolute">
    <parent link="base_link" />
    <child link="Spine" />
    <origin xyz="0.091 -0.0225 0.499" rpy="0 0 0" />
    <axis xyz="0 1 0" />
    <limit effort="600" velocity="1" lower="0" upper="2.7" />
  </joint>
  <joint name="JTorso" type="revolute">
    <parent link="Spine" />
    <child link="Bracket" />
    <origin xyz="-0.1088 0.0285 0.584" rpy="0 0 -3.14158530718" />
    <axis xyz="0 0 -1" />
    <limit effort="150" velocity="1" lower="-0.8" upper="0.8" />
  </joint>
  <joint name="LJ1" type="revolute">
    <parent link="Bracket" />
    <child link="L1" />
    <origin xyz="0 -0.2823 0.0845" rpy="-1.5708 7.34641e-06 3.14159265356" />
    <axis xyz="0 0 -1" />
    <limit effort="200" velocity="1.2" lower="-3.1416" upper="3.1416" />
  </joint>
  <joint name="LJ2" type="revolute">
    <parent link="L1" />
    <child link="L2" />
    <origin xyz="0 0 0" rpy="-3.14159265359 -0.00159265359 -0.00159265359" />
    <axis xyz="0 1 0" />
    <limit effort="200" velocity="1.2" lower="-2.094" upper="2.094" />
  </joint>
  <joint name="LJ3" type="revolute">
    <parent link="L2" />
    <child link="L3" />
    <origin xyz="0 0 -0.328" rpy="-3.14159265359 -7.34641e-06 -7.34641e-06" />
    <axis xyz="0 0 -1" />
    <limit effort="100" velocity="1.5" lower="-4.7124" upper="4.7124" />
  </joint>
  <joint name="LJ4" type="revolute">
    <parent link="L3" />
    <child link="L4" />
    <origin xyz="0 0 0" rpy="3.14159265359 7.34641e-06 7.34641e-06" />
    <axis xyz="0 1 0" />
    <limit effort="100" velocity="1.5" lower="-2.094" upper="2.094" />
  </joint>
  <joint name="LJ5" type="revolute">
    <parent link="L4" />
    <child link="L5" />
    <origin xyz="0 0 -0.2765" rpy="3.14159265359 7.34641e-06 7.34641e-06" />
    <axis xyz="0 0 -1" />
    <limit effort="40" velocity="2" lower="-4.7124" upper="4.7124" />
  </joint>
  <joint name="LJ6" type="revolute">
    <parent link="L5" />
    <child link="L6" />
    <origin xyz="0 0 0" rpy="3.14158530718 0 0" />
    <axis xyz="0 1 0" />
    <limit effort="40" velocity="2" lower="-2.094" upper="2.094" />
  </joint>
  <joint name="LJFT" type="revolute">
    <parent link="L6" />
    <child link="lGripper" />
    <origin xyz="0 0 -0.2" rpy="-3.14159265355 -1.57079265359 1.57080734638" />
    <axis xyz="1 0 0" />
    <limit effort="15" velocity="2.5" lower="-4.7124" upper="4.7124" />
  </joint>
  <joint name="RJ1" type="revolute">
    <parent link="Bracket" />
    <child link="R1" />
    <origin xyz="0 0.2823 0.0845" rpy="-1.5708 0 0" />
    <axis xyz="0 0 -1" />
    <limit effort="200" velocity="1.2" lower="-4.7124" upper="4.7124" />
  </joint>
  <joint name="RJ2" type="revolute">
    <parent link="R1" />
    <child link="R2" />
    <origin xyz="0 0 0" rpy="-3.14159265359 -0.00159265359 -0.00159265359" />
    <axis xyz="0 1 0" />
    <limit effort="200" velocity="1.2" lower="-2.094" upper="2.094" />
  </joint>
  <joint name="RJ3" type="revolute">
    <parent link="R2" />
    <child link="R3" />
    <origin xyz="0 0 -0.328" rpy="-3.14159265359 -7.34641e-06 -7.34641e-06" />
    <axis xyz="0 0 -1" />
    <limit effort="100" velocity="1.5" lower="-4.7124" upper="4.7124" />
  </joint>
  <joint name="RJ4" type="revolute">
    <parent link="R3" />
    <child link="R4" />
    <origin xyz="0 0 0" rpy="3.14159265359 -7.34641e-06 7.34641e-06" />
    <axis xyz="0 1 0" />
    <limit effort="100" velocity="1.5" lower="-2.094" upper="2.094" />
  </joint>
  <joint name="RJ5" type="revolute">
    <parent link="R4" />
    <child link="R5" />
    <origin xyz="0 0 -0.2765" rpy="3.14159265359 7.34641e-06 7.34641e-06" />
    <axis xyz="0 0 -1" />
    <limit effort="40" velocity="2" lower="-4.7124" upper="4.7124" />
  </joint>
  <joint name="RJ6" type="revolute">
    <parent link="R5" />
    <child link="R6" />
    <origin xyz="0 0 0" rpy="3.14158530718 0 0" />
    <axis xyz="0 1 0" />
    <limit effort="40" velocity="2" lower="-2.094" upper="2.094" />
  </joint>
  <joint name="RJFT" type="revolute">
    <parent link="R6" />
    <child link="rGripper" />
    <origin xyz="0 0 -0.2" rpy="-3.14159265355 -1.57079265359 1.57080734638" />
    <axis xyz="1 0 0" />
    <limit effort="15" velocity="2.5" lower="-4.7124" upper="4.7124" />
  </joint>
  <link name="left_hand" />
  <joint name="left_hand_joint" type="fixed">
    <parent link="lGripper" />
    <child link="left_hand" />
    <origin xyz="0 0 0" rpy="1.5707963268 0 -1.5707963268" />
  </joint>
  <link name="right_hand" />
  <joint name="right_hand_joint" type="fixed">
    <parent link="rGripper" />
    <child link="right_hand" />
    <origin xyz="0 0 0" rpy="1.5707963268 0 -1.5707963268" />
  </joint>
</robot>
