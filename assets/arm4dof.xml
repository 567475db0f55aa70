<!--
  arm4dof: the 4-DOF, three-segment arm of Lazarevic (2005), section 4, Table 1, eqs 75-89.

  Frame: the world origin is the meeting point of joints 1 and 2 (the paper's frame).
  Joints 1 and 2 (the paper's fictional zero-length segment 1 plus segment 2) live in one
  body; MuJoCo applies them in order, so the body frame is A02 = Rz(q1) Ry(q2) (eq 87).
  Segments 2, 3 and 4 are uniform thin rods of 1 kg and 1 m with the centre of mass at the
  midpoint (Table 1).  A thin rod has no inertia about its own axis; MuJoCo refuses a zero
  principal moment, so the axial moment is 1e-12 kg m^2 (12 orders below the others).
  The tip site H is at (1, 1, 1) m at q = 0 and follows eq 89.

  Motors (eqs 9-11): one <dcmotor input="voltage"> per joint, with the numbers of the
  maxon RE 40, part 148877 (40 mm, graphite brushes, 150 W, 48 V), maxon motor catalogue:
    terminal resistance R        1.16 Ohm
    terminal inductance L        0.33 mH           (L/R = 0.284 ms)
    torque constant Kt           60.3 mN m/A
    speed constant               158 rpm/V  ->  Ke = 60/(2 pi 158) = 0.0604 V s/rad
    rotor inertia                142 g cm^2  =  1.42e-5 kg m^2      (armature)
    no-load current              69 mA at 7580 rpm (793.8 rad/s)
                                 -> viscous friction B = Kt I0 / w0 = 5.24e-6 N m s/rad (damping)
    max. continuous current      3.17 A           (motor's thermal rating, datasheet)
    nominal voltage              48 V             (ctrlrange)
  Drive: maxon ESCON 50/5 servo controller (4-Q, 10-50 V), continuous output current 5 A:
    the drive limits the current, so saturation = 5 A (saturation: current)
  Gear: maxon planetary gearhead GP 42 C, 3-stage reduction N = 156 (eq 11).
  At the joint: torque limit h = N K i_max = 156 * 0.06035 * 5 = 47.07 N m; the sup of
  the gravity torques over the workspace (eq 12) is 0, 15.51, 15.51 and 4.905 N m at
  joints 1-4 (joint 1's axis is vertical): `arm4dof model` computes them.
-->
<mujoco model="arm4dof">
  <compiler angle="radian" autolimits="true"/>
  <option timestep="0.001" gravity="0 0 -9.81" integrator="Euler">
    <flag contact="disable"/>
  </option>

  <visual>
    <global offwidth="1280" offheight="720"/>
    <quality shadowsize="2048"/>
  </visual>

  <default>
    <geom contype="0" conaffinity="0" group="1"/>
    <default class="rod">
      <geom type="capsule" size="0.04" rgba="0.85 0.45 0.15 1" mass="0"/>
    </default>
    <default class="joint_marker">
      <geom type="cylinder" size="0.07 0.06" rgba="0.2 0.2 0.25 1" mass="0"/>
    </default>
    <default class="maxon_re40_gp42c">
      <dcmotor gear="156" resistance="1.16" motorconst="0.0603 0.0604" inductance="0.00033 0"
               armature="1.42e-5" damping="5.24e-6" ctrlrange="-48 48" saturation="0 5 0"/>
    </default>
  </default>

  <asset>
    <texture name="grid" type="2d" builtin="checker" rgb1="0.32 0.34 0.38" rgb2="0.26 0.28 0.31"
             width="512" height="512"/>
    <material name="grid" texture="grid" texrepeat="8 8" reflectance="0.05"/>
    <texture name="sky" type="skybox" builtin="gradient" rgb1="0.55 0.65 0.8" rgb2="0.1 0.1 0.15"
             width="256" height="256"/>
  </asset>

  <worldbody>
    <light name="key" pos="2 -2 5" dir="-0.3 0.4 -1" directional="true" diffuse="0.8 0.8 0.8"/>
    <!-- No point of the arm can be farther than 3 m (three 1 m segments) from the origin: the
         floor at z = -3.05 m is out of reach. The arm hangs from a mount at the shoulder
         (the origin), which it only touches at joints 1-2. -->
    <geom name="floor" type="plane" pos="0 0 -3.05" size="6 6 0.1" material="grid"/>
    <geom name="mount" type="sphere" pos="0 0 0" size="0.09" rgba="0.3 0.3 0.33 1"/>
    <camera name="reach" pos="3.2 -2.2 2.4" xyaxes="0.7071 0.7071 0 -0.313 0.313 0.8967" fovy="36"/>
    <camera name="top" pos="0.6 0.5 5.0" xyaxes="1 0 0 0 1 0" fovy="45"/>

    <body name="segment2">
      <joint name="q1" type="hinge" axis="0 0 1"/>
      <joint name="q2" type="hinge" axis="0 1 0"/>
      <inertial pos="0 0.5 0" mass="1" diaginertia="0.083333333333333333 1e-12 0.083333333333333333"/>
      <geom class="joint_marker" euler="1.5707963267948966 0 0"/>
      <geom class="rod" fromto="0 0 0 0 1 0"/>
      <body name="segment3" pos="0 1 0">
        <joint name="q3" type="hinge" axis="1 0 0"/>
        <inertial pos="0 0 0.5" mass="1" diaginertia="0.083333333333333333 0.083333333333333333 1e-12"/>
        <geom class="joint_marker" euler="0 1.5707963267948966 0"/>
        <geom class="rod" fromto="0 0 0 0 0 1"/>
        <body name="segment4" pos="0 0 1">
          <joint name="q4" type="hinge" axis="0 0 1"/>
          <inertial pos="0.5 0 0" mass="1" diaginertia="1e-12 0.083333333333333333 0.083333333333333333"/>
          <geom class="joint_marker"/>
          <geom class="rod" fromto="0 0 0 1 0 0"/>
          <site name="H" pos="1 0 0" size="0.05" rgba="0.1 0.6 0.9 1"/>
        </body>
      </body>
    </body>
  </worldbody>

  <actuator>
    <dcmotor name="m1" joint="q1" class="maxon_re40_gp42c"/>
    <dcmotor name="m2" joint="q2" class="maxon_re40_gp42c"/>
    <dcmotor name="m3" joint="q3" class="maxon_re40_gp42c"/>
    <dcmotor name="m4" joint="q4" class="maxon_re40_gp42c"/>
  </actuator>
</mujoco>
