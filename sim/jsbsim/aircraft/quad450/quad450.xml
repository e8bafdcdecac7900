<?xml version="1.0"?>
<!--
  A 1.5 kg X-frame quadrotor (450 mm motor-to-motor) for the SITL vehicle.
  Only external reactions act on it, driven every step by sim/quadrotor_fdm.py:
  four rotor thrusts (body -z, lbf), a yaw couple (two opposite side forces) and three body-axis drag forces.
  Structural frame: x aft, y right, z up (metres). Motors, ArduCopter X numbering:
  1 front-right, 2 rear-left, 3 front-left, 4 rear-right.
-->
<fdm_config name="quad450" version="2.0" release="BETA">
  <fileheader>
    <author>rlrco-autopilot</author>
    <description>X-frame quadrotor, 1.5 kg, 0.225 m arms, driven by external reactions</description>
  </fileheader>
  <metrics>
    <wingarea unit="M2">0.05</wingarea>
    <wingspan unit="M">0.45</wingspan>
    <chord unit="M">0.1</chord>
    <location name="AERORP" unit="M"><x>0</x><y>0</y><z>0</z></location>
    <location name="EYEPOINT" unit="M"><x>0</x><y>0</y><z>0</z></location>
    <location name="VRP" unit="M"><x>0</x><y>0</y><z>0</z></location>
  </metrics>
  <mass_balance>
    <emptywt unit="KG">1.5</emptywt>
    <location name="CG" unit="M"><x>0</x><y>0</y><z>0</z></location>
    <ixx unit="KG*M2">0.0150</ixx>
    <iyy unit="KG*M2">0.0150</iyy>
    <izz unit="KG*M2">0.0270</izz>
    <ixy unit="KG*M2">0</ixy>
    <ixz unit="KG*M2">0</ixz>
    <iyz unit="KG*M2">0</iyz>
  </mass_balance>
  <ground_reactions>
    <contact name="skid_fr" type="STRUCTURE">
      <location unit="M"><x>-0.12</x><y>0.12</y><z>-0.10</z></location>
      <static_friction>0.8</static_friction><dynamic_friction>0.5</dynamic_friction>
      <spring_coeff unit="N/M">1500</spring_coeff><damping_coeff unit="N/M/SEC">60</damping_coeff>
    </contact>
    <contact name="skid_rl" type="STRUCTURE">
      <location unit="M"><x>0.12</x><y>-0.12</y><z>-0.10</z></location>
      <static_friction>0.8</static_friction><dynamic_friction>0.5</dynamic_friction>
      <spring_coeff unit="N/M">1500</spring_coeff><damping_coeff unit="N/M/SEC">60</damping_coeff>
    </contact>
    <contact name="skid_fl" type="STRUCTURE">
      <location unit="M"><x>-0.12</x><y>-0.12</y><z>-0.10</z></location>
      <static_friction>0.8</static_friction><dynamic_friction>0.5</dynamic_friction>
      <spring_coeff unit="N/M">1500</spring_coeff><damping_coeff unit="N/M/SEC">60</damping_coeff>
    </contact>
    <contact name="skid_rr" type="STRUCTURE">
      <location unit="M"><x>0.12</x><y>0.12</y><z>-0.10</z></location>
      <static_friction>0.8</static_friction><dynamic_friction>0.5</dynamic_friction>
      <spring_coeff unit="N/M">1500</spring_coeff><damping_coeff unit="N/M/SEC">60</damping_coeff>
    </contact>
  </ground_reactions>
  <propulsion/>
  <external_reactions>
    <force name="rotor1" frame="BODY">
      <location unit="M"><x>-0.1591</x><y>0.1591</y><z>0</z></location>
      <direction><x>0</x><y>0</y><z>-1</z></direction>
    </force>
    <force name="rotor2" frame="BODY">
      <location unit="M"><x>0.1591</x><y>-0.1591</y><z>0</z></location>
      <direction><x>0</x><y>0</y><z>-1</z></direction>
    </force>
    <force name="rotor3" frame="BODY">
      <location unit="M"><x>-0.1591</x><y>-0.1591</y><z>0</z></location>
      <direction><x>0</x><y>0</y><z>-1</z></direction>
    </force>
    <force name="rotor4" frame="BODY">
      <location unit="M"><x>0.1591</x><y>0.1591</y><z>0</z></location>
      <direction><x>0</x><y>0</y><z>-1</z></direction>
    </force>
    <!-- the rotors' yaw reaction torque as a couple: +y at 0.1 m ahead, -y at 0.1 m behind the CG -->
    <force name="yaw_front" frame="BODY">
      <location unit="M"><x>-0.1</x><y>0</y><z>0</z></location>
      <direction><x>0</x><y>1</y><z>0</z></direction>
    </force>
    <force name="yaw_aft" frame="BODY">
      <location unit="M"><x>0.1</x><y>0</y><z>0</z></location>
      <direction><x>0</x><y>-1</y><z>0</z></direction>
    </force>
    <force name="drag_x" frame="BODY">
      <location unit="M"><x>0</x><y>0</y><z>0</z></location>
      <direction><x>1</x><y>0</y><z>0</z></direction>
    </force>
    <force name="drag_y" frame="BODY">
      <location unit="M"><x>0</x><y>0</y><z>0</z></location>
      <direction><x>0</x><y>1</y><z>0</z></direction>
    </force>
    <force name="drag_z" frame="BODY">
      <location unit="M"><x>0</x><y>0</y><z>0</z></location>
      <direction><x>0</x><y>0</y><z>1</z></direction>
    </force>
  </external_reactions>
  <aerodynamics/>
</fdm_config>
