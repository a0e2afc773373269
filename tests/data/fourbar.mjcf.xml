<mujoco model="fourbar">
  <worldbody>
    <body name="ground" pos="0 0 0">
      <body name="crank" pos="0 0 0">
        <joint name="motor" type="hinge" axis="0 0 1" ref="0"/>
        <geom type="capsule" fromto="0 0 0 0.05 0 0" size="0.005"/>
        <body name="coupler" pos="0.05 0 0">
          <joint name="cj" type="hinge" axis="0 0 1"/>
          <geom type="capsule" fromto="0 0 0 0.1 0 0" size="0.005"/>
        </body>
      </body>
      <body name="out" pos="0.1 0 0">
        <joint name="oj" type="hinge" axis="0 0 1"/>
        <geom type="capsule" fromto="0 0 0 0.05 0 0" size="0.005"/>
      </body>
    </body>
  </worldbody>
  <equality>
    <connect body1="coupler" body2="out" anchor="0.1 0 0"/>
  </equality>
  <actuator><motor joint="motor"/></actuator>
</mujoco>
