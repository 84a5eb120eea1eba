<?xml version="1.0" encoding="UTF-8"?>
<fmiModelDescription
  fmiVersion="2.0"
  modelName="dcmotor"
  guid="{6f1d2c3b-8a4e-4b7f-9c10-5d2e7a9b3c41}"
  description="A permanent-magnet DC motor driving an inertia: armature circuit (R, L, back EMF) and shaft (inertia, viscous friction, load torque); RK4 on sub-steps"
  generationTool="needle-twin example (hand-written)"
  variableNamingConvention="flat"
  numberOfEventIndicators="0">
  <CoSimulation
    modelIdentifier="dcmotor"
    needsExecutionTool="false"
    canHandleVariableCommunicationStepSize="true"
    canInterpolateInputs="false"
    maxOutputDerivativeOrder="0"
    canRunAsynchronuously="false"
    canBeInstantiatedOnlyOncePerProcess="false"
    canNotUseMemoryManagementFunctions="true"
    canGetAndSetFMUstate="false"
    canSerializeFMUstate="false"
    providesDirectionalDerivative="false"/>
  <UnitDefinitions>
    <Unit name="V"><BaseUnit kg="1" m="2" s="-3" A="-1"/></Unit>
    <Unit name="A"><BaseUnit A="1"/></Unit>
    <Unit name="Ohm"><BaseUnit kg="1" m="2" s="-3" A="-2"/></Unit>
    <Unit name="H"><BaseUnit kg="1" m="2" s="-2" A="-2"/></Unit>
    <Unit name="N.m"><BaseUnit kg="1" m="2" s="-2"/></Unit>
    <Unit name="N.m/A"><BaseUnit kg="1" m="2" s="-2" A="-1"/></Unit>
    <Unit name="V.s/rad"><BaseUnit kg="1" m="2" s="-2" A="-1" rad="-1"/></Unit>
    <Unit name="kg.m2"><BaseUnit kg="1" m="2"/></Unit>
    <Unit name="N.m.s/rad"><BaseUnit kg="1" m="2" s="-1" rad="-1"/></Unit>
    <Unit name="rad"><BaseUnit rad="1"/></Unit>
    <Unit name="rad/s"><BaseUnit rad="1" s="-1"/></Unit>
    <Unit name="s"><BaseUnit s="1"/></Unit>
  </UnitDefinitions>
  <DefaultExperiment startTime="0" stepSize="0.001"/>
  <ModelVariables>
    <!-- 1 --><ScalarVariable name="command.voltage_v" valueReference="0" causality="input" variability="continuous" description="Armature voltage, held over the step"><Real unit="V" start="0"/></ScalarVariable>
    <!-- 2 --><ScalarVariable name="load.torque_nm" valueReference="1" causality="input" variability="continuous" description="Load torque on the shaft, opposing positive speed, held over the step"><Real unit="N.m" start="0"/></ScalarVariable>
    <!-- 3 --><ScalarVariable name="shaft.speed_rad_per_s" valueReference="2" causality="output" variability="continuous" initial="exact" description="Shaft speed at the end of the step"><Real unit="rad/s" start="0"/></ScalarVariable>
    <!-- 4 --><ScalarVariable name="shaft.angle_rad" valueReference="3" causality="output" variability="continuous" initial="exact" description="Cumulative shaft angle at the end of the step"><Real unit="rad" start="0"/></ScalarVariable>
    <!-- 5 --><ScalarVariable name="shaft.current_a" valueReference="4" causality="output" variability="continuous" initial="exact" description="Armature current at the end of the step"><Real unit="A" start="0"/></ScalarVariable>
    <!-- 6 --><ScalarVariable name="resistance_ohm" valueReference="5" causality="parameter" variability="fixed" description="Armature resistance R"><Real unit="Ohm" start="1.0" min="0"/></ScalarVariable>
    <!-- 7 --><ScalarVariable name="inductance_h" valueReference="6" causality="parameter" variability="fixed" description="Armature inductance L"><Real unit="H" start="0.0005" min="0"/></ScalarVariable>
    <!-- 8 --><ScalarVariable name="torque_constant_nm_per_a" valueReference="7" causality="parameter" variability="fixed" description="Torque constant Kt"><Real unit="N.m/A" start="0.05" min="0"/></ScalarVariable>
    <!-- 9 --><ScalarVariable name="back_emf_v_s_per_rad" valueReference="8" causality="parameter" variability="fixed" description="Back-EMF constant Ke"><Real unit="V.s/rad" start="0.05" min="0"/></ScalarVariable>
    <!-- 10 --><ScalarVariable name="inertia_kg_m2" valueReference="9" causality="parameter" variability="fixed" description="Rotor and load inertia J"><Real unit="kg.m2" start="2e-05" min="0"/></ScalarVariable>
    <!-- 11 --><ScalarVariable name="viscous_friction_nm_s_per_rad" valueReference="10" causality="parameter" variability="fixed" description="Viscous friction b"><Real unit="N.m.s/rad" start="1e-05" min="0"/></ScalarVariable>
    <!-- 12 --><ScalarVariable name="max_substep_s" valueReference="11" causality="parameter" variability="fixed" description="Longest RK4 sub-step"><Real unit="s" start="0.0001" min="0"/></ScalarVariable>
  </ModelVariables>
  <ModelStructure>
    <Outputs>
      <Unknown index="3" dependencies=""/>
      <Unknown index="4" dependencies=""/>
      <Unknown index="5" dependencies=""/>
    </Outputs>
  </ModelStructure>
</fmiModelDescription>
