<mujoco model="pa10 scene">
  <!-- The PA10 on the floor, facing a target board 0.60 m ahead of its hand camera. -->
  <include file="pa10.xml"/>

  <statistic center="0.6 0 0.7" extent="1.2"/>

  <visual>
    <headlight diffuse="0.6 0.6 0.6" ambient="0.3 0.3 0.3" specular="0 0 0"/>
    <rgba haze="0.15 0.25 0.35 1"/>
    <global azimuth="-130" elevation="-20"/>
  </visual>

  <asset>
    <texture type="skybox" builtin="gradient" rgb1="0.3 0.5 0.7" rgb2="0 0 0" width="512"
      height="3072"/>
    <!-- A finite, untextured floor: on CPU rendering (llvmpipe) an infinite textured
         plane costs ~4.5 ms of the hand camera's ~7.5 ms frame (measured: 7.7 -> 3.2 ms). -->
    <material name="groundplane" rgba="0.18 0.26 0.34 1" reflectance="0"/>
    <texture name="marker" type="2d" file="assets/marker.png"/>
    <material name="marker" texture="marker" specular="0" shininess="0"/>
    <material name="board" rgba="1 1 1 1" specular="0" shininess="0"/>
  </asset>

  <worldbody>
    <light pos="0.6 0 3" dir="0 0 -1" directional="true" diffuse="0.6 0.6 0.6"/>
    <light pos="0 0 1.5" dir="1 0 -0.2" diffuse="0.4 0.4 0.4" specular="0 0 0"/>
    <geom name="floor" size="3 3 0.05" type="plane" material="groundplane"/>

    <!-- Target board (mocap: moved by the simulation, not by physics). Its front
         face looks at the robot (-x); the marker (ArUco 14 of DICT_4X4_50) is a 0.12 m
         square on it, turned about z so that the camera sees marker.png unmirrored. -->
    <body name="target" mocap="true" pos="1.25 0 1.0744">
      <geom name="board" type="box" size="0.005 0.2 0.15" material="board" contype="0"
        conaffinity="0"/>
      <geom name="marker" type="box" size="0.001 0.06 0.06" pos="-0.006 0 0"
        quat="0 0 0 1" material="marker" contype="0" conaffinity="0"/>
      <site name="target_marker" pos="-0.007 0 0" size="0.005" rgba="1 0 0 1" group="4"/>
      <!-- The marker's outer corners in ArUco's order, as the camera sees them at home:
           c0 top left, c1 top right, c2 bottom right, c3 bottom left (+y is the image's left). -->
      <site name="marker_c0" pos="-0.007 0.06 0.06" size="0.003" rgba="1 0 0 1" group="4"/>
      <site name="marker_c1" pos="-0.007 -0.06 0.06" size="0.003" rgba="1 0 0 1" group="4"/>
      <site name="marker_c2" pos="-0.007 -0.06 -0.06" size="0.003" rgba="1 0 0 1" group="4"/>
      <site name="marker_c3" pos="-0.007 0.06 -0.06" size="0.003" rgba="1 0 0 1" group="4"/>
    </body>
  </worldbody>
</mujoco>
