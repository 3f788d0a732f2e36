<robot name="krang_planar">
  <link name="base_link">
    <inertial>
      <origin xyz="-0.076721 0 0.00194" rpy="0 0 0" />
      <mass value="75.767" />
      <inertia ixx="1.2335" ixy="0" ixz="0.0113" iyy="2.9427" iyz="0" izz="2.4034" />
    </inertial>
    <visual>
      <origin xyz="0.0455 0 0.2495" rpy="0 0 0" />
      <geometry>
        <box size="0.191 0.1 0.599" />
      </geometry>
    </visual>
    <collision>
      <origin xyz="0.0455 0 0.2495" rpy="0 0 0" />
      <geometry>
        <box size="0.191 0.1 0.599" />
      </geometry>
    </collision>
  </link>
  <link name="wheel">
    <inertial>
      <origin xyz="0 0 0" rpy="0 0 0" />
      <mass value="9.32" />
      <inertia ixx="1.36091965" ixy="0" ixz="0" iyy="0.204038" iyz="0" izz="1.36091965" />
    </inertial>
    <visual>
      <origin xyz="0 0 0" rpy="1.5707963268 0 0" />
      <geometry>
        <cylinder radius="0.275" length="0.08" />
      </geometry>
    </visual>
    <collision>
      <origin xyz="0 0 0" rpy="1.5707963268 0 0" />
      <geometry>
        <cylinder radius="0.275" length="0.08" />
      </geometry>
    </collision>
  </link>
  <link name="trunk">
    <inertial>
      <origin xyz="-0.091418892448 0 0.210308157895" rpy="0 0 0" />
      <mass value="20.539" />
      <inertia ixx="2.27498518391" ixy="0" ixz="0.106708718663" iyy="2.60680987761" iyz="0" izz="0.558924846616" />
    </inertial>
    <visual>
      <origin xyz="-0.054401036946 0 0.33425" rpy="0 0 0" />
      <geometry>
        <box size="0.208802073891 0.1 0.7685" />
      </geometry>
    </visual>
    <collision>
      <origin xyz="-0.054401036946 0 0.33425" rpy="0 0 0" />
      <geometry>
        <box size="0.208802073891 0.1 0.7685" />
      </geometry>
    </collision>
  </link>
  <link name="upper_arm">
    <inertial>
      <origin xyz="-1.548e-09 0 -0.012704202932" rpy="0 0 0" />
      <mass value="26.981" />
      <inertia ixx="0.274524080436" ixy="0" ixz="2.95657161631e-07" iyy="0.242914652441" iyz="0" izz="0.0800095318055" />
    </inertial>
    <visual>
      <origin xyz="-0.000262399559 0 0.163999790077" rpy="0 0 0" />
      <geometry>
        <box size="0.100524799119 0.1 0.427999580155" />
      </geometry>
    </visual>
    <collision>
      <origin xyz="-0.000262399559 0 0.163999790077" rpy="0 0 0" />
      <geometry>
        <box size="0.100524799119 0.1 0.427999580155" />
      </geometry>
    </collision>
  </link>
  <link name="forearm">
    <inertial>
      <origin xyz="1.5183e-07 0 0.016506837436" rpy="0 0 0" />
      <mass value="15.511" />
      <inertia ixx="0.0878838137323" ixy="0" ixz="-1.15879942184e-07" iyy="0.0738277266675" iyz="0" izz="0.0334561885446" />
    </inertial>
    <visual>
      <origin xyz="-0.000219168351 0 0.138249826273" rpy="0 0 0" />
      <geometry>
        <box size="0.100438336702 0.1 0.376499652546" />
      </geometry>
    </visual>
    <collision>
      <origin xyz="-0.000219168351 0 0.138249826273" rpy="0 0 0" />
      <geometry>
        <box size="0.100438336702 0.1 0.376499652546" />
      </geometry>
    </collision>
  </link>
  <link name="wrist">
    <inertial>
      <origin xyz="-5.5099e-08 0 -0.005850089853" rpy="0 0 0" />
      <mass value="9.272" />
      <inertia ixx="0.0517580302465" ixy="0" ixz="-2.10600251407e-07" iyy="0.0443849994246" iyz="0" izz="0.0153731011938" />
    </inertial>
    <visual>
      <origin xyz="-0.000159263933 0 0.099999873166" rpy="0 0 0" />
      <geometry>
        <box size="0.100318527866 0.1 0.299999746332" />
      </geometry>
    </visual>
    <collision>
      <origin xyz="-0.000159263933 0 0.099999873166" rpy="0 0 0" />
      <geometry>
        <box size="0.100318527866 0.1 0.299999746332" />
      </geometry>
    </collision>
  </link>
  <link name="gripper">
    <inertial>
      <origin xyz="7.75039e-07 0 0.105499864945" rpy="0 0 0" />
      <mass value="4.7676" />
      <inertia ixx="0.0207999626212" ixy="0" ixz="-1.13132208767e-07" iyy="0.0216001338079" iyz="0" izz="0.00540017528622" />
    </inertial>
    <visual>
      <origin xyz="0 0 0" rpy="0 0 0" />
      <geometry>
        <box size="0.1 0.1 0.1" />
      </geometry>
    </visual>
    <collision>
      <origin xyz="0 0 0" rpy="0 0 0" />
      <geometry>
        <box size="0.1 0.1 0.1" />
      </geometry>
    </collision>
  </link>
  <link name="hand" />
  <joint name="JWheel" type="continuous">
    <parent link="base_link" />
    <child link="wheel" />
    <origin xyz="0 0 0" rpy="0 0 0" />
    <axis xyz="0 1 0" />
    <limit effort="300" velocity="12" />
  </joint>
  <joint name="JWaist" type="revolute">
    <parent link="base_link" />
    <child link="trunk" />
    <origin xyz="0.091 0 0.499" rpy="0 0 0" />
    <axis xyz="0 1 0" />
    <limit effort="600" velocity="1" lower="0" upper="2.7" />
  </joint>
  <joint name="JShoulder" type="revolute">
    <parent link="trunk" />
    <child link="upper_arm" />
    <origin xyz="-0.108802073891 0 0.6685" rpy="0 0 0" />
    <axis xyz="0 1 0" />
    <limit effort="400" velocity="1.2" lower="-3.14159" upper="3.14159" />
  </joint>
  <joint name="JElbow" type="revolute">
    <parent link="upper_arm" />
    <child link="forearm" />
    <origin xyz="-0.000524799119 0 0.327999580155" rpy="0 0 0" />
    <axis xyz="0 1 0" />
    <limit effort="200" velocity="1.5" lower="-3.14159" upper="3.14159" />
  </joint>
  <joint name="JWrist" type="revolute">
    <parent link="forearm" />
    <child link="wrist" />
    <origin xyz="-0.000438336702 0 0.276499652546" rpy="0 0 0" />
    <axis xyz="0 1 0" />
    <limit effort="80" velocity="2" lower="-3.14159" upper="3.14159" />
  </joint>
  <joint name="JFlange" type="revolute">
    <parent link="wrist" />
    <child link="gripper" />
    <origin xyz="-0.000318527866 0 0.199999746332" rpy="0 0 0" />
    <axis xyz="0 1 0" />
    <limit effort="80" velocity="2" lower="-3.14159" upper="3.14159" />
  </joint>
  <joint name="hand_joint" type="fixed">
    <parent link="gripper" />
    <child link="hand" />
    <origin xyz="0 0 0" rpy="0 0 0" />
    <axis xyz="0 1 0" />
  </joint>
</robot>
