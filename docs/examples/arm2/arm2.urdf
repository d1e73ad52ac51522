<?xml version="1.0"?>
<!-- arm2: a two-link arm hanging from a fixed base (the docs/robot-description.md example, not a shipped
     robot).  Shoulder and elbow are hinges about y; at zero the arm hangs along -z, gravity points down -z
     (msk's default gravity).  Lengths [m], masses [kg], inertia [kg m^2] about the link's centre of mass. -->
<robot name="arm2">
  <link name="base"/>
  <link name="upper_arm">
    <inertial>
      <origin xyz="0 0 -0.14" rpy="0 0 0"/>
      <mass value="0.8"/>
      <inertia ixx="6.0e-3" ixy="0" ixz="0" iyy="6.0e-3" iyz="0" izz="3.0e-4"/>
    </inertial>
  </link>
  <link name="forearm">
    <inertial>
      <origin xyz="0 0 -0.11" rpy="0 0 0"/>
      <mass value="0.5"/>
      <inertia ixx="2.5e-3" ixy="0" ixz="0" iyy="2.5e-3" iyz="0" izz="1.5e-4"/>
    </inertial>
  </link>
  <joint name="shoulder" type="revolute">
    <parent link="base"/>
    <child link="upper_arm"/>
    <origin xyz="0 0 0" rpy="0 0 0"/>
    <axis xyz="0 1 0"/>
    <limit lower="-1.0" upper="1.2" effort="20" velocity="5"/>
  </joint>
  <joint name="elbow" type="revolute">
    <parent link="upper_arm"/>
    <child link="forearm"/>
    <origin xyz="0 0 -0.28" rpy="0 0 0"/>
    <axis xyz="0 1 0"/>
    <limit lower="-1.8" upper="0.0" effort="20" velocity="5"/>
  </joint>
</robot>
