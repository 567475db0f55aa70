<!--
  arm7: a 7-DOF hinge arm for tests (a spherical-revolute-spherical chain like common 7-DOF arms).
  Seven uniform thin rods of 0.5 kg and 0.3 m stacked along +z at q = 0 (a singular, straight
  pose; use keyframe "home" for a bent one), joint axes z, y, z, y, z, y, z, tip site "H" at
  (0, 0, 2.1) m. Gravity along -z.
  Motors: the same dcmotor values as assets/arm4dof.xml (maxon RE 40 148877, GP 42 C 156:1,
  ESCON 50/5 current limit 5 A). Thin-rod axial moment 1e-12 kg m^2 as in the arm.
  sup of the gravity torque at joint 2: g 0.5 (0.15 + 0.45 + ... + 1.65) = 26.5 N m < 47.07 N m.
-->
<mujoco model="arm7">
  <compiler angle="radian" autolimits="true"/>
  <option timestep="0.001" gravity="0 0 -9.81" integrator="Euler">
    <flag contact="disable"/>
  </option>

  <default>
    <geom type="capsule" size="0.03" fromto="0 0 0 0 0 0.3" contype="0" conaffinity="0" mass="0"/>
    <joint type="hinge"/>
    <default class="maxon_re40_gp42c">
      <dcmotor gear="156" resistance="1.16" motorconst="0.0603 0.0604" inductance="0.00033 0"
               armature="1.42e-5" damping="5.24e-6" ctrlrange="-48 48" saturation="0 5 0"/>
    </default>
  </default>

  <worldbody>
    <body name="link1">
      <joint name="j1" axis="0 0 1"/>
      <inertial pos="0 0 0.15" mass="0.5" diaginertia="0.00375 0.00375 1e-12"/>
      <geom/>
      <body name="link2" pos="0 0 0.3">
        <joint name="j2" axis="0 1 0"/>
        <inertial pos="0 0 0.15" mass="0.5" diaginertia="0.00375 0.00375 1e-12"/>
        <geom/>
        <body name="link3" pos="0 0 0.3">
          <joint name="j3" axis="0 0 1"/>
          <inertial pos="0 0 0.15" mass="0.5" diaginertia="0.00375 0.00375 1e-12"/>
          <geom/>
          <body name="link4" pos="0 0 0.3">
            <joint name="j4" axis="0 1 0"/>
            <inertial pos="0 0 0.15" mass="0.5" diaginertia="0.00375 0.00375 1e-12"/>
            <geom/>
            <body name="link5" pos="0 0 0.3">
              <joint name="j5" axis="0 0 1"/>
              <inertial pos="0 0 0.15" mass="0.5" diaginertia="0.00375 0.00375 1e-12"/>
              <geom/>
              <body name="link6" pos="0 0 0.3">
                <joint name="j6" axis="0 1 0"/>
                <inertial pos="0 0 0.15" mass="0.5" diaginertia="0.00375 0.00375 1e-12"/>
                <geom/>
                <body name="link7" pos="0 0 0.3">
                  <joint name="j7" axis="0 0 1"/>
                  <inertial pos="0 0 0.15" mass="0.5" diaginertia="0.00375 0.00375 1e-12"/>
                  <geom/>
                  <site name="H" pos="0 0 0.3" size="0.03"/>
                </body>
              </body>
            </body>
          </body>
        </body>
      </body>
    </body>
  </worldbody>

  <actuator>
    <dcmotor name="m1" joint="j1" class="maxon_re40_gp42c"/>
    <dcmotor name="m2" joint="j2" class="maxon_re40_gp42c"/>
    <dcmotor name="m3" joint="j3" class="maxon_re40_gp42c"/>
    <dcmotor name="m4" joint="j4" class="maxon_re40_gp42c"/>
    <dcmotor name="m5" joint="j5" class="maxon_re40_gp42c"/>
    <dcmotor name="m6" joint="j6" class="maxon_re40_gp42c"/>
    <dcmotor name="m7" joint="j7" class="maxon_re40_gp42c"/>
  </actuator>

  <keyframe>
    <key name="home" qpos="0 0.5 0 -1.2 0 0.8 0"/>
  </keyframe>
</mujoco>
