<?xml version="1.0"?>
<!-- Test mechanism: a planar parallelogram (motor crank l2 = 0.05 m, coupler 0.1 m kept
     parallel to the ground) whose coupler bar hits a box on the ground when the crank is
     near +90 deg: sin(motor) > 0.8, motor in (0.93, 2.21) rad. For the self-collision check
     of closed-loop planning. -->
<robot name="fourbar_collide" xmlns:kincal="https://kincal-pin.org/loops">
  <link name="ground">
    <collision><origin xyz="0.07 0.05 0"/><geometry><box size="0.02 0.01 0.02"/></geometry></collision>
  </link>
  <joint name="motor" type="revolute">
    <parent link="ground"/><child link="motor_link"/><origin xyz="0 0 0"/><axis xyz="0 0 1"/>
    <limit lower="-3" upper="3" effort="1" velocity="1"/>
  </joint>
  <link name="motor_link"/>
  <joint name="coupler" type="revolute">
    <parent link="motor_link"/><child link="coupler_link"/><origin xyz="0.05 0 0"/><axis xyz="0 0 1"/>
    <limit lower="-6.3" upper="6.3" effort="1" velocity="1"/>
  </joint>
  <link name="coupler_link">
    <collision><origin xyz="0.05 0 0"/><geometry><box size="0.1 0.01 0.01"/></geometry></collision>
  </link>
  <joint name="output" type="revolute">
    <parent link="ground"/><child link="output_link"/><origin xyz="0.1 0 0"/><axis xyz="0 0 1"/>
    <limit lower="-6.3" upper="6.3" effort="1" velocity="1"/>
  </joint>
  <link name="output_link"/>
  <joint name="tip_joint" type="fixed">
    <parent link="output_link"/><child link="tip"/><origin xyz="0.05 0.02 0"/>
  </joint>
  <link name="tip"/>
  <kincal:loop name="parallelogram" type="planar">
    <kincal:frame link="coupler_link" xyz="0.1 0 0"/>
    <kincal:frame link="output_link" xyz="0.05 0 0"/>
  </kincal:loop>
  <kincal:actuated joints="motor"/>
  <kincal:reference joint="motor" value="0.8"/>
  <kincal:reference joint="coupler" value="-0.8"/>
  <kincal:reference joint="output" value="0.8"/>
</robot>
