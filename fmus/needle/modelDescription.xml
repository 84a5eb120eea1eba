<?xml version="1.0" encoding="UTF-8"?>
<fmiModelDescription
  fmiVersion="2.0"
  modelName="needle"
  guid="{5b0f3c1e-6a4d-4e0b-9a51-7d2c1f8e9a01}"
  description="Steerable-needle tip kinematics: unicycle (seed eqs 4.2-4.4) or bicycle (4.5-4.6) constant-curvature model, RK4 sub-stepped; curves toward the tip frame's -y axis"
  generationTool="needle-twin (hand-written wrapper, CasADi-generated model)"
  variableNamingConvention="flat"
  numberOfEventIndicators="0">
  <CoSimulation
    modelIdentifier="needle"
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
    <Unit name="mm"><BaseUnit m="1" factor="0.001"/></Unit>
    <Unit name="rad"><BaseUnit rad="1"/></Unit>
    <Unit name="s"><BaseUnit s="1"/></Unit>
    <Unit name="1"/>
  </UnitDefinitions>
  <TypeDefinitions>
    <SimpleType name="NeedleModel" description="Kinematic model of the needle tip">
      <Enumeration>
        <Item name="unicycle" value="0" description="Unicycle: the tip moves on a circle of radius r (eqs 4.2-4.4)"/>
        <Item name="bicycle" value="1" description="Bicycle: the tip leads the circle by the wheel distance l (eqs 4.5-4.6)"/>
      </Enumeration>
    </SimpleType>
  </TypeDefinitions>
  <DefaultExperiment startTime="0" stepSize="0.004"/>
  <ModelVariables>
    <!-- 1 --><ScalarVariable name="insertion_mm" valueReference="0" causality="input" variability="continuous" description="Cumulative insertion depth at the needle base; speed = change over each communication step / step size"><Real unit="mm" start="0"/></ScalarVariable>
    <!-- 2 --><ScalarVariable name="roll_rad" valueReference="1" causality="input" variability="continuous" description="Cumulative needle roll angle at the base; rotation speed = change over each communication step / step size"><Real unit="rad" start="0"/></ScalarVariable>
    <!-- 3 --><ScalarVariable name="tip2em.x_mm" valueReference="2" causality="output" variability="continuous" initial="calculated" description="Tip position x in the start frame"><Real unit="mm"/></ScalarVariable>
    <!-- 4 --><ScalarVariable name="tip2em.y_mm" valueReference="3" causality="output" variability="continuous" initial="calculated" description="Tip position y in the start frame"><Real unit="mm"/></ScalarVariable>
    <!-- 5 --><ScalarVariable name="tip2em.z_mm" valueReference="4" causality="output" variability="continuous" initial="calculated" description="Tip position z in the start frame"><Real unit="mm"/></ScalarVariable>
    <!-- 6 --><ScalarVariable name="tip2em.qx" valueReference="5" causality="output" variability="continuous" initial="calculated" description="Tip orientation quaternion x (Hamilton, scalar-last, tip to start frame)"><Real unit="1"/></ScalarVariable>
    <!-- 7 --><ScalarVariable name="tip2em.qy" valueReference="6" causality="output" variability="continuous" initial="calculated" description="Tip orientation quaternion y (Hamilton, scalar-last, tip to start frame)"><Real unit="1"/></ScalarVariable>
    <!-- 8 --><ScalarVariable name="tip2em.qz" valueReference="7" causality="output" variability="continuous" initial="calculated" description="Tip orientation quaternion z (Hamilton, scalar-last, tip to start frame)"><Real unit="1"/></ScalarVariable>
    <!-- 9 --><ScalarVariable name="tip2em.qw" valueReference="8" causality="output" variability="continuous" initial="calculated" description="Tip orientation quaternion w, the scalar part (Hamilton, scalar-last, tip to start frame)"><Real unit="1"/></ScalarVariable>
    <!-- 10 --><ScalarVariable name="model" valueReference="19" causality="parameter" variability="fixed" description="Kinematic model: unicycle (eqs 4.2-4.4) or bicycle (eqs 4.5-4.6)"><Enumeration declaredType="NeedleModel" start="0"/></ScalarVariable>
    <!-- 11 --><ScalarVariable name="radius_mm" valueReference="9" causality="parameter" variability="fixed" description="Radius of curvature r (eq 4.4)"><Real unit="mm" start="100" min="0"/></ScalarVariable>
    <!-- 12 --><ScalarVariable name="bicycle_length_mm" valueReference="10" causality="parameter" variability="fixed" description="Bicycle wheel distance l (eq 4.5); unused by the unicycle"><Real unit="mm" start="2"/></ScalarVariable>
    <!-- 13 --><ScalarVariable name="max_step_s" valueReference="11" causality="parameter" variability="fixed" description="Largest RK4 sub-step; each communication step is split into equal sub-steps no longer than this"><Real unit="s" start="0.001" min="0"/></ScalarVariable>
    <!-- 14 --><ScalarVariable name="start.x_mm" valueReference="12" causality="parameter" variability="fixed" description="Initial tip position x"><Real unit="mm" start="0"/></ScalarVariable>
    <!-- 15 --><ScalarVariable name="start.y_mm" valueReference="13" causality="parameter" variability="fixed" description="Initial tip position y"><Real unit="mm" start="0"/></ScalarVariable>
    <!-- 16 --><ScalarVariable name="start.z_mm" valueReference="14" causality="parameter" variability="fixed" description="Initial tip position z"><Real unit="mm" start="0"/></ScalarVariable>
    <!-- 17 --><ScalarVariable name="start.qx" valueReference="15" causality="parameter" variability="fixed" description="Initial tip orientation quaternion x (normalized at initialization)"><Real unit="1" start="0"/></ScalarVariable>
    <!-- 18 --><ScalarVariable name="start.qy" valueReference="16" causality="parameter" variability="fixed" description="Initial tip orientation quaternion y (normalized at initialization)"><Real unit="1" start="0"/></ScalarVariable>
    <!-- 19 --><ScalarVariable name="start.qz" valueReference="17" causality="parameter" variability="fixed" description="Initial tip orientation quaternion z (normalized at initialization)"><Real unit="1" start="0"/></ScalarVariable>
    <!-- 20 --><ScalarVariable name="start.qw" valueReference="18" causality="parameter" variability="fixed" description="Initial tip orientation quaternion w, the scalar part (normalized at initialization)"><Real unit="1" start="1"/></ScalarVariable>
  </ModelVariables>
  <ModelStructure>
    <Outputs>
      <Unknown index="3" dependencies=""/>
      <Unknown index="4" dependencies=""/>
      <Unknown index="5" dependencies=""/>
      <Unknown index="6" dependencies=""/>
      <Unknown index="7" dependencies=""/>
      <Unknown index="8" dependencies=""/>
      <Unknown index="9" dependencies=""/>
    </Outputs>
    <InitialUnknowns>
      <Unknown index="3" dependencies="14"/>
      <Unknown index="4" dependencies="15"/>
      <Unknown index="5" dependencies="16"/>
      <Unknown index="6" dependencies="17 18 19 20"/>
      <Unknown index="7" dependencies="17 18 19 20"/>
      <Unknown index="8" dependencies="17 18 19 20"/>
      <Unknown index="9" dependencies="17 18 19 20"/>
    </InitialUnknowns>
  </ModelStructure>
</fmiModelDescription>
