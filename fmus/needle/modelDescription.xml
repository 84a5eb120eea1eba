<?xml version="1.0" encoding="UTF-8"?>
<fmiModelDescription
  fmiVersion="2.0"
  modelName="needle"
  guid="{5b0f3c1e-6a4d-4e0b-9a51-7d2c1f8e9a02}"
  description="Steerable-needle kinematics (seed chapter 4): unicycle (eqs 4.2-4.4), bicycle (4.5-4.6), kinked-tip unicycle, or flexure-tip (4.9-4.25, quaternion form 4.37), RK4 sub-stepped; curves toward the tip frame's -y axis"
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
    canGetAndSetFMUstate="true"
    canSerializeFMUstate="true"
    providesDirectionalDerivative="false"/>
  <UnitDefinitions>
    <Unit name="mm"><BaseUnit m="1" factor="0.001"/></Unit>
    <Unit name="rad"><BaseUnit rad="1"/></Unit>
    <Unit name="deg"><BaseUnit rad="1" factor="0.017453292519943295"/></Unit>
    <Unit name="s"><BaseUnit s="1"/></Unit>
    <Unit name="N.s"><BaseUnit kg="1" m="1" s="-1"/></Unit>
    <Unit name="N/rad"><BaseUnit kg="1" m="1" s="-2" rad="-1"/></Unit>
    <Unit name="N.m"><BaseUnit kg="1" m="2" s="-2"/></Unit>
    <Unit name="N.m.s/rad"><BaseUnit kg="1" m="2" s="-1" rad="-1"/></Unit>
    <Unit name="1"/>
  </UnitDefinitions>
  <TypeDefinitions>
    <SimpleType name="NeedleModel" description="Kinematic model of the needle">
      <Enumeration>
        <Item name="unicycle" value="0" description="Unicycle: the tip moves on a circle of radius r (eqs 4.2-4.4)"/>
        <Item name="bicycle" value="1" description="Bicycle: the tip leads the circle by the wheel distance l (eqs 4.5-4.6)"/>
        <Item name="kinked" value="2" description="Kinked tip: the unicycle (radius kinked_radius_mm) with a fixed kink of kink_deg between shaft and tip"/>
        <Item name="flexure" value="3" description="Flexure tip: base and tip frames joined by a passive hinge with a hard stop (eqs 4.9-4.25)"/>
      </Enumeration>
    </SimpleType>
  </TypeDefinitions>
  <DefaultExperiment startTime="0" stepSize="0.004"/>
  <ModelVariables>
    <!-- 1 --><ScalarVariable name="insertion_mm" valueReference="0" causality="input" variability="continuous" description="Cumulative insertion depth at the needle base; speed = change over each communication step / step size"><Real unit="mm" start="0"/></ScalarVariable>
    <!-- 2 --><ScalarVariable name="roll_rad" valueReference="1" causality="input" variability="continuous" description="Cumulative needle roll angle at the base; rotation speed = change over each communication step / step size"><Real unit="rad" start="0"/></ScalarVariable>
    <!-- 3 --><ScalarVariable name="tip2em.x_mm" valueReference="2" causality="output" variability="continuous" initial="calculated" description="Tip position x in the start frame (flexure: the hinge p_n)"><Real unit="mm"/></ScalarVariable>
    <!-- 4 --><ScalarVariable name="tip2em.y_mm" valueReference="3" causality="output" variability="continuous" initial="calculated" description="Tip position y in the start frame (flexure: the hinge p_n)"><Real unit="mm"/></ScalarVariable>
    <!-- 5 --><ScalarVariable name="tip2em.z_mm" valueReference="4" causality="output" variability="continuous" initial="calculated" description="Tip position z in the start frame (flexure: the hinge p_n)"><Real unit="mm"/></ScalarVariable>
    <!-- 6 --><ScalarVariable name="tip2em.qx" valueReference="5" causality="output" variability="continuous" initial="calculated" description="Tip orientation quaternion x (Hamilton, scalar-last, tip to start frame; flexure: q_t, kinked: shaft with the kink)"><Real unit="1"/></ScalarVariable>
    <!-- 7 --><ScalarVariable name="tip2em.qy" valueReference="6" causality="output" variability="continuous" initial="calculated" description="Tip orientation quaternion y (Hamilton, scalar-last, tip to start frame; flexure: q_t, kinked: shaft with the kink)"><Real unit="1"/></ScalarVariable>
    <!-- 8 --><ScalarVariable name="tip2em.qz" valueReference="7" causality="output" variability="continuous" initial="calculated" description="Tip orientation quaternion z (Hamilton, scalar-last, tip to start frame; flexure: q_t, kinked: shaft with the kink)"><Real unit="1"/></ScalarVariable>
    <!-- 9 --><ScalarVariable name="tip2em.qw" valueReference="8" causality="output" variability="continuous" initial="calculated" description="Tip orientation quaternion w, the scalar part (Hamilton, scalar-last, tip to start frame; flexure: q_t, kinked: shaft with the kink)"><Real unit="1"/></ScalarVariable>
    <!-- 10 --><ScalarVariable name="model" valueReference="19" causality="parameter" variability="fixed" description="Kinematic model: unicycle (eqs 4.2-4.4), bicycle (4.5-4.6), kinked (unicycle with a fixed kink) or flexure (4.9-4.25)"><Enumeration declaredType="NeedleModel" start="0"/></ScalarVariable>
    <!-- 11 --><ScalarVariable name="radius_mm" valueReference="9" causality="parameter" variability="fixed" description="Radius of curvature r of the unicycle and bicycle (eq 4.4)"><Real unit="mm" start="100" min="0"/></ScalarVariable>
    <!-- 12 --><ScalarVariable name="bicycle_length_mm" valueReference="10" causality="parameter" variability="fixed" description="Bicycle wheel distance l (eq 4.5); unused by the other models"><Real unit="mm" start="2"/></ScalarVariable>
    <!-- 13 --><ScalarVariable name="max_step_s" valueReference="11" causality="parameter" variability="fixed" description="Largest RK4 sub-step; each communication step is split into equal sub-steps no longer than this"><Real unit="s" start="0.001" min="0"/></ScalarVariable>
    <!-- 14 --><ScalarVariable name="start.x_mm" valueReference="12" causality="parameter" variability="fixed" description="Initial tip position x"><Real unit="mm" start="0"/></ScalarVariable>
    <!-- 15 --><ScalarVariable name="start.y_mm" valueReference="13" causality="parameter" variability="fixed" description="Initial tip position y"><Real unit="mm" start="0"/></ScalarVariable>
    <!-- 16 --><ScalarVariable name="start.z_mm" valueReference="14" causality="parameter" variability="fixed" description="Initial tip position z"><Real unit="mm" start="0"/></ScalarVariable>
    <!-- 17 --><ScalarVariable name="start.qx" valueReference="15" causality="parameter" variability="fixed" description="Initial orientation quaternion x of the shaft (flexure: base and tip, hinge straight; normalized at initialization)"><Real unit="1" start="0"/></ScalarVariable>
    <!-- 18 --><ScalarVariable name="start.qy" valueReference="16" causality="parameter" variability="fixed" description="Initial orientation quaternion y of the shaft (flexure: base and tip, hinge straight; normalized at initialization)"><Real unit="1" start="0"/></ScalarVariable>
    <!-- 19 --><ScalarVariable name="start.qz" valueReference="17" causality="parameter" variability="fixed" description="Initial orientation quaternion z of the shaft (flexure: base and tip, hinge straight; normalized at initialization)"><Real unit="1" start="0"/></ScalarVariable>
    <!-- 20 --><ScalarVariable name="start.qw" valueReference="18" causality="parameter" variability="fixed" description="Initial orientation quaternion w, the scalar part of the shaft (flexure: base and tip, hinge straight; normalized at initialization)"><Real unit="1" start="1"/></ScalarVariable>
    <!-- 21 --><ScalarVariable name="base2em.x_mm" valueReference="20" causality="output" variability="continuous" initial="calculated" description="Needle base position x at the hinge (= tip position)"><Real unit="mm"/></ScalarVariable>
    <!-- 22 --><ScalarVariable name="base2em.y_mm" valueReference="21" causality="output" variability="continuous" initial="calculated" description="Needle base position y at the hinge (= tip position)"><Real unit="mm"/></ScalarVariable>
    <!-- 23 --><ScalarVariable name="base2em.z_mm" valueReference="22" causality="output" variability="continuous" initial="calculated" description="Needle base position z at the hinge (= tip position)"><Real unit="mm"/></ScalarVariable>
    <!-- 24 --><ScalarVariable name="base2em.qx" valueReference="23" causality="output" variability="continuous" initial="calculated" description="Needle base (shaft) orientation quaternion x (Hamilton, scalar-last, base to start frame; flexure: q_n at the hinge)"><Real unit="1"/></ScalarVariable>
    <!-- 25 --><ScalarVariable name="base2em.qy" valueReference="24" causality="output" variability="continuous" initial="calculated" description="Needle base (shaft) orientation quaternion y (Hamilton, scalar-last, base to start frame; flexure: q_n at the hinge)"><Real unit="1"/></ScalarVariable>
    <!-- 26 --><ScalarVariable name="base2em.qz" valueReference="25" causality="output" variability="continuous" initial="calculated" description="Needle base (shaft) orientation quaternion z (Hamilton, scalar-last, base to start frame; flexure: q_n at the hinge)"><Real unit="1"/></ScalarVariable>
    <!-- 27 --><ScalarVariable name="base2em.qw" valueReference="26" causality="output" variability="continuous" initial="calculated" description="Needle base (shaft) orientation quaternion w, the scalar part (Hamilton, scalar-last, base to start frame; flexure: q_n at the hinge)"><Real unit="1"/></ScalarVariable>
    <!-- 28 --><ScalarVariable name="hinge_angle_rad" valueReference="27" causality="output" variability="continuous" initial="calculated" description="Angle between the base z_n and tip z_t axes (flexure hinge; kinked: the kink; 0 otherwise)"><Real unit="rad"/></ScalarVariable>
    <!-- 29 --><ScalarVariable name="kinked_radius_mm" valueReference="28" causality="parameter" variability="fixed" description="Radius of curvature r of the kinked-tip model (default: the seed's chapter 4 kinked-tip fit)"><Real unit="mm" start="110" min="0"/></ScalarVariable>
    <!-- 30 --><ScalarVariable name="kink_deg" valueReference="29" causality="parameter" variability="fixed" description="Kink angle between shaft and tip of the kinked-tip model (about the tip x axis, toward -y)"><Real unit="deg" start="20"/></ScalarVariable>
    <!-- 31 --><ScalarVariable name="c_p" valueReference="30" causality="parameter" variability="fixed" description="Flexure: heading weight of z_n in the base velocity (eq 4.10), in [0, 1]"><Real unit="1" start="0.4" min="0" max="1"/></ScalarVariable>
    <!-- 32 --><ScalarVariable name="c_n" valueReference="31" causality="parameter" variability="fixed" description="Flexure: base torque gain (eq 4.13); the speed enters in m/s"><Real unit="N.s" start="100"/></ScalarVariable>
    <!-- 33 --><ScalarVariable name="c_b" valueReference="32" causality="parameter" variability="fixed" description="Flexure: bevel torque gain (eq 4.22); the speed enters in m/s"><Real unit="N.s" start="200"/></ScalarVariable>
    <!-- 34 --><ScalarVariable name="c_t" valueReference="33" causality="parameter" variability="fixed" description="Flexure: trailer torque gain (eq 4.23); the speed enters in m/s"><Real unit="N.s" start="150"/></ScalarVariable>
    <!-- 35 --><ScalarVariable name="k_x" valueReference="34" causality="parameter" variability="fixed" description="Flexure: hinge and tissue stiffness about x_t (eq 4.21)"><Real unit="N/rad" start="1"/></ScalarVariable>
    <!-- 36 --><ScalarVariable name="k_y" valueReference="35" causality="parameter" variability="fixed" description="Flexure: hinge and tissue stiffness about y_t (eq 4.21)"><Real unit="N/rad" start="10"/></ScalarVariable>
    <!-- 37 --><ScalarVariable name="b" valueReference="36" causality="parameter" variability="fixed" description="Flexure: rotational damping of the tissue (eqs 4.12, 4.19); c_n r sin(theta_max) for r = 110 mm (eq 4.17)"><Real unit="N.m.s/rad" start="3.76" min="0"/></ScalarVariable>
    <!-- 38 --><ScalarVariable name="beta" valueReference="37" causality="parameter" variability="fixed" description="Flexure: steepness of the hinge-limit barrier (eq 4.24)"><Real unit="N.m" start="0.1"/></ScalarVariable>
    <!-- 39 --><ScalarVariable name="theta_max_rad" valueReference="38" causality="parameter" variability="fixed" description="Flexure: hinge hard-stop angle; a sub-step that ends past it is an error (never clamped)"><Real unit="rad" start="0.3490658503988659" min="0" max="1.5707963267948966"/></ScalarVariable>
    <!-- 40 --><ScalarVariable name="curvature_scale" valueReference="39" causality="input" variability="continuous" description="Tissue scale of the needle's curvature, held over each step (1: the parameters as given): unicycle, bicycle and kinked curve at radius / scale; flexure: the tissue torque gains c_n, c_b, c_t are multiplied by it (the settled curvature with the hinge at its stop scales with it)"><Real unit="1" start="1"/></ScalarVariable>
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
      <Unknown index="21" dependencies=""/>
      <Unknown index="22" dependencies=""/>
      <Unknown index="23" dependencies=""/>
      <Unknown index="24" dependencies=""/>
      <Unknown index="25" dependencies=""/>
      <Unknown index="26" dependencies=""/>
      <Unknown index="27" dependencies=""/>
      <Unknown index="28" dependencies=""/>
    </Outputs>
    <InitialUnknowns>
      <Unknown index="3" dependencies="14"/>
      <Unknown index="4" dependencies="15"/>
      <Unknown index="5" dependencies="16"/>
      <Unknown index="6" dependencies="10 17 18 19 20 30"/>
      <Unknown index="7" dependencies="10 17 18 19 20 30"/>
      <Unknown index="8" dependencies="10 17 18 19 20 30"/>
      <Unknown index="9" dependencies="10 17 18 19 20 30"/>
      <Unknown index="21" dependencies="14"/>
      <Unknown index="22" dependencies="15"/>
      <Unknown index="23" dependencies="16"/>
      <Unknown index="24" dependencies="17 18 19 20"/>
      <Unknown index="25" dependencies="17 18 19 20"/>
      <Unknown index="26" dependencies="17 18 19 20"/>
      <Unknown index="27" dependencies="17 18 19 20"/>
      <Unknown index="28" dependencies="10 30"/>
    </InitialUnknowns>
  </ModelStructure>
</fmiModelDescription>
