<!--
  UR5 model of the source thesis (SPEC.md section 2; thesis Tables 2-1, 2-2 and (2-24)).

  Construction (standard DH, T_i = Rz(q_i) Tz(d_i) Tx(a_i) Rx(alpha_i), thesis (2-1)):
  body "link{i}" carries joint i about its local z axis; its frame is DH frame i-1.
  The child body "link{i+1}" sits at pos = (a_i, 0, d_i), quat = Rx(alpha_i), so that
  after joint i turns, body i+1's frame is DH frame i.  Link i's inertial therefore lives
  in body "link{i}" at (a_i, 0, d_i) + Rx(alpha_i) com_i with orientation Rx(alpha_i)
  (com_i and the diagonal inertia are given in DH frame i by the thesis).

  Traps kept out (SPEC.md section 2): angles are radians (compiler angle="radian"),
  joints are unlimited in the dynamics (limited="false"; the range below is read by
  ur5jax as the optimiser bound, thesis Table 4-3: +-2 pi), no damping, no armature,
  contacts disabled, so mj_inverse returns the rigid-body torque.

  Collision geometry: one capsule per link segment between consecutive DH frame origins,
  plus the shoulder (0.135 m along joint 2) and elbow (0.1175 m back along joint 3)
  offsets of the real arm, read from the link COMs of Table 2-2.  Radii (m): shoulder
  column, shoulder offset and upper arm 0.06; elbow offset and forearm 0.05; wrist links
  0.045 (the housing radii of UR5's CB3 drawings, rounded up).  Geoms carry no contact
  (contype=0 conaffinity=0): ur5jax runs its own capsule-sphere check.  Geoms named
  "*_floor_exempt" are the ones mounted on the floor and skip the floor constraint.

  Differences from Universal Robots' published CB3 values (a3 = -0.39225 m,
  d1 = 0.089159 m, forearm 2.33 kg, other COMs): this file keeps the thesis's numbers.
-->
<mujoco model="ur5_thesis">
  <compiler angle="radian" autolimits="false"/>
  <option gravity="0 0 -9.81" timestep="0.002">
    <flag contact="disable"/>
  </option>

  <default>
    <joint type="hinge" axis="0 0 1" limited="false" range="-6.283185307179586 6.283185307179586"
           damping="0" armature="0"/>
    <geom type="capsule" contype="0" conaffinity="0" group="1" mass="0"/>
  </default>

  <!--
    Drive train of every joint (SPEC.md section 6, thesis figure 4-3 and (4-4)..(4-10)),
    one entry per joint 1..6.  The thesis gives no values; these are catalogue-based:
    joints 1-3: Harmonic Drive CSG-25-100 (rho 100, eta 0.80, J_g 0.413e-4 kg m^2,
    rated/peak output torque 140/204 N m, max input speed 5600 rpm) and a motor with
    J_m 1.81e-5 kg m^2, rated/peak 0.80/1.875 N m, 3000 rpm;
    joints 4-6: CSG-14-100 (rho 100, eta 0.75, J_g 0.033e-4, 14/36 N m, 8500 rpm) and a
    motor with J_m 0.50e-5, 0.15/0.373 N m, 3000 rpm.
    Check: T_m_max rho eta_g = 150 / 28 N m (UR5's published joint torque limits) and
    w_m_max / rho = pi rad/s (its joint speed limit).  Speeds in rad/s.
  -->
  <custom>
    <numeric name="drive_gear_ratio" data="100 100 100 100 100 100"/>
    <numeric name="drive_gear_efficiency" data="0.80 0.80 0.80 0.75 0.75 0.75"/>
    <numeric name="drive_gear_inertia" data="0.413e-4 0.413e-4 0.413e-4 0.033e-4 0.033e-4 0.033e-4"/>
    <numeric name="drive_gear_rated_torque" data="140 140 140 14 14 14"/>
    <numeric name="drive_gear_peak_torque" data="204 204 204 36 36 36"/>
    <numeric name="drive_gear_max_speed" data="586.4306 586.4306 586.4306 890.1179 890.1179 890.1179"/>
    <numeric name="drive_motor_inertia" data="1.81e-5 1.81e-5 1.81e-5 0.50e-5 0.50e-5 0.50e-5"/>
    <numeric name="drive_motor_rated_torque" data="0.80 0.80 0.80 0.15 0.15 0.15"/>
    <numeric name="drive_motor_peak_torque" data="1.875 1.875 1.875 0.373 0.373 0.373"/>
    <numeric name="drive_motor_max_speed" data="314.15927 314.15927 314.15927 314.15927 314.15927 314.15927"/>
  </custom>

  <worldbody>
    <geom name="base_floor_exempt" fromto="0 0 0 0 0 0.03" size="0.07" rgba="0.3 0.3 0.3 1"/>
    <!-- DH frame 0 = base frame -->
    <body name="link1" pos="0 0 0">
      <joint name="joint1"/>
      <!-- link 1: m 3.7, com (0,0,0) in frame 1, inertia (0.0084, 0.0064, 0.0084) -->
      <inertial pos="0 0 0.0892" quat="0.7071067811865476 0.7071067811865476 0 0" mass="3.7"
                diaginertia="0.0084 0.0064 0.0084"/>
      <geom name="shoulder_column_floor_exempt" fromto="0 0 0 0 0 0.0892" size="0.06"/>
      <geom name="shoulder_offset" fromto="0 0 0.0892 0 -0.135 0.0892" size="0.06"/>
      <!-- a1 = 0, d1 = 0.0892, alpha1 = pi/2 -->
      <body name="link2" pos="0 0 0.0892" quat="0.7071067811865476 0.7071067811865476 0 0">
        <joint name="joint2"/>
        <!-- link 2: m 8.393, com (0.2125, 0, 0.135), inertia (0.0078, 0.2100, 0.2100) -->
        <inertial pos="-0.2125 0 0.135" mass="8.393" diaginertia="0.0078 0.2100 0.2100"/>
        <geom name="upper_arm" fromto="0 0 0.135 -0.425 0 0.135" size="0.06"/>
        <geom name="elbow_offset" fromto="-0.425 0 0.135 -0.425 0 0.0175" size="0.05"/>
        <!-- a2 = -0.425, d2 = 0, alpha2 = 0 -->
        <body name="link3" pos="-0.425 0 0">
          <joint name="joint3"/>
          <!-- link 3: m 2.275, com (0.20625, 0, 0.0175), inertia (0.0016, 0.0462, 0.0462) -->
          <inertial pos="-0.18875 0 0.0175" mass="2.275" diaginertia="0.0016 0.0462 0.0462"/>
          <geom name="forearm" fromto="0 0 0.0175 -0.395 0 0.0175" size="0.05"/>
          <!-- a3 = -0.395, d3 = 0, alpha3 = 0 -->
          <body name="link4" pos="-0.395 0 0">
            <joint name="joint4"/>
            <!-- link 4: m 1.219, com (0, 0, -0.0025), inertia (0.0016, 0.0016, 0.0009) -->
            <inertial pos="0 0.0025 0.1093" quat="0.7071067811865476 0.7071067811865476 0 0"
                      mass="1.219" diaginertia="0.0016 0.0016 0.0009"/>
            <geom name="wrist1" fromto="0 0 0 0 0 0.1093" size="0.045"/>
            <!-- a4 = 0, d4 = 0.1093, alpha4 = pi/2 -->
            <body name="link5" pos="0 0 0.1093" quat="0.7071067811865476 0.7071067811865476 0 0">
              <joint name="joint5"/>
              <!-- link 5: m 1.219, com (0, 0, -0.0025), inertia (0.0016, 0.0016, 0.0009) -->
              <inertial pos="0 -0.0025 0.0948" quat="0.7071067811865476 -0.7071067811865476 0 0"
                        mass="1.219" diaginertia="0.0016 0.0016 0.0009"/>
              <geom name="wrist2" fromto="0 0 0 0 0 0.0948" size="0.045"/>
              <!-- a5 = 0, d5 = 0.0948, alpha5 = -pi/2 -->
              <body name="link6" pos="0 0 0.0948" quat="0.7071067811865476 -0.7071067811865476 0 0">
                <joint name="joint6"/>
                <!-- link 6: m 0.1879, com (0, 0, -0.0175), inertia (0.0001, 0.0001, 0.0001) -->
                <inertial pos="0 0 0.065" mass="0.1879" diaginertia="0.0001 0.0001 0.0001"/>
                <geom name="wrist3" fromto="0 0 0 0 0 0.0825" size="0.045"/>
                <!-- a6 = 0, d6 = 0.0825, alpha6 = 0: DH frame 6, the flange -->
                <site name="flange" pos="0 0 0.0825"/>
              </body>
            </body>
          </body>
        </body>
      </body>
    </body>
  </worldbody>
</mujoco>
