<!--
  tiltbot: the planar five-joint tilting robot of "A hybrid mechatronic tilting robot:
  modeling, trajectories, and control" (IFAC 2005), built against docs/conventions.md.

  Frames: world x horizontal (the paper's xi), z up (the paper's eta); the robot moves in the
  x-z plane and every hinge turns about (0, -1, 0), so a positive angle is counter-clockwise
  for the default camera, which looks along +y.

  Generalized coordinates q = (xi, eta, alpha, beta1..beta5) = qpos[0:8]:
    xi, eta  world x, z of the reference foot's sole centre (the body origin of foot_ref);
    alpha    angle of the reference foot to the ground (alpha > 0 tilts about its left edge);
    beta1..5 ankle, knee, hip, knee, ankle.
  With all beta = 0 the chain stands straight up on the reference foot and the opposite foot
  lies on top, sole up. The opposite foot's body frame is built like the reference foot's
  (origin at the sole centre, local +z from the sole towards the ankle), i.e. turned by pi
  relative to link4, so that either foot standing flat has the same local frame.

  Parameters (paper): links 0.205 m, 0.107 kg; feet 0.2 m x 0.00706 m, 0.299 kg.
  Inertias (assumptions of docs/conventions.md, explicit so MuJoCo does not derive them from geoms):
    link: slender rod, COM at mid-length, I = m l^2 / 12 = 3.74723e-04 kg m^2;
    foot: uniform box,  COM at its centre,  I = m (l^2 + h^2) / 12 = 9.97909e-04 kg m^2.
  Only the axis -y enters the planar dynamics; the other two principal moments are set equal to
  it (they never act because the motion is planar) so the inertia stays physical.
  No armature, no joint damping or friction: motors are neglected as in the paper.

  Contact: the paper's contact is rigid and plastic. MuJoCo's is soft; the choices below make it
  close to that at the default 1 ms step:
    - solref timeconst 0.004 s (>= 2 timesteps, as MuJoCo requires for stability) with damping
      ratio 2 (over-damped: a ratio of 1 left 5-20 ms bounces after a landing);
    - solimp 0.95 0.99 0.0005: stiff impedance from the first half millimetre, so the static
      penetration of a standing foot is a fraction of a millimetre;
    - elliptic friction cone with impratio 10 and friction 1.0: no sliding at moderate loads;
    - Newton solver, implicitfast integrator.
  Only the feet's soles touch the floor in normal motion. The links and the knee and hip discs
  carry collision geoms as large as they are drawn (FallGeometry in tiltbot_mj/model/mjcf.py
  reads them; the hybrid engine tests the same points), so that a fall is a contact.
  Robot geoms have contype 0 / conaffinity 1 and the floor contype 1 / conaffinity 1: the robot
  collides with the floor only, never with itself (the paper models no self-contact).
-->
<mujoco model="tiltbot">
  <compiler angle="radian" autolimits="true"/>

  <option timestep="0.001" gravity="0 0 -9.81" integrator="implicitfast" solver="Newton"
          cone="elliptic" impratio="10" iterations="100" tolerance="1e-10"/>

  <visual>
    <global offwidth="1280" offheight="960"/>
    <quality shadowsize="2048"/>
    <headlight ambient="0.35 0.35 0.35" diffuse="0.5 0.5 0.5" specular="0.1 0.1 0.1"/>
  </visual>

  <asset>
    <texture name="sky" type="skybox" builtin="gradient" rgb1="0.93 0.95 0.98" rgb2="0.62 0.70 0.80" width="512" height="512"/>
    <texture name="grid" type="2d" builtin="checker" rgb1="0.82 0.84 0.86" rgb2="0.72 0.74 0.77"
             width="300" height="300" mark="edge" markrgb="0.55 0.57 0.6"/>
    <material name="grid" texture="grid" texrepeat="8 8" texuniform="true" reflectance="0.05"/>
    <material name="link" rgba="0.20 0.40 0.75 1"/>
    <material name="foot_ref" rgba="0.12 0.12 0.12 1"/>
    <material name="foot_opp" rgba="0.95 0.95 0.95 1"/>
    <material name="edge" rgba="0.9 0.2 0.1 1"/>
    <material name="joint" rgba="0.25 0.25 0.28 1"/>
  </asset>

  <default>
    <default class="tiltbot">
      <geom contype="0" conaffinity="1" condim="3" friction="1.0 0.005 0.0001"
            solref="0.004 2" solimp="0.95 0.99 0.0005 0.5 2"/>
      <joint type="hinge" axis="0 -1 0" damping="0" armature="0" frictionloss="0"/>
      <site type="sphere" size="0.004" material="edge" group="4"/>
      <motor gear="1"/>
      <default class="foot">
        <geom type="box" size="0.1 0.04 0.00353"/>
      </default>
      <default class="link">
        <!-- collision for the fall test (FallGeometry): the drawn capsule (7 mm) over the whole
             link; links 1 and 4 only over their knee half, because at the ankle a link lying
             flat sits 0.06 mm above a flat sole, and a soft landing that presses the sole 2 mm
             into the floor would read as a fall; hidden (group 3) -->
        <geom type="capsule" size="0.007" fromto="0 0 0 0 0 0.205" material="link" group="3"/>
      </default>
      <default class="disc">
        <!-- collision for the fall test: the drawn 11 mm disc of a knee or the hip, as a sphere
             (in the plane the two touch the floor at the same height); hidden (group 3) -->
        <geom type="sphere" size="0.011" material="joint" group="3"/>
      </default>
      <default class="visual">
        <!-- drawn only: no contact, no mass (the bodies carry explicit inertials) -->
        <geom contype="0" conaffinity="0" group="1" mass="0"/>
        <default class="link_visual">
          <geom type="capsule" size="0.007" fromto="0 0 0 0 0 0.205" material="link"/>
        </default>
        <default class="joint_visual">
          <geom type="cylinder" size="0.011 0.012" zaxis="0 1 0" material="joint"/>
        </default>
      </default>
    </default>
  </default>

  <worldbody>
    <light name="key" pos="0.4 -1.2 2.0" dir="-0.2 0.5 -1" diffuse="0.7 0.7 0.7" castshadow="true"/>
    <geom name="floor" type="plane" size="0 0 0.05" material="grid" contype="1" conaffinity="1"
          condim="3" friction="1.0 0.005 0.0001" solref="0.004 2" solimp="0.95 0.99 0.0005 0.5 2"/>

    <body name="foot_ref" childclass="tiltbot">
      <camera name="track" mode="trackcom" pos="0 -2.4 0.5" xyaxes="1 0 0 0 0.12 1" fovy="35"/>
      <joint name="xi" type="slide" axis="1 0 0"/>
      <joint name="eta" type="slide" axis="0 0 1"/>
      <joint name="alpha"/>
      <inertial pos="0 0 0.00353" mass="0.299" diaginertia="9.979086030333336e-04 9.979086030333336e-04 9.979086030333336e-04"/>
      <geom name="foot_ref" class="foot" pos="0 0 0.00353" material="foot_ref"/>
      <site name="ref_edge_neg" pos="-0.1 0 0"/>
      <site name="ref_edge_pos" pos="0.1 0 0"/>
      <site name="ref_sole" pos="0 0 0" group="5"/>

      <body name="link1" pos="0 0 0.00706">
        <joint name="beta1"/>
        <inertial pos="0 0 0.1025" mass="0.107" diaginertia="3.7472291666666664e-04 3.7472291666666664e-04 3.7472291666666664e-04"/>
        <geom name="link1" class="link" fromto="0 0 0.1025 0 0 0.205"/>
        <geom name="link1_visual" class="link_visual"/>
        <geom name="joint1_visual" class="joint_visual"/>

        <body name="link2" pos="0 0 0.205">
          <joint name="beta2"/>
          <inertial pos="0 0 0.1025" mass="0.107" diaginertia="3.7472291666666664e-04 3.7472291666666664e-04 3.7472291666666664e-04"/>
          <geom name="link2" class="link"/>
          <geom name="joint2" class="disc"/>
          <geom name="link2_visual" class="link_visual"/>
          <geom name="joint2_visual" class="joint_visual"/>

          <body name="link3" pos="0 0 0.205">
            <joint name="beta3"/>
            <inertial pos="0 0 0.1025" mass="0.107" diaginertia="3.7472291666666664e-04 3.7472291666666664e-04 3.7472291666666664e-04"/>
            <geom name="link3" class="link"/>
            <geom name="joint3" class="disc"/>
            <geom name="link3_visual" class="link_visual"/>
            <geom name="joint3_visual" class="joint_visual"/>

            <body name="link4" pos="0 0 0.205">
              <joint name="beta4"/>
              <inertial pos="0 0 0.1025" mass="0.107" diaginertia="3.7472291666666664e-04 3.7472291666666664e-04 3.7472291666666664e-04"/>
              <geom name="link4" class="link" fromto="0 0 0 0 0 0.1025"/>
              <geom name="joint4" class="disc"/>
              <geom name="link4_visual" class="link_visual"/>
              <geom name="joint4_visual" class="joint_visual"/>

              <!-- origin at the sole centre, turned by pi about y: sole up when beta = 0 -->
              <body name="foot_opp" pos="0 0 0.21206" quat="0 0 1 0">
                <joint name="beta5" pos="0 0 0.00706"/>
                <geom name="joint5_visual" class="joint_visual" pos="0 0 0.00706"/>
                <inertial pos="0 0 0.00353" mass="0.299" diaginertia="9.979086030333336e-04 9.979086030333336e-04 9.979086030333336e-04"/>
                <geom name="foot_opp" class="foot" pos="0 0 0.00353" material="foot_opp"/>
                <site name="opp_edge_neg" pos="-0.1 0 0"/>
                <site name="opp_edge_pos" pos="0.1 0 0"/>
                <site name="opp_sole" pos="0 0 0" group="5"/>
              </body>
            </body>
          </body>
        </body>
      </body>
    </body>
  </worldbody>

  <actuator>
    <motor name="beta1" joint="beta1" class="tiltbot"/>
    <motor name="beta2" joint="beta2" class="tiltbot"/>
    <motor name="beta3" joint="beta3" class="tiltbot"/>
    <motor name="beta4" joint="beta4" class="tiltbot"/>
    <motor name="beta5" joint="beta5" class="tiltbot"/>
  </actuator>
</mujoco>
