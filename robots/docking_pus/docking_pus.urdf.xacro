<?xml version="1.0"?>
<!-- docking_pus: the 3-3-PUS perpendicular parallel docking simulator of seed 004.
     Frame O (base): x down along the docking axis (seed 004: poses with x < 0 lie "above
     the yOz plane"), y-z horizontal; vertical rails on the -x side; at the initial pose the
     platform frame P coincides with O. Six PUS chains: a prismatic rail (actuated), a
     universal joint (two revolutes), a link of length L to a spherical joint on the platform.
     The S joints lie on a circle of diameter 900 mm in the platform's y-z plane; three
     horizontal rails (in the plane x = 0) and three vertical rails (along x); at the initial
     pose every link is collinear with its rail and tangent to the circle. Lengths in m. -->
<robot name="docking_pus" xmlns:xacro="http://www.ros.org/wiki/xacro"
       xmlns:kincal="https://kincal-pin.org/loops">
  <xacro:arg name="radius" default="0.45"/>
  <xacro:arg name="link_length" default="1.2"/>
  <xacro:property name="r" value="$(arg radius)"/>
  <xacro:property name="L" value="$(arg link_length)"/>
  <xacro:property name="deg" value="${pi/180}"/>

  <link name="base"/>
  <!-- the moving platform: a free body, located by the six loops -->
  <joint name="platform_joint" type="floating"><parent link="base"/><child link="platform"/></joint>
  <link name="platform"/>

  <!-- One PUS chain. th: angle of the S joint on the circle; vertical: rail along x, else a
       horizontal rail along the circle's tangent. The rail frame has x along the link. -->
  <xacro:macro name="pus_leg" params="i th vertical">
    <xacro:property name="c" value="${cos(th)}"/>
    <xacro:property name="s" value="${sin(th)}"/>
    <link name="rail_${i}"/>
    <joint name="rail_${i}_mount" type="fixed">
      <parent link="base"/><child link="rail_${i}"/>
      <xacro:if value="${vertical}">
        <origin xyz="${-L} ${r*c} ${r*s}" rpy="${th} 0 0"/>
      </xacro:if>
      <xacro:unless value="${vertical}">
        <origin xyz="0 ${r*c + L*s} ${r*s - L*c}" rpy="${th} 0 0"/>
      </xacro:unless>
    </joint>
    <link name="rail_${i}_axis"/>
    <joint name="rail_${i}_turn" type="fixed">
      <parent link="rail_${i}"/><child link="rail_${i}_axis"/>
      <origin xyz="0 0 0" rpy="0 ${0 if vertical else -pi/2} 0"/>
    </joint>
    <joint name="slider_${i}" type="prismatic">
      <parent link="rail_${i}_axis"/><child link="slider_${i}_link"/>
      <axis xyz="1 0 0"/><limit lower="-0.6" upper="0.6" effort="1000" velocity="0.5"/>
    </joint>
    <link name="slider_${i}_link"/>
    <joint name="u_${i}_a" type="revolute">
      <parent link="slider_${i}_link"/><child link="u_${i}_cross"/>
      <axis xyz="0 0 1"/><limit lower="-1.5" upper="1.5" effort="1" velocity="1"/>
    </joint>
    <link name="u_${i}_cross"/>
    <joint name="u_${i}_b" type="revolute">
      <parent link="u_${i}_cross"/><child link="leg_${i}"/>
      <axis xyz="0 1 0"/><limit lower="-1.5" upper="1.5" effort="1" velocity="1"/>
    </joint>
    <link name="leg_${i}"/>
    <kincal:loop name="leg_${i}" type="point">
      <kincal:frame link="leg_${i}" xyz="${L} 0 0"/>
      <kincal:frame link="platform" xyz="0 ${r*c} ${r*s}"/>
    </kincal:loop>
    <!-- seed 004's parameters of chain i (Table I tolerances): m'_i, the S joint in the
         platform frame; g_i, the U centre at the initial pose in the base frame; k_i, the rail
         direction (two rotations about the U centre, normal to the rail); q0_i, the rail's
         zero; L_i, the link length -->
    <kincal:parameter name="leg_${i}.m_x" loop="leg_${i}" side="b" component="tx" tolerance="3" unit="mm"/>
    <kincal:parameter name="leg_${i}.m_y" loop="leg_${i}" side="b" component="ty" tolerance="3" unit="mm"/>
    <kincal:parameter name="leg_${i}.m_z" loop="leg_${i}" side="b" component="tz" tolerance="3" unit="mm"/>
    <kincal:parameter name="leg_${i}.g_x" joint="slider_${i}" component="tx" in="parent" tolerance="6" unit="mm"/>
    <kincal:parameter name="leg_${i}.g_y" joint="slider_${i}" component="ty" in="parent" tolerance="6" unit="mm"/>
    <kincal:parameter name="leg_${i}.g_z" joint="slider_${i}" component="tz" in="parent" tolerance="6" unit="mm"/>
    <kincal:parameter name="leg_${i}.k_a" joint="slider_${i}" component="ry" tolerance="0.005" unit="rad"/>
    <kincal:parameter name="leg_${i}.k_b" joint="slider_${i}" component="rz" tolerance="0.005" unit="rad"/>
    <kincal:parameter name="leg_${i}.q0" joint="slider_${i}" component="offset" tolerance="1" unit="mm"/>
    <kincal:parameter name="leg_${i}.L" loop="leg_${i}" side="a" component="tx" tolerance="3" unit="mm"/>
  </xacro:macro>

  <!-- M1..M3 at 90, 210, 330 deg on horizontal rails; M4..M6 30 deg further on vertical ones -->
  <xacro:pus_leg i="1" th="${90*deg}" vertical="False"/>
  <xacro:pus_leg i="2" th="${210*deg}" vertical="False"/>
  <xacro:pus_leg i="3" th="${330*deg}" vertical="False"/>
  <xacro:pus_leg i="4" th="${120*deg}" vertical="True"/>
  <xacro:pus_leg i="5" th="${240*deg}" vertical="True"/>
  <xacro:pus_leg i="6" th="${360*deg}" vertical="True"/>
  <kincal:actuated joints="slider_1 slider_2 slider_3 slider_4 slider_5 slider_6"/>
  <!-- seed 004 section 4: the workspace, a cylinder of diameter 500 mm and height 400 mm
       (about the docking axis x, centred on O: our assumption); orientations within 15 deg
       (Table IV's command poses turn up to 14 deg about each axis) -->
  <kincal:workspace link="platform" shape="cylinder" axis="x" radius="0.25" length="0.4"
                    max_angle="15" angle_unit="deg"/>
</robot>
