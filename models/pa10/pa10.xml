<mujoco model="pa10">
  <!--
    Mitsubishi Heavy Industries PA10-7C, 7-DOF arm, built from primitives.
    Every number is sourced in README.md. Angles in radians; the degree values
    are given in comments. Zero pose: arm straight up along +z. World x points
    forward (toward the target). Pitch joints (s2, e1, w1) turn about +y, so a
    positive angle tilts the arm forward (toward +x).
  -->
  <compiler angle="radian" autolimits="true"/>

  <option timestep="0.001" integrator="implicitfast"/>

  <visual>
    <global offwidth="640" offheight="480"/>
    <quality shadowsize="0"/>
  </visual>

  <default>
    <default class="pa10">
      <joint armature="0.00575"/>
      <default class="visual">
        <geom type="cylinder" contype="0" conaffinity="0" group="2" material="white"/>
        <default class="joint_housing">
          <geom material="grey"/>
        </default>
      </default>
      <default class="collision">
        <geom type="capsule" group="3" material="collision"/>
      </default>
      <site size="0.005" rgba="1 0 0 1" group="4"/>
    </default>
  </default>

  <asset>
    <material name="white" rgba="0.92 0.92 0.9 1" specular="0.3" shininess="0.3"/>
    <material name="grey" rgba="0.35 0.37 0.4 1" specular="0.3" shininess="0.3"/>
    <material name="black" rgba="0.08 0.08 0.08 1"/>
    <material name="blue" rgba="0.15 0.3 0.6 1"/>
    <material name="collision" rgba="0.8 0.2 0.2 0.4"/>
  </asset>

  <worldbody>
    <body name="base" childclass="pa10">
      <inertial pos="0 0 0.075" mass="3.04" diaginertia="0.0202 0.0202 0.0201"/>
      <geom class="visual" size="0.115 0.1" pos="0 0 0.1"/>
      <geom class="visual" size="0.13 0.008" pos="0 0 0.008" material="grey"/>
      <geom class="collision" type="cylinder" size="0.115 0.1" pos="0 0 0.1"/>

      <!-- S1: 0.200 above the base mounting face. -->
      <body name="s1_link" pos="0 0 0.2">
        <inertial pos="0 0 -0.052" mass="9.78" diaginertia="0.040 0.040 0.059"/>
        <joint name="s1" axis="0 0 1" range="-3.089233 3.089233"
          armature="0.75"/>  <!-- +-177 deg -->
        <geom class="joint_housing" size="0.115 0.01" pos="0 0 0.01"/>
        <geom class="visual" type="box" size="0.06 0.012 0.07" pos="0 0.087 0.08"/>
        <geom class="visual" type="box" size="0.06 0.012 0.07" pos="0 -0.087 0.08"/>
        <geom class="collision" type="box" size="0.06 0.1 0.07" pos="0 0 0.08"/>

        <!-- S2: 0.117 above S1, i.e. 0.317 above the base mounting face. -->
        <body name="s2_link" pos="0 0 0.117">
          <inertial pos="0 0 0.063" mass="8.41" diaginertia="0.085 0.085 0.018"/>
          <joint name="s2" axis="0 1 0" range="-1.640609 1.640609"
            armature="0.75"/>  <!-- +-94 deg -->
          <geom class="joint_housing" size="0.06 0.074" zaxis="0 1 0"/>
          <geom class="visual" size="0.06 0.13" pos="0 0 0.15"/>
          <geom class="collision" size="0.06 0.13" pos="0 0 0.15"/>

          <!-- S3: 0.317 above S2. -->
          <body name="s3_link" pos="0 0 0.317">
            <inertial pos="0 0 0.044" mass="3.51" diaginertia="0.0074 0.0074 0.0063"/>
            <joint name="s3" axis="0 0 1" range="-3.036873 3.036873"
              armature="0.2125"/>  <!-- +-174 deg -->
            <geom class="joint_housing" size="0.06 0.035" pos="0 0 0.0"/>
            <geom class="visual" type="box" size="0.05 0.012 0.07" pos="0 0.062 0.105"/>
            <geom class="visual" type="box" size="0.05 0.012 0.07" pos="0 -0.062 0.105"/>
            <geom class="collision" size="0.06 0.04" pos="0 0 0.04"/>

            <!-- E1: 0.133 above S3, i.e. 0.450 above S2. -->
            <body name="e1_link" pos="0 0 0.133">
              <inertial pos="0 0 0.046" mass="4.31" diaginertia="0.032 0.032 0.0056"/>
              <joint name="e1" axis="0 1 0" range="-2.391101 2.391101"
                armature="0.2125"/>  <!-- +-137 deg -->
              <geom class="joint_housing" size="0.05 0.05" zaxis="0 1 0"/>
              <geom class="visual" size="0.04 0.1" pos="0 0 0.14"/>
              <geom class="visual" size="0.05 0.03" pos="0 0 0.22"/>
              <geom class="collision" size="0.045 0.1" pos="0 0 0.14"/>

              <!-- E2: 0.285 above E1. -->
              <body name="e2_link" pos="0 0 0.285">
                <inertial pos="0 0 0.030" mass="3.45" diaginertia="0.013 0.013 0.0045"/>
                <joint name="e2" axis="0 0 1" range="-4.450590 4.450590"/>  <!-- +-255 deg -->
                <geom class="joint_housing" size="0.06 0.035"/>
                <geom class="visual" type="box" size="0.035 0.012 0.09" pos="0 0.062 0.13"/>
                <geom class="visual" type="box" size="0.035 0.012 0.09" pos="0 -0.062 0.13"/>
                <geom class="collision" size="0.06 0.04" pos="0 0 0.03"/>

                <!-- W1: 0.195 above E2, i.e. 0.480 above E1. -->
                <body name="w1_link" pos="0 0 0.195">
                  <inertial pos="0 0 -0.030" mass="1.46" diaginertia="0.0013 0.0013 0.0015"/>
                  <joint name="w1" axis="0 1 0" range="-2.879793 2.879793"/>  <!-- +-165 deg -->
                  <geom class="joint_housing" size="0.035 0.05" zaxis="0 1 0"/>
                  <geom class="visual" size="0.028 0.035" pos="0 0 -0.07"/>
                  <geom class="visual" size="0.033 0.01" pos="0 0 0.03"/>
                  <geom class="collision" type="sphere" size="0.04"/>

                  <!-- W2: rotates about the tool axis; the flange is 0.070 above W1. -->
                  <body name="w2_link" pos="0 0 0.04">
                    <inertial pos="0 0 0.001" mass="0.24" diaginertia="1e-4 1e-4 1e-4"/>
                    <joint name="w2" axis="0 0 1" range="-4.450590 4.450590"/>  <!-- +-255 deg -->
                    <geom class="joint_housing" size="0.04 0.015" pos="0 0 0.015"/>
                    <geom class="collision" size="0.04 0.015" pos="0 0 0.015" type="cylinder"/>
                    <site name="flange" pos="0 0 0.03"/>

                    <!-- Hand camera (massless), on the tool axis, looking along +z. -->
                    <geom name="camera_body" class="visual" type="box" size="0.03 0.025 0.012"
                      pos="0 0 0.042" material="black"/>
                    <geom name="camera_lens" class="visual" size="0.012 0.005" pos="0 0 0.059"
                      material="blue"/>
                    <camera name="hand_camera" pos="0 0 0.065" xyaxes="0 -1 0 -1 0 0" fovy="45"/>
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
    <!-- Velocity-command servos: ctrl = joint velocity [rad/s], limited to the
         joint's max velocity; the activation integrates it into a position
         target, clamped to the joint range; the torque is kp (target - q) - kv
         qdot, clamped to the torque limit. kp = w^2 M and kv = 2 sqrt(kp M)
         (critically damped), M the joint's inertia at home (armature included),
         w ~ 60 rad/s for s1..e1 and 125-150 rad/s for the light wrist. -->
    <intvelocity name="s1" joint="s1" kp="8000" kv="275" ctrlrange="-1 1"
      actrange="-3.089233 3.089233" forcerange="-200 200"/>
    <intvelocity name="s2" joint="s2" kp="20000" kv="700" ctrlrange="-1 1"
      actrange="-1.640609 1.640609" forcerange="-200 200"/>
    <intvelocity name="s3" joint="s3" kp="1000" kv="32" ctrlrange="-2 2"
      actrange="-3.036873 3.036873" forcerange="-80 80"/>
    <intvelocity name="e1" joint="e1" kp="4000" kv="125" ctrlrange="-2 2"
      actrange="-2.391101 2.391101" forcerange="-80 80"/>
    <intvelocity name="e2" joint="e2" kp="200" kv="3.2" ctrlrange="-6.283185 6.283185"
      actrange="-4.450590 4.450590" forcerange="-15 15"/>
    <intvelocity name="w1" joint="w1" kp="200" kv="2.7" ctrlrange="-6.283185 6.283185"
      actrange="-2.879793 2.879793" forcerange="-15 15"/>
    <intvelocity name="w2" joint="w2" kp="100" kv="1.5" ctrlrange="-6.283185 6.283185"
      actrange="-4.450590 4.450590" forcerange="-10 10"/>
  </actuator>

  <keyframe>
    <!-- The paper's posture: s2 30, e1 10, w1 50 deg, the others 0; the hand
         camera looks horizontally forward (s2 + e1 + w1 = 90 deg). -->
    <key name="home"
      qpos="0 0.5235988 0 0.1745329 0 0.8726646 0"
      act="0 0.5235988 0 0.1745329 0 0.8726646 0"/>
  </keyframe>
</mujoco>
