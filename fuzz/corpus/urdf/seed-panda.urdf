<?xml version="1.0"?>
<!--
  Franka Emika Panda arm (panda_arm, no hand) written for zenarm from the published
  numbers in shared/PANDA_FACTS.md (Franka's description package and interface spec).
  Units: metres, radians, kilograms, seconds, newton-metres.

  Collision geometry: URDF <capsule radius length> elements (as read by urdf-rs, PyBullet
  and Gazebo; not part of ROS urdfdom's core). "length" is the segment between the two
  sphere centres. A capsule's axis is the local z of its <origin> frame, so an x-axis
  capsule is rotated by rpy="0 pi/2 0". The link7 capsules were published in a frame
  rotated by yaw = pi/4 about link7's z; their origins below fold that rotation in.

  Acceleration and jerk limits, which URDF cannot hold, live in panda.limits.toml beside
  this file. No meshes: the arm is its capsules.
-->
<robot name="panda">
  <link name="panda_link0">
    <inertial>
      <origin xyz="-0.0172 0.0004 0.0745" rpy="0 0 0"/>
      <mass value="2.3966"/>
      <inertia ixx="0.009" ixy="0" ixz="0.002" iyy="0.0115" iyz="0" izz="0.0085"/>
    </inertial>
    <!-- link0: axis x -->
    <collision name="link0">
      <origin xyz="-0.075 0 0.06" rpy="0 1.5707963267948966 0"/>
      <geometry><capsule radius="0.06" length="0.03"/></geometry>
    </collision>
  </link>
  <link name="panda_link1">
    <inertial>
      <origin xyz="0.00033 -0.02204 -0.04762" rpy="0 0 0"/>
      <mass value="2.7907"/>
      <inertia ixx="0.01564782655" ixy="5.31236e-06" ixz="-3.676721e-05" iyy="0.01439883526" iyz="-0.00248480843" izz="0.00500443991"/>
    </inertial>
    <!-- link1: axis z -->
    <collision name="link1">
      <origin xyz="0 0 -0.1915" rpy="0 0 0"/>
      <geometry><capsule radius="0.06" length="0.283"/></geometry>
    </collision>
  </link>
  <link name="panda_link2">
    <inertial>
      <origin xyz="0.00038 -0.09211 0.01908" rpy="0 0 0"/>
      <mass value="2.542"/>
      <inertia ixx="0.01662427728" ixy="3.086077e-05" ixz="8.3594e-06" iyy="0.00462501261" iyz="0.0035589983" izz="0.01545124526"/>
    </inertial>
    <!-- link2: axis z -->
    <collision name="link2">
      <origin xyz="0 0 0" rpy="0 0 0"/>
      <geometry><capsule radius="0.06" length="0.12"/></geometry>
    </collision>
  </link>
  <link name="panda_link3">
    <inertial>
      <origin xyz="0.05152 0.01696 -0.02971" rpy="0 0 0"/>
      <mass value="2.2513"/>
      <inertia ixx="0.00631741992" ixy="0.00097309955" ixz="0.00292525834" iyy="0.00866285493" iyz="0.00093469224" izz="0.00657804051"/>
    </inertial>
    <!-- link3: axis z -->
    <collision name="link3">
      <origin xyz="0 0 -0.145" rpy="0 0 0"/>
      <geometry><capsule radius="0.06" length="0.15"/></geometry>
    </collision>
  </link>
  <link name="panda_link4">
    <inertial>
      <origin xyz="-0.05113 0.05825 0.01698" rpy="0 0 0"/>
      <mass value="2.2037"/>
      <!-- Repaired: the published tensor (ixx="0.00784585566" ixy="-0.00339591957"
           ixz="0.00158704074" iyy="0.00649543136" iyz="-0.00181477884" izz="0.01003079917")
           has principal moments 0.00368, 0.00796 and 0.01274 kg m^2, whose two smaller sum to
           less than the largest: no rigid body has that, and MuJoCo refuses the file. The two
           smaller moments are raised by half the 0.00110 kg m^2 deficit each (to 0.00423 and
           0.00851; the least change that satisfies the inequality), the principal axes, the
           mass and the centre of mass kept, then rounded to 11 decimals with 1e-10 kg m^2 to
           spare (zenarm_model::inertia::repair; the print_the_repaired_link4_tensor test in
           services/model/tests/loading.rs prints these numbers). -->
      <inertia ixx="0.00822357627" ixy="-0.00324246366" ixz="0.00138273740" iyy="0.00690976202" iyz="-0.00163339750" izz="0.01033988680"/>
    </inertial>
    <!-- link4: axis z -->
    <collision name="link4">
      <origin xyz="0 0 0" rpy="0 0 0"/>
      <geometry><capsule radius="0.06" length="0.12"/></geometry>
    </collision>
  </link>
  <link name="panda_link5">
    <inertial>
      <origin xyz="-0.00005 0.03730 -0.09280" rpy="0 0 0"/>
      <mass value="2.2855"/>
      <inertia ixx="0.02297014781" ixy="-9.49345e-06" ixz="-2.063156e-05" iyy="0.02095060919" iyz="0.00382345782" izz="0.00430606551"/>
    </inertial>
    <!-- link5_a: axis z -->
    <collision name="link5_a">
      <origin xyz="0 0 -0.26" rpy="0 0 0"/>
      <geometry><capsule radius="0.06" length="0.1"/></geometry>
    </collision>
    <!-- link5_b: axis z -->
    <collision name="link5_b">
      <origin xyz="0 0.08 -0.13" rpy="0 0 0"/>
      <geometry><capsule radius="0.025" length="0.14"/></geometry>
    </collision>
  </link>
  <link name="panda_link6">
    <inertial>
      <origin xyz="0.06572 -0.00371 0.00153" rpy="0 0 0"/>
      <mass value="1.353"/>
      <inertia ixx="0.00087964522" ixy="-0.00021487814" ixz="-0.00011911662" iyy="0.00277796968" iyz="1.274322e-05" izz="0.00286701969"/>
    </inertial>
    <!-- link6: axis z -->
    <collision name="link6">
      <origin xyz="0 0 -0.03" rpy="0 0 0"/>
      <geometry><capsule radius="0.05" length="0.08"/></geometry>
    </collision>
  </link>
  <link name="panda_link7">
    <inertial>
      <origin xyz="0.00089 -0.00044 0.05491" rpy="0 0 0"/>
      <mass value="0.35973"/>
      <inertia ixx="0.00019541063" ixy="1.65231e-06" ixz="1.48826e-06" iyy="0.00019210361" iyz="-1.31132e-06" izz="0.00017936256"/>
    </inertial>
    <!-- link7_a: axis z of the yaw-pi/4 frame (= link z) -->
    <collision name="link7_a">
      <origin xyz="0 0 0.01" rpy="0 0 0.7853981633974483"/>
      <geometry><capsule radius="0.04" length="0.14"/></geometry>
    </collision>
    <!-- link7_b: axis x of the yaw-pi/4 frame: centre (0.06, 0, 0.082) there -->
    <collision name="link7_b">
      <origin xyz="0.042426406871192854 0.042426406871192854 0.082" rpy="0 1.5707963267948966 0.7853981633974483"/>
      <geometry><capsule radius="0.03" length="0.01"/></geometry>
    </collision>
  </link>
  <link name="panda_link8">
  </link>
  <joint name="panda_joint1" type="revolute">
    <parent link="panda_link0"/>
    <child link="panda_link1"/>
    <origin xyz="0 0 0.333" rpy="0 0 0"/>
    <axis xyz="0 0 1"/>
    <limit lower="-2.8973" upper="2.8973" velocity="2.175" effort="87"/>
    <dynamics damping="0.003" friction="0.2"/>
  </joint>
  <joint name="panda_joint2" type="revolute">
    <parent link="panda_link1"/>
    <child link="panda_link2"/>
    <origin xyz="0 0 0" rpy="-1.5707963267948966 0 0"/>
    <axis xyz="0 0 1"/>
    <limit lower="-1.7628" upper="1.7628" velocity="2.175" effort="87"/>
    <dynamics damping="0.003" friction="0.2"/>
  </joint>
  <joint name="panda_joint3" type="revolute">
    <parent link="panda_link2"/>
    <child link="panda_link3"/>
    <origin xyz="0 -0.316 0" rpy="1.5707963267948966 0 0"/>
    <axis xyz="0 0 1"/>
    <limit lower="-2.8973" upper="2.8973" velocity="2.175" effort="87"/>
    <dynamics damping="0.003" friction="0.2"/>
  </joint>
  <joint name="panda_joint4" type="revolute">
    <parent link="panda_link3"/>
    <child link="panda_link4"/>
    <origin xyz="0.0825 0 0" rpy="1.5707963267948966 0 0"/>
    <axis xyz="0 0 1"/>
    <limit lower="-3.0718" upper="-0.0698" velocity="2.175" effort="87"/>
    <dynamics damping="0.003" friction="0.2"/>
  </joint>
  <joint name="panda_joint5" type="revolute">
    <parent link="panda_link4"/>
    <child link="panda_link5"/>
    <origin xyz="-0.0825 0.384 0" rpy="-1.5707963267948966 0 0"/>
    <axis xyz="0 0 1"/>
    <limit lower="-2.8973" upper="2.8973" velocity="2.61" effort="12"/>
    <dynamics damping="0.003" friction="0.2"/>
  </joint>
  <joint name="panda_joint6" type="revolute">
    <parent link="panda_link5"/>
    <child link="panda_link6"/>
    <origin xyz="0 0 0" rpy="1.5707963267948966 0 0"/>
    <axis xyz="0 0 1"/>
    <limit lower="-0.0175" upper="3.7525" velocity="2.61" effort="12"/>
    <dynamics damping="0.003" friction="0.2"/>
  </joint>
  <joint name="panda_joint7" type="revolute">
    <parent link="panda_link6"/>
    <child link="panda_link7"/>
    <origin xyz="0.088 0 0" rpy="1.5707963267948966 0 0"/>
    <axis xyz="0 0 1"/>
    <limit lower="-2.8973" upper="2.8973" velocity="2.61" effort="12"/>
    <dynamics damping="0.003" friction="0.2"/>
  </joint>
  <!-- The flange: the end effector the report tracks. -->
  <joint name="panda_joint8" type="fixed">
    <parent link="panda_link7"/>
    <child link="panda_link8"/>
    <origin xyz="0 0 0.107" rpy="0 0 0"/>
  </joint>
</robot>
