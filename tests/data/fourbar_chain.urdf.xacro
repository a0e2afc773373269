<?xml version="1.0"?>
<!-- Test mechanism: up to three planar four-bar stages in series, in the x-y plane.
     Stage k: input body (the motor crank for k = 1, else the output link of stage k-1)
     pivoting at A_k; coupler from the input body at radius l2 to the output link; output link
     pivoting at B_k = A_k + (l1, 0, 0). Ideal parallelogram: l1 = l3, l2 = l4. -->
<robot name="fourbar_chain" xmlns:xacro="http://www.ros.org/wiki/xacro"
       xmlns:kincal="https://kincal-pin.org/loops">
  <xacro:arg name="stages" default="1"/>
  <xacro:arg name="l1_1" default="0.100"/><xacro:arg name="l2_1" default="0.050"/>
  <xacro:arg name="l3_1" default="0.100"/><xacro:arg name="l4_1" default="0.050"/>
  <xacro:arg name="l1_2" default="0.074"/><xacro:arg name="l2_2" default="0.040"/>
  <xacro:arg name="l3_2" default="0.074"/><xacro:arg name="l4_2" default="0.040"/>
  <xacro:arg name="l1_3" default="0.024"/><xacro:arg name="l2_3" default="0.030"/>
  <xacro:arg name="l3_3" default="0.024"/><xacro:arg name="l4_3" default="0.030"/>
  <xacro:property name="stages" value="$(arg stages)"/>

  <xacro:macro name="rev" params="name parent child xyz">
    <joint name="${name}" type="revolute">
      <parent link="${parent}"/><child link="${child}"/>
      <origin xyz="${xyz}" rpy="0 0 0"/><axis xyz="0 0 1"/>
      <limit lower="-6.3" upper="6.3" effort="1" velocity="1"/>
    </joint>
    <link name="${child}"/>
  </xacro:macro>

  <!-- stage k: input body 'inp' (pivot A at ax on ground), lengths l1..l4 -->
  <xacro:macro name="stage" params="k inp ax l1 l2 l3 l4">
    <xacro:rev name="coupler_${k}" parent="${inp}" child="coupler_${k}_link" xyz="${l2} 0 0"/>
    <xacro:rev name="output_${k}" parent="ground" child="output_${k}_link" xyz="${ax + l1} 0 0"/>
    <kincal:loop name="stage${k}" type="planar">
      <kincal:frame link="coupler_${k}_link" xyz="${l3} 0 0"/>
      <kincal:frame link="output_${k}_link" xyz="${l4} 0 0"/>
    </kincal:loop>
    <kincal:reference joint="coupler_${k}" value="-0.8"/>
    <kincal:reference joint="output_${k}" value="${0.8 if k == 1 else 0.0}"/>
  </xacro:macro>

  <link name="ground"/>
  <xacro:rev name="motor" parent="ground" child="motor_link" xyz="0 0 0"/>
  <kincal:actuated joints="motor"/>
  <kincal:reference joint="motor" value="0.8"/>
  <xacro:stage k="1" inp="motor_link" ax="0" l1="$(arg l1_1)" l2="$(arg l2_1)" l3="$(arg l3_1)" l4="$(arg l4_1)"/>
  <xacro:if value="${stages >= 2}">
    <xacro:stage k="2" inp="output_1_link" ax="$(arg l1_1)" l1="$(arg l1_2)" l2="$(arg l2_2)" l3="$(arg l3_2)" l4="$(arg l4_2)"/>
  </xacro:if>
  <xacro:if value="${stages >= 3}">
    <xacro:stage k="3" inp="output_2_link" ax="${$(arg l1_1) + $(arg l1_2)}" l1="$(arg l1_3)" l2="$(arg l2_3)" l3="$(arg l3_3)" l4="$(arg l4_3)"/>
  </xacro:if>
</robot>
