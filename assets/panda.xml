<!--
  panda: the Franka Emika Panda (7 revolute joints), built from its published parameters; the arm
  alone, flange without a hand. Units: m, kg, kg m^2, rad, rad/s, N m, V, A, Ohm, H.

  Kinematics: Franka's modified (Craig) Denavit-Hartenberg table, FCI documentation "Robot and
  interface specifications" (frankaemika.github.io/docs/control_parameters.html), frame i from
  frame i-1 as Rx(alpha_{i-1}) Tx(a_{i-1}) Rz(q_i) Tz(d_i):
        joint  a_{i-1} [m]  d_i [m]  alpha_{i-1} [rad]
          1     0           0.333     0
          2     0           0         -pi/2
          3     0           0.316     pi/2
          4     0.0825      0         pi/2
          5    -0.0825      0.384     -pi/2
          6     0           0         pi/2
          7     0.088       0         pi/2
       flange   0           0.107     0
  Body i sits at pos = (a, -sin(alpha) d, cos(alpha) d), quat = Rx(alpha) in body i-1, its hinge about
  its own z. The task site "flange" is the flange frame's origin, (0, 0, 0.107) in link7.
  Cross-checked: the same numbers in mujoco_menagerie franka_emika_panda/panda_nohand.xml (body
  poses), in robotics-toolbox-python's models/DH/Panda.py (RevoluteMDH table, joints 1-4 seen) and
  in a public C++ kinematics file's MDH arrays (all seven joints).

  Joint limits (FCI documentation, "Limits for Panda"; checked against the constants of the Rust
  crate franka_rust, a MATLAB copy of franka_description's joint_limits.yaml and menagerie's ranges):
        q_min [rad]  -2.8973 -1.7628 -2.8973 -3.0718 -2.8973 -0.0175 -2.8973
        q_max [rad]   2.8973  1.7628  2.8973 -0.0698  2.8973  3.7525  2.8973
        qd_max [rad/s] 2.1750 2.1750  2.1750  2.1750  2.6100  2.6100  2.6100
        tau_max [N m]  87     87      87      87      12      12      12
  Each hinge has that range (limited; MuJoCo's limit constraint is the arm's hard stop).

  Inertial parameters of links 1-7: C. Gaz, M. Cognetti, A. Oliva, P. Robuffo Giordano, A. De Luca,
  "Dynamic identification of the Franka Emika Panda robot with retrieval of feasible parameters using
  penalty-based optimization", IEEE RA-L 4(4), 2019, the feasible estimates of its supplementary
  material (masses, centres of mass in the DH link frames, inertia tensors about the centre of mass in
  the link frames). The paper itself could not be read here; the numbers are as three independent
  public transcriptions give them, which agree to every printed digit: mujoco_menagerie's
  panda_nohand.xml (from franka_ros inertial.yaml), two MATLAB parameter files (one citing Gaz et al.'s
  supplementary Tables VIII and IX) and robotics-toolbox-python's DH Panda model (links 1-3 seen).
  fullinertia is Ixx Iyy Izz Ixy Ixz Iyz.
  Link 1's centre-of-mass height c1z enters neither M(q) nor gravity (link 1 only turns about its own
  vertical z axis); the transcriptions differ there (-0.04762 m, Franka's CAD value; -0.175 m), and
  -0.04762 m is used. Link 0 is welded to the world: no inertial. Joint friction (Gaz's Table I) is
  left out: the controllers model viscous friction only.

  Motors (eqs 9-11): Franka does not publish its drives. Every joint has one <dcmotor input="voltage">
  with the motor of assets/arm4dof.xml (maxon RE 40, part 148877: R = 1.16 Ohm, L = 0.33 mH,
  Kt = 0.0603 N m/A, Ke = 0.0604 V s/rad, K = sqrt(Kt Ke) = 0.06034998 N m/A, rotor 1.42e-5 kg m^2,
  viscous 5.24e-6 N m s/rad) and its drive (maxon ESCON 50/5, i_max = 5 A, +-48 V), and a reduction N
  chosen so that the joint torque limit is Franka's (not a catalogue gearhead ratio):
        N K i_max = tau_max:   N = 87 / (5 K) = 288.318243111775  (joints 1-4)
                               N = 12 / (5 K) = 39.76803353265862 (joints 5-7)
  Voltage needed at the published velocity limit and full current, R i_max + K N qd_max:
        joints 1-4: 5.8 + 37.845 = 43.645 V;  joints 5-7: 5.8 + 6.264 = 12.064 V;  both inside +-48 V.
  Reflected at the joint: rotor inertia N^2 I = 1.1804 (joints 1-4), 0.02246 kg m^2 (5-7); viscous
  friction N^2 B = 0.4356, 0.008287 N m s/rad. Eq 12 (gravity below the torque limit over the joint
  ranges) is checked by `arm4dof model` on this file with the site flange (see the README).
-->
<mujoco model="panda">
  <compiler angle="radian" autolimits="true"/>
  <option timestep="0.001" gravity="0 0 -9.81" integrator="Euler">
    <flag contact="disable"/>
  </option>

  <visual>
    <global offwidth="1280" offheight="720"/>
  </visual>

  <default>
    <geom contype="0" conaffinity="0" group="1" mass="0"/>
    <joint type="hinge" axis="0 0 1"/>
    <default class="link">
      <geom type="capsule" size="0.045" rgba="0.92 0.92 0.94 1"/>
    </default>
    <default class="joint_marker">
      <geom type="cylinder" size="0.055 0.06" rgba="0.2 0.2 0.25 1"/>
    </default>
    <default class="shoulder">
      <dcmotor gear="288.318243111775" resistance="1.16" motorconst="0.0603 0.0604" inductance="0.00033 0"
               armature="1.42e-5" damping="5.24e-6" ctrlrange="-48 48" saturation="0 5 0"/>
    </default>
    <default class="wrist">
      <dcmotor gear="39.76803353265862" resistance="1.16" motorconst="0.0603 0.0604" inductance="0.00033 0"
               armature="1.42e-5" damping="5.24e-6" ctrlrange="-48 48" saturation="0 5 0"/>
    </default>
  </default>

  <asset>
    <texture name="grid" type="2d" builtin="checker" rgb1="0.32 0.34 0.38" rgb2="0.26 0.28 0.31"
             width="512" height="512"/>
    <material name="grid" texture="grid" texrepeat="8 8" reflectance="0.05"/>
  </asset>

  <worldbody>
    <light name="key" pos="1 -1 3" dir="-0.3 0.3 -1" directional="true" diffuse="0.8 0.8 0.8"/>
    <geom name="floor" type="plane" size="2 2 0.1" material="grid"/>
    <camera name="reach" pos="1.9 -1.3 1.2" xyaxes="0.5646 0.8254 0 -0.3 0.2052 0.9316" fovy="40"/>
    <!-- link0, the base, welded to the world: from the floor to joint 1's frame. -->
    <geom name="link0" class="link" fromto="0 0 0 0 0 0.333" size="0.06"/>

    <body name="link1" pos="0 0 0.333">
      <joint name="q1" range="-2.8973 2.8973"/>
      <inertial mass="4.970684" pos="3.875e-3 2.081e-3 -4.762e-2"
                fullinertia="7.0337e-1 7.0661e-1 9.117e-3 -1.39e-4 6.772e-3 1.9169e-2"/>
      <geom class="joint_marker"/>
      <body name="link2" quat="1 -1 0 0">
        <joint name="q2" range="-1.7628 1.7628"/>
        <inertial mass="0.646926" pos="-3.141e-3 -2.872e-2 3.495e-3"
                  fullinertia="7.962e-3 2.811e-2 2.5995e-2 -3.925e-3 1.0254e-2 7.04e-4"/>
        <geom class="joint_marker"/>
        <geom class="link" fromto="0 0 0 0 -0.316 0"/>
        <body name="link3" pos="0 -0.316 0" quat="1 1 0 0">
          <joint name="q3" range="-2.8973 2.8973"/>
          <inertial mass="3.228604" pos="2.7518e-2 3.9252e-2 -6.6502e-2"
                    fullinertia="3.7242e-2 3.6155e-2 1.083e-2 -4.761e-3 -1.1396e-2 -1.2805e-2"/>
          <geom class="link" fromto="0 0 0 0.0825 0 0"/>
          <body name="link4" pos="0.0825 0 0" quat="1 1 0 0">
            <joint name="q4" range="-3.0718 -0.0698"/>
            <inertial mass="3.587895" pos="-5.317e-2 1.04419e-1 2.7454e-2"
                      fullinertia="2.5853e-2 1.9552e-2 2.8323e-2 7.796e-3 -1.332e-3 8.641e-3"/>
            <geom class="joint_marker"/>
            <geom class="link" fromto="0 0 0 -0.0825 0 0"/>
            <geom class="link" fromto="-0.0825 0 0 -0.0825 0.384 0"/>
            <body name="link5" pos="-0.0825 0.384 0" quat="1 -1 0 0">
              <joint name="q5" range="-2.8973 2.8973"/>
              <inertial mass="1.225946" pos="-1.1953e-2 4.1065e-2 -3.8437e-2"
                        fullinertia="3.5549e-2 2.9474e-2 8.627e-3 -2.117e-3 -4.037e-3 2.29e-4"/>
              <body name="link6" quat="1 1 0 0">
                <joint name="q6" range="-0.0175 3.7525"/>
                <inertial mass="1.666555" pos="6.0149e-2 -1.4117e-2 -1.0517e-2"
                          fullinertia="1.964e-3 4.354e-3 5.433e-3 1.09e-4 -1.158e-3 3.41e-4"/>
                <geom class="joint_marker"/>
                <geom class="link" fromto="0 0 0 0.088 0 0" size="0.04"/>
                <body name="link7" pos="0.088 0 0" quat="1 1 0 0">
                  <joint name="q7" range="-2.8973 2.8973"/>
                  <inertial mass="0.735522" pos="1.0517e-2 -4.252e-3 6.1597e-2"
                            fullinertia="1.2516e-2 1.0027e-2 4.815e-3 -4.28e-4 -1.196e-3 -7.41e-4"/>
                  <geom class="link" fromto="0 0 0 0 0 0.107" size="0.035"/>
                  <site name="flange" pos="0 0 0.107" size="0.02" rgba="0.1 0.6 0.9 1"/>
                </body>
              </body>
            </body>
          </body>
        </body>
      </body>
    </body>
  </worldbody>

  <actuator>
    <dcmotor name="m1" joint="q1" class="shoulder"/>
    <dcmotor name="m2" joint="q2" class="shoulder"/>
    <dcmotor name="m3" joint="q3" class="shoulder"/>
    <dcmotor name="m4" joint="q4" class="shoulder"/>
    <dcmotor name="m5" joint="q5" class="wrist"/>
    <dcmotor name="m6" joint="q6" class="wrist"/>
    <dcmotor name="m7" joint="q7" class="wrist"/>
  </actuator>

  <keyframe>
    <!-- Franka's "ready" pose (0, -pi/4, 0, -3 pi/4, 0, pi/2, pi/4), as franka_rust's JOINT_DEFAULT gives it:
         inside every range. -->
    <key name="home" qpos="0 -0.7853981633974483 0 -2.356194490192345 0 1.5707963267948966 0.7853981633974483"/>
  </keyframe>
</mujoco>
