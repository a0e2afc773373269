<?xml version="1.0"?>
<!-- hybrid5dof: the 5-DOF serial-parallel hybrid arm of seed 002 (Table 1), in m and rad.
     Main arm: standard DH rows (a, alpha, d) = (0, 90deg, 0.08), (0.5, 0, 0), (0.43, 90deg, 0).
     theta1, theta2 are driven directly; theta3 through the L-K-P-E parallelogram whose motor
     crank is coaxial with joint 2 on link1 (l_s = 0.074). The 2-DOF RUS wrist sits at o4 (= DH
     frame 3): cranks of length s about the R1-R2 axis (y4), links of length u to S joints on the
     platform o5, carried at distance u by a central universal joint (beta about y4, then gamma
     about x). Each wrist crank is driven from a base motor (coaxial with joint 2) through three
     parallelograms in series: shoulder->elbow (coupler a2, cranks l_p1), elbow->pivot near the
     wrist (coupler a3 - l_p4, cranks l_p2), pivot->wrist crank (coupler l_p4, cranks l_p3).
     Every dimension the seed does not state is an assumption listed in README.md. -->
<robot name="hybrid5dof" xmlns:xacro="http://www.ros.org/wiki/xacro"
       xmlns:kincal="https://kincal-pin.org/loops">
  <xacro:property name="deg" value="${pi/180}"/>
  <xacro:arg name="d1" default="0.08"/> <xacro:arg name="a2" default="0.5"/>
  <xacro:arg name="a3" default="0.43"/> <xacro:arg name="ls" default="0.074"/>
  <xacro:arg name="r" default="0.0425"/> <xacro:arg name="s" default="0.04"/>
  <xacro:arg name="u" default="0.049"/>
  <xacro:arg name="lp1" default="0.05"/> <xacro:arg name="lp2" default="0.1"/>
  <xacro:arg name="lp3" default="0.074"/> <xacro:arg name="lp4" default="0.024"/>
  <!-- coupler length errors of the wrist drives' stages [m] (0 = ideal parallelograms) -->
  <xacro:arg name="dl_a1" default="0"/> <xacro:arg name="dl_a2" default="0"/> <xacro:arg name="dl_a3" default="0"/>
  <xacro:arg name="dl_b1" default="0"/> <xacro:arg name="dl_b2" default="0"/> <xacro:arg name="dl_b3" default="0"/>
  <xacro:property name="a2" value="$(arg a2)"/> <xacro:property name="a3" value="$(arg a3)"/>
  <xacro:property name="ls" value="$(arg ls)"/> <xacro:property name="r" value="$(arg r)"/>
  <xacro:property name="s" value="$(arg s)"/> <xacro:property name="u" value="$(arg u)"/>
  <xacro:property name="lp1" value="$(arg lp1)"/> <xacro:property name="lp2" value="$(arg lp2)"/>
  <xacro:property name="lp3" value="$(arg lp3)"/> <xacro:property name="lp4" value="$(arg lp4)"/>

  <xacro:macro name="rev" params="name parent child xyz:='0 0 0' rpy:='0 0 0' axis:='0 0 1' lim:=3.1">
    <joint name="${name}" type="revolute">
      <parent link="${parent}"/><child link="${child}"/>
      <origin xyz="${xyz}" rpy="${rpy}"/><axis xyz="${axis}"/>
      <limit lower="${-lim}" upper="${lim}" effort="10" velocity="1"/>
    </joint>
    <link name="${child}"/>
  </xacro:macro>
  <xacro:macro name="parallelogram" params="name coupler output a b">
    <kincal:loop name="${name}" type="planar">
      <kincal:frame link="${coupler}" xyz="${a} 0 0"/>
      <kincal:frame link="${output}" xyz="0 ${b} 0"/>
    </kincal:loop>
  </xacro:macro>

  <!-- main arm (standard DH: joint i+1 origin = Tz(d_i) Tx(a_i) Rx(alpha_i)) -->
  <link name="base_link"/>
  <xacro:rev name="theta1" parent="base_link" child="link1" lim="2.9"/>
  <xacro:rev name="theta2" parent="link1" child="upper_arm" xyz="0 0 $(arg d1)" rpy="${90*deg} 0 0" lim="1.6"/>
  <xacro:rev name="theta3" parent="upper_arm" child="forearm" xyz="${a2} 0 0" lim="1.4"/>
  <joint name="wrist_base_joint" type="fixed">
    <parent link="forearm"/><child link="wrist_base"/>
    <origin xyz="${a3} 0 0" rpy="${90*deg} 0 0"/>
  </joint>
  <link name="wrist_base"/>

  <!-- theta3 drive: motor crank coaxial with joint 2, coupler along the upper arm -->
  <xacro:rev name="motor3" parent="link1" child="motor3_crank" xyz="0 0 $(arg d1)" rpy="${90*deg} 0 0"/>
  <xacro:rev name="motor3_coupler" parent="motor3_crank" child="motor3_coupler_link" xyz="0 ${ls} 0"/>
  <xacro:parallelogram name="arm_parallelogram" coupler="motor3_coupler_link" output="forearm" a="${a2}" b="${ls}"/>

  <!-- wrist drive chain X (a: crank q1 at y4 = -r/2, b: crank q2 at y4 = +r/2) -->
  <xacro:macro name="wrist_chain" params="X side dl1 dl2 dl3">
    <xacro:rev name="wrist_${X}_motor" parent="link1" child="wrist_${X}_crank1" xyz="0 0 $(arg d1)" rpy="${90*deg} 0 0"/>
    <xacro:rev name="wrist_${X}_c1" parent="wrist_${X}_crank1" child="wrist_${X}_coupler1" xyz="0 ${lp1} 0"/>
    <!-- idlers within 85 deg of home: 5 deg clear of the flat (transmission-singular) stage -->
    <xacro:rev name="wrist_${X}_idler1" parent="upper_arm" child="wrist_${X}_idler1_link" xyz="${a2} 0 0" lim="1.4835"/>
    <xacro:parallelogram name="wrist_${X}_stage1" coupler="wrist_${X}_coupler1" output="wrist_${X}_idler1_link" a="${a2 + dl1}" b="${lp1}"/>
    <xacro:rev name="wrist_${X}_c2" parent="wrist_${X}_idler1_link" child="wrist_${X}_coupler2" xyz="0 ${lp2} 0"/>
    <xacro:rev name="wrist_${X}_idler2" parent="forearm" child="wrist_${X}_idler2_link" xyz="${a3 - lp4} 0 0" lim="1.4835"/>
    <xacro:parallelogram name="wrist_${X}_stage2" coupler="wrist_${X}_coupler2" output="wrist_${X}_idler2_link" a="${a3 - lp4 + dl2}" b="${lp2}"/>
    <xacro:rev name="wrist_${X}_c3" parent="wrist_${X}_idler2_link" child="wrist_${X}_coupler3" xyz="0 ${lp3} 0"/>
    <!-- the wrist crank q about the R1-R2 axis (y4 = forearm z; axis -z makes q > 0 lift U up) -->
    <xacro:rev name="wrist_${X}_crank" parent="forearm" child="wrist_${X}_crank_link" xyz="${a3} 0 ${side*r/2}" axis="0 0 -1" lim="1.5"/>
    <xacro:parallelogram name="wrist_${X}_stage3" coupler="wrist_${X}_coupler3" output="wrist_${X}_crank_link" a="${lp4 + dl3}" b="${lp3}"/>
    <!-- RUS leg: universal joint at the crank tip U, link of length u to the S joint -->
    <xacro:rev name="wrist_${X}_u1" parent="wrist_${X}_crank_link" child="wrist_${X}_ucross" xyz="${s} 0 0" lim="1.5"/>
    <xacro:rev name="wrist_${X}_u2" parent="wrist_${X}_ucross" child="wrist_${X}_leg" axis="1 0 0" lim="1.5"/>
    <kincal:loop name="wrist_${X}_leg" type="point">
      <kincal:frame link="wrist_${X}_leg" xyz="0 ${-u} 0"/>
      <kincal:frame link="wrist_platform" xyz="${s} ${side*r/2} 0"/>
    </kincal:loop>
    <!-- seed 002 Table 2, wrist chain X: the stages' cranks l_s and couplers l_t, the crank s,
         the leg u -->
    <xacro:macro name="stage_params" params="k">
      <kincal:parameter name="wrist_${X}_stage${k}.l_s" joint="wrist_${X}_c${k}" component="ty" tolerance="0.074" unit="mm"/>
      <kincal:parameter name="wrist_${X}_stage${k}.l_t" loop="wrist_${X}_stage${k}" side="a" component="tx" tolerance="0.155" unit="mm"/>
    </xacro:macro>
    <xacro:stage_params k="1"/> <xacro:stage_params k="2"/> <xacro:stage_params k="3"/>
    <kincal:parameter name="wrist_${X}.s" joint="wrist_${X}_u1" component="tx" tolerance="0.052" unit="mm"/>
    <kincal:parameter name="wrist_${X}.u" loop="wrist_${X}_leg" side="a" component="ty" scale="-1" tolerance="0.062" unit="mm"/>
    <kincal:parameter name="wrist_${X}.q0" joint="wrist_${X}_motor" component="offset" tolerance="0.2" unit="deg"/>
  </xacro:macro>
  <xacro:wrist_chain X="a" side="-1" dl1="$(arg dl_a1)" dl2="$(arg dl_a2)" dl3="$(arg dl_a3)"/>
  <xacro:wrist_chain X="b" side="1" dl1="$(arg dl_b1)" dl2="$(arg dl_b2)" dl3="$(arg dl_b3)"/>

  <!-- central universal joint at o4 and the moving platform o5 at distance u -->
  <xacro:rev name="wrist_beta" parent="wrist_base" child="wrist_cross" axis="0 1 0" lim="1.2"/>
  <xacro:rev name="wrist_gamma" parent="wrist_cross" child="wrist_gamma_link" axis="1 0 0" lim="1.2"/>
  <joint name="wrist_platform_joint" type="fixed">
    <parent link="wrist_gamma_link"/><child link="wrist_platform"/><origin xyz="0 0 ${u}"/>
  </joint>
  <link name="wrist_platform"/>
  <link name="tool"/>
  <joint name="tool_joint" type="fixed"><parent link="wrist_platform"/><child link="tool"/></joint>

  <kincal:actuated joints="theta1 theta2 motor3 wrist_a_motor wrist_b_motor"/>

  <!-- seed 002 Table 2, main arm (DH row i moves the joints coaxial with joint i+1 alike:
       a_i along x, alpha_i about x of the joint's own frame, d_i along the previous axis;
       theta_i the reading's zero; theta3, set by the parallelogram, the zero of its motor;
       beta3, MDH's rotation about the forearm's y, turns the wrist) and the theta3 drive -->
  <xacro:property name="j2" value="theta2 motor3 wrist_a_motor wrist_b_motor"/>
  <xacro:property name="j3" value="theta3 wrist_a_idler1 wrist_b_idler1"/>
  <xacro:property name="j4" value="wrist_beta wrist_a_crank wrist_b_crank"/>
  <kincal:parameter name="main.a1" joint="${j2}" component="tx" tolerance="0.115" unit="mm"/>
  <kincal:parameter name="main.alpha1" joint="${j2}" component="rx" tolerance="0.2" unit="deg"/>
  <kincal:parameter name="main.d1" joint="${j2}" component="tz" in="parent" tolerance="0.037" unit="mm"/>
  <kincal:parameter name="main.theta1" joint="theta1" component="offset" tolerance="0.2" unit="deg"/>
  <kincal:parameter name="main.a2" joint="${j3}" component="tx" tolerance="0.155" unit="mm"/>
  <kincal:parameter name="main.alpha2" joint="${j3}" component="rx" tolerance="0.2" unit="deg"/>
  <kincal:parameter name="main.d2" joint="${j3}" component="tz" in="parent" tolerance="0.062" unit="mm"/>
  <kincal:parameter name="main.theta2" joint="theta2" component="offset" tolerance="0.2" unit="deg"/>
  <kincal:parameter name="main.a3" joint="${j4}" component="tx" in="parent" tolerance="0.155" unit="mm"/>
  <kincal:parameter name="main.alpha3" joint="${j4}" component="rx" in="parent" tolerance="0.2" unit="deg"/>
  <kincal:parameter name="main.d3" joint="${j4}" component="tz" in="parent" tolerance="0.074" unit="mm"/>
  <kincal:parameter name="main.theta3" joint="motor3" component="offset" tolerance="0.2" unit="deg"/>
  <kincal:parameter name="main.beta3" joint="${j4}" component="ry" in="parent" tolerance="0.2" unit="deg"/>
  <kincal:parameter name="arm.l_s" joint="motor3_coupler" component="ty" tolerance="0.074" unit="mm"/>
  <kincal:parameter name="arm.l_t" loop="arm_parallelogram" side="a" component="tx" tolerance="0.155" unit="mm"/>
  <!-- the wrist: R1R2 (cranks' spacing), S1S2 (the platform's), F1U1 (platform distance) -->
  <kincal:parameter name="wrist.r" tolerance="0.062" unit="mm">
    <kincal:term joint="wrist_a_crank" component="tz" scale="-0.5"/>
    <kincal:term joint="wrist_b_crank" component="tz" scale="0.5"/>
  </kincal:parameter>
  <kincal:parameter name="wrist.r_platform" tolerance="0.062" unit="mm">
    <kincal:term loop="wrist_a_leg" side="b" component="ty" scale="-0.5"/>
    <kincal:term loop="wrist_b_leg" side="b" component="ty" scale="0.5"/>
  </kincal:parameter>
  <kincal:parameter name="wrist.u" tolerance="0.062" unit="mm">
    <kincal:term loop="wrist_a_leg" side="b" component="tz"/>
    <kincal:term loop="wrist_b_leg" side="b" component="tz"/>
  </kincal:parameter>
</robot>
