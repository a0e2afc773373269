<?xml version="1.0"?>
<!-- cmm3dof: the 3-DOF arm of seed 003 used as a coordinate measuring machine.
     Table 1 of the seed, read as Craig's modified DH convention (alpha_{i-1}, a_{i-1}, d_i,
     theta_i): its alpha and a indices run from 0 while d and theta run from 1. Lengths in m,
     angles in rad. Joint limits are our assumption (the seed states none). -->
<robot name="cmm3dof" xmlns:xacro="http://www.ros.org/wiki/xacro">
  <xacro:property name="deg" value="${pi/180}"/>
  <xacro:arg name="a3" default="0.15"/>

  <!-- One link of the modified-DH chain: Rx(alpha) Tx(a) Rz(theta) Tz(d). -->
  <xacro:macro name="mdh_joint" params="name parent child alpha a d type:=revolute">
    <joint name="${name}" type="${type}">
      <parent link="${parent}"/>
      <child link="${child}"/>
      <origin xyz="${a} ${-d*sin(alpha)} ${d*cos(alpha)}" rpy="${alpha} 0 0"/>
      <xacro:if value="${type == 'revolute'}">
        <axis xyz="0 0 1"/>
        <limit lower="${-170*deg}" upper="${170*deg}" effort="10" velocity="1"/>
      </xacro:if>
    </joint>
    <link name="${child}"/>
  </xacro:macro>

  <link name="base"/>
  <xacro:mdh_joint name="joint1" parent="base"  child="link1" alpha="0"          a="-0.51" d="0.10"/>
  <xacro:mdh_joint name="joint2" parent="link1" child="link2" alpha="${-90*deg}" a="0"     d="0.02"/>
  <xacro:mdh_joint name="joint3" parent="link2" child="link3" alpha="0"          a="0.31"  d="-0.02"/>
  <!-- End-effector frame (row e): Table 1 gives a3 = 0.15 m, Table 7 14 cm (xacro arg a3). -->
  <xacro:mdh_joint name="tip_joint" parent="link3" child="tip" alpha="0" a="$(arg a3)" d="0" type="fixed"/>
</robot>
