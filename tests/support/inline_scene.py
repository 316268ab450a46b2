"""A tiny inline MJCF scene for the camera, render and feature tests."""

SCENE_XML = """
<mujoco>
  <visual><headlight ambient="0.6 0.6 0.6" diffuse="0.4 0.4 0.4"/></visual>
  <worldbody>
    <light pos="0.3 0.2 2" dir="0 0 -1" castshadow="true"/>
    <geom type="box" size="1 1 0.005" rgba="1 1 1 1"/>
    <body name="marker" pos="0.03 0.02 0.005">
      <geom type="cylinder" size="0.012 0.0005" pos="0 0 0.0005" rgba="0 0 0 1"/>
      <site name="target" pos="0 0 0.001" size="0.001"/>
    </body>
    <body name="link1" pos="0 0 0.6">
      <joint name="j1" type="hinge" axis="0 1 0"/>
      <geom type="capsule" fromto="0 0 0 0 0 -0.15" size="0.01"/>
      <body name="link2" pos="0 0 -0.15">
        <joint name="j2" type="hinge" axis="1 0 0"/>
        <geom type="capsule" fromto="0 0 0 0.05 0 -0.05" size="0.01"/>
        <camera name="hand" pos="0.05 0 -0.07" fovy="60"/>
      </body>
    </body>
  </worldbody>
</mujoco>
"""
"""A camera (``hand``) on a 2-hinge arm above a white board with a black disc marker and a site
(``target``) at its centre; a shadow-casting light (the renderer must switch shadows off)."""
