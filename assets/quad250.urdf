<?xml version="1.0"?>
<!--
  quad250: a 250 g quadrotor for bullet_swarm, the Crazyflie 2.1 model (crazyflie21.urdf)
  scaled geometrically by 2.1 in length (our own model; see assets/README.md). Every number here
  is also in bullet_swarm/models/quadrotor/params.py (QUAD250, with the scaling laws), the one
  documented place for the drone's constants; tests/test_airframes.py checks that they agree.

  Frame: x forward, y left, z up; link origin = centre of mass. X layout, arm 0.0834 m, so the
  rotor centres are at (+-0.0589727, +-0.0589727) = arm / sqrt(2), rotor plane z = +0.0231 m.
  Rotor order as the Crazyflie's M1..M4: 0 front-right, 1 back-right, 2 back-left, 3 front-left.
  One link, the same shape indices as crazyflie21.urdf (0 body, 1-2 arms, 3-6 motor pods, 7-10
  rotor discs), loaded the same way (p.URDF_USE_INERTIA_FROM_FILE).
-->
<robot name="quad250">
  <material name="frame_grey"><color rgba="0.72 0.72 0.72 1"/></material>
  <material name="motor_dark"><color rgba="0.15 0.15 0.15 1"/></material>
  <material name="rotor_grey"><color rgba="0.55 0.55 0.55 1"/></material>

  <link name="base_link">
    <inertial>
      <origin xyz="0 0 0" rpy="0 0 0"/>
      <mass value="0.25"/>
      <inertia ixx="5.72e-4" ixy="0" ixz="0" iyy="5.72e-4" iyz="0" izz="8.86e-4"/>
    </inertial>

    <!-- Collision: the central body (PCB + battery) and the four rotor discs, so that
         particles from above hit a rotor, not only the centre. The arms lie under the box
         and the discs in plan view, so they need no shape of their own. -->
    <collision name="body">
      <origin xyz="0 0 -0.0084" rpy="0 0 0"/>
      <geometry><box size="0.063 0.063 0.034"/></geometry>
    </collision>
    <collision name="rotor0">
      <origin xyz="0.0589727 -0.0589727 0.0231" rpy="0 0 0"/>
      <geometry><cylinder radius="0.0485" length="0.002"/></geometry>
    </collision>
    <collision name="rotor1">
      <origin xyz="-0.0589727 -0.0589727 0.0231" rpy="0 0 0"/>
      <geometry><cylinder radius="0.0485" length="0.002"/></geometry>
    </collision>
    <collision name="rotor2">
      <origin xyz="-0.0589727 0.0589727 0.0231" rpy="0 0 0"/>
      <geometry><cylinder radius="0.0485" length="0.002"/></geometry>
    </collision>
    <collision name="rotor3">
      <origin xyz="0.0589727 0.0589727 0.0231" rpy="0 0 0"/>
      <geometry><cylinder radius="0.0485" length="0.002"/></geometry>
    </collision>

    <!-- Visual, in this order (the shape index used to colour the frame per agent):
         0 body, 1-2 arms, 3-6 motor pods, 7-10 rotor discs. -->
    <visual name="body">
      <origin xyz="0 0 -0.0084" rpy="0 0 0"/>
      <geometry><box size="0.063 0.063 0.025"/></geometry>
      <material name="frame_grey"/>
    </visual>
    <visual name="arm_fr_bl">
      <origin xyz="0 0 0.0042" rpy="0 0 -0.7853982"/>
      <geometry><box size="0.1668 0.0126 0.0084"/></geometry>
      <material name="frame_grey"/>
    </visual>
    <visual name="arm_fl_br">
      <origin xyz="0 0 0.0042" rpy="0 0 0.7853982"/>
      <geometry><box size="0.1668 0.0126 0.0084"/></geometry>
      <material name="frame_grey"/>
    </visual>
    <visual name="motor0">
      <origin xyz="0.0589727 -0.0589727 0.0042" rpy="0 0 0"/>
      <geometry><cylinder radius="0.0084" length="0.0336"/></geometry>
      <material name="motor_dark"/>
    </visual>
    <visual name="motor1">
      <origin xyz="-0.0589727 -0.0589727 0.0042" rpy="0 0 0"/>
      <geometry><cylinder radius="0.0084" length="0.0336"/></geometry>
      <material name="motor_dark"/>
    </visual>
    <visual name="motor2">
      <origin xyz="-0.0589727 0.0589727 0.0042" rpy="0 0 0"/>
      <geometry><cylinder radius="0.0084" length="0.0336"/></geometry>
      <material name="motor_dark"/>
    </visual>
    <visual name="motor3">
      <origin xyz="0.0589727 0.0589727 0.0042" rpy="0 0 0"/>
      <geometry><cylinder radius="0.0084" length="0.0336"/></geometry>
      <material name="motor_dark"/>
    </visual>
    <visual name="rotor0">
      <origin xyz="0.0589727 -0.0589727 0.0231" rpy="0 0 0"/>
      <geometry><cylinder radius="0.0485" length="0.001"/></geometry>
      <material name="rotor_grey"/>
    </visual>
    <visual name="rotor1">
      <origin xyz="-0.0589727 -0.0589727 0.0231" rpy="0 0 0"/>
      <geometry><cylinder radius="0.0485" length="0.001"/></geometry>
      <material name="rotor_grey"/>
    </visual>
    <visual name="rotor2">
      <origin xyz="-0.0589727 0.0589727 0.0231" rpy="0 0 0"/>
      <geometry><cylinder radius="0.0485" length="0.001"/></geometry>
      <material name="rotor_grey"/>
    </visual>
    <visual name="rotor3">
      <origin xyz="0.0589727 0.0589727 0.0231" rpy="0 0 0"/>
      <geometry><cylinder radius="0.0485" length="0.001"/></geometry>
      <material name="rotor_grey"/>
    </visual>
  </link>
</robot>
