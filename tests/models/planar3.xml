<!--
  planar3: a planar 3-link hinge arm for tests (and later controller tests).
  Three uniform thin rods of 1 kg and 0.5 m, hinges about y (the arm moves in the x-z plane),
  straight along +x at q = 0, tip site "H" at (1.5, 0, 0) m. Gravity along -z.
  Motors: the same dcmotor values as assets/arm4dof.xml (maxon RE 40 148877, GP 42 C 156:1,
  ESCON 50/5 current limit 5 A). Thin-rod axial moment 1e-12 kg m^2 as in the arm.
  sup of the gravity torque at joint 1: g (0.25 + 0.75 + 1.25) = 22.1 N m < h = 47.07 N m.
-->
<mujoco model="planar3">
  <compiler angle="radian" autolimits="true"/>
  <option timestep="0.001" gravity="0 0 -9.81" integrator="Euler">
    <flag contact="disable"/>
  </option>

  <default>
    <geom type="capsule" size="0.03" contype="0" conaffinity="0" mass="0"/>
    <joint type="hinge" axis="0 1 0"/>
    <default class="maxon_re40_gp42c">
      <dcmotor gear="156" resistance="1.16" motorconst="0.0603 0.0604" inductance="0.00033 0"
               armature="1.42e-5" damping="5.24e-6" ctrlrange="-48 48" saturation="0 5 0"/>
    </default>
  </default>

  <worldbody>
    <body name="link1">
      <joint name="j1"/>
      <inertial pos="0.25 0 0" mass="1" diaginertia="1e-12 0.020833333333333333 0.020833333333333333"/>
      <geom fromto="0 0 0 0.5 0 0"/>
      <body name="link2" pos="0.5 0 0">
        <joint name="j2"/>
        <inertial pos="0.25 0 0" mass="1" diaginertia="1e-12 0.020833333333333333 0.020833333333333333"/>
        <geom fromto="0 0 0 0.5 0 0"/>
        <body name="link3" pos="0.5 0 0">
          <joint name="j3"/>
          <inertial pos="0.25 0 0" mass="1" diaginertia="1e-12 0.020833333333333333 0.020833333333333333"/>
          <geom fromto="0 0 0 0.5 0 0"/>
          <site name="H" pos="0.5 0 0" size="0.03"/>
        </body>
      </body>
    </body>
  </worldbody>

  <actuator>
    <dcmotor name="m1" joint="j1" class="maxon_re40_gp42c"/>
    <dcmotor name="m2" joint="j2" class="maxon_re40_gp42c"/>
    <dcmotor name="m3" joint="j3" class="maxon_re40_gp42c"/>
  </actuator>

  <keyframe>
    <key name="home" qpos="0.3 -0.8 0.9"/>
  </keyframe>
</mujoco>
