<!--
  KUKA LBR iiwa 14 reaching scene, written for kuka_mjx from primitive geoms.

  Kinematics follow the published iiwa 14 dimensions (joint-to-joint offsets along the
  zero-pose vertical: 0.1575, 0.2025, 0.2045, 0.2155, 0.1845, 0.2155, 0.081 m) and joint
  limits. Masses and principal inertias are the publicly documented iiwa 14 values, with
  each link's centre of mass placed on the link axis.

  Scene layout is the PyBullet KukaGymEnv the study started from: robot base at
  (-0.1, 0, 0.07), a table, a tray at (0.64, 0.075, -0.19) and a block whose pose the
  environment draws every episode (it is a mocap body so both MJX and C MuJoCo can move it).

  Physics choices (see kuka_mjx/reach.py for the reasons):
  - 240 Hz, the PyBullet default the study used;
  - contacts off: the block is static and success is decided by distance alone;
  - gravity off: it stands in for the gravity compensation of the iiwa's own controller
    (PyBullet's 200 N m joint motors held the arm just as still), so stiff position
    actuators track their targets without a steady-state sag.
-->
<mujoco model="iiwa14_reach">
  <compiler angle="radian" autolimits="true"/>
  <option timestep="0.004166666666666667" integrator="Euler">
    <flag contact="disable" gravity="disable"/>
  </option>

  <default>
    <joint damping="30" armature="0.1"/>
    <geom contype="0" conaffinity="0"/>
    <position kp="600" ctrllimited="true"/>
    <default class="link">
      <geom type="capsule" size="0.06" rgba="0.95 0.48 0.1 1"/>
    </default>
    <default class="grey">
      <geom rgba="0.55 0.55 0.58 1"/>
    </default>
  </default>

  <visual>
    <global offwidth="640" offheight="480"/>
  </visual>

  <asset>
    <texture name="grid" type="2d" builtin="checker" rgb1="0.25 0.26 0.28" rgb2="0.3 0.31 0.33" width="256" height="256"/>
    <material name="floor" texture="grid" texrepeat="8 8"/>
    <material name="wood" rgba="0.62 0.45 0.3 1"/>
    <material name="tray" rgba="0.3 0.45 0.65 1"/>
  </asset>

  <worldbody>
    <light pos="0.3 -0.6 1.8" dir="0 0.3 -1" diffuse="0.9 0.9 0.9"/>
    <light pos="-0.6 0.6 1.5" dir="0.4 -0.4 -1" diffuse="0.4 0.4 0.4"/>
    <camera name="side" pos="1.75 -1.1 0.75" xyaxes="0.53 0.85 0 -0.3 0.19 0.93"/>
    <camera name="front" pos="1.9 0.05 0.55" xyaxes="0 1 0 -0.38 0 0.93"/>
    <geom name="floor" type="plane" size="3 3 0.1" pos="0 0 -0.82" material="floor"/>

    <!-- table: top surface at z = -0.2 -->
    <body name="table" pos="0.5 0 -0.82">
      <geom name="table_top" type="box" size="0.45 0.5 0.02" pos="0 0 0.6" material="wood"/>
      <geom type="box" size="0.03 0.03 0.29" pos="0.4 0.45 0.29" material="wood"/>
      <geom type="box" size="0.03 0.03 0.29" pos="-0.4 0.45 0.29" material="wood"/>
      <geom type="box" size="0.03 0.03 0.29" pos="0.4 -0.45 0.29" material="wood"/>
      <geom type="box" size="0.03 0.03 0.29" pos="-0.4 -0.45 0.29" material="wood"/>
    </body>

    <!-- tray: floor surface at z = -0.18 -->
    <body name="tray" pos="0.64 0.075 -0.19">
      <geom name="tray_floor" type="box" size="0.2 0.2 0.01" material="tray"/>
      <geom type="box" size="0.2 0.01 0.04" pos="0 0.2 0.03" material="tray"/>
      <geom type="box" size="0.2 0.01 0.04" pos="0 -0.2 0.03" material="tray"/>
      <geom type="box" size="0.01 0.2 0.04" pos="0.2 0 0.03" material="tray"/>
      <geom type="box" size="0.01 0.2 0.04" pos="-0.2 0 0.03" material="tray"/>
    </body>

    <!-- block: half extents 0.03 x 0.015 x 0.03 m, resting on the tray floor -->
    <body name="block" mocap="true" pos="0.6 0.1 -0.15">
      <geom name="block" type="box" size="0.03 0.015 0.03" rgba="0.85 0.15 0.15 1"/>
    </body>

    <!-- robot -->
    <body name="base" pos="-0.1 0 0.07">
      <geom name="base" type="cylinder" size="0.11 0.08" pos="0 0 0.08" class="grey"/>
      <body name="link1" pos="0 0 0.1575">
        <inertial pos="0 0 0.1" mass="4" diaginertia="0.1 0.09 0.02"/>
        <joint name="joint1" axis="0 0 1" range="-2.967 2.967"/>
        <geom fromto="0 0 0.02 0 0 0.2025" class="link"/>
        <body name="link2" pos="0 0 0.2025">
          <inertial pos="0 0 0.1" mass="4" diaginertia="0.05 0.044 0.018"/>
          <joint name="joint2" axis="0 1 0" range="-2.094 2.094"/>
          <geom type="cylinder" size="0.065 0.07" quat="0.7071068 0.7071068 0 0" class="grey"/>
          <geom fromto="0 0 0 0 0 0.2045" class="link"/>
          <body name="link3" pos="0 0 0.2045">
            <inertial pos="0 0 0.1" mass="3" diaginertia="0.08 0.075 0.01"/>
            <joint name="joint3" axis="0 0 1" range="-2.967 2.967"/>
            <geom fromto="0 0 0 0 0 0.2155" size="0.055" class="link"/>
            <body name="link4" pos="0 0 0.2155">
              <inertial pos="0 0 0.09" mass="2.7" diaginertia="0.03 0.029 0.01"/>
              <joint name="joint4" axis="0 -1 0" range="-2.094 2.094"/>
              <geom type="cylinder" size="0.058 0.065" quat="0.7071068 0.7071068 0 0" class="grey"/>
              <geom fromto="0 0 0 0 0 0.1845" size="0.05" class="link"/>
              <body name="link5" pos="0 0 0.1845">
                <inertial pos="0 0 0.1" mass="1.7" diaginertia="0.02 0.018 0.005"/>
                <joint name="joint5" axis="0 0 1" range="-2.967 2.967"/>
                <geom fromto="0 0 0 0 0 0.2155" size="0.045" class="link"/>
                <body name="link6" pos="0 0 0.2155">
                  <inertial pos="0 0 0.0" mass="1.8" diaginertia="0.005 0.0047 0.0036"/>
                  <joint name="joint6" axis="0 1 0" range="-2.094 2.094"/>
                  <geom type="cylinder" size="0.05 0.055" quat="0.7071068 0.7071068 0 0" class="grey"/>
                  <body name="link7" pos="0 0 0.081">
                    <inertial pos="0 0 0.03" mass="0.5" diaginertia="0.002 0.002 0.001"/>
                    <joint name="joint7" axis="0 0 1" range="-3.054 3.054"/>
                    <geom type="cylinder" size="0.04 0.02" pos="0 0 0.0" class="grey"/>
                    <!-- two-finger gripper, fingers fixed open: the task only reaches -->
                    <geom type="box" size="0.025 0.07 0.015" pos="0 0 0.035" class="grey"/>
                    <geom type="cylinder" size="0.02 0.05" pos="0 0 0.1" class="grey"/>
                    <geom type="box" size="0.03 0.06 0.012" pos="0 0 0.15" class="grey"/>
                    <geom type="box" size="0.012 0.008 0.055" pos="0 0.045 0.205" rgba="0.2 0.2 0.22 1"/>
                    <geom type="box" size="0.012 0.008 0.055" pos="0 -0.045 0.205" rgba="0.2 0.2 0.22 1"/>
                    <site name="gripper" pos="0 0 0.2" size="0.01" rgba="0 1 0 0.5"/>
                    <site name="fingertip" pos="0 0 0.26" size="0.008" rgba="1 1 0 1"/>
                  </body>
                </body>
              </body>
            </body>
          </body>
        </body>
      </body>
    </body>
  </worldbody>

  <actuator>
    <position name="joint1" joint="joint1" ctrlrange="-2.967 2.967"/>
    <position name="joint2" joint="joint2" ctrlrange="-2.094 2.094"/>
    <position name="joint3" joint="joint3" ctrlrange="-2.967 2.967"/>
    <position name="joint4" joint="joint4" ctrlrange="-2.094 2.094"/>
    <position name="joint5" joint="joint5" ctrlrange="-2.967 2.967"/>
    <position name="joint6" joint="joint6" ctrlrange="-2.094 2.094"/>
    <position name="joint7" joint="joint7" ctrlrange="-3.054 3.054"/>
  </actuator>
</mujoco>
