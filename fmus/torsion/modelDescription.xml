<?xml version="1.0" encoding="UTF-8"?>
<fmiModelDescription
  fmiVersion="2.0"
  modelName="torsion"
  guid="{0c6e2a5d-91f4-4d8b-8e3a-2f7b6c1d4e02}"
  description="Needle torsion from base roll to tip roll: rigid; static symmetric deadband (seed section 2.3.2); asymmetric deadband (section 2.3.3, Fig 2.17); deadband growing with insertion (Fig 3.4); stick-slip lumped-compliance truth model; helical lung-needle truth. See README.md in the FMU's source folder"
  generationTool="needle-twin (hand-written)"
  variableNamingConvention="flat"
  numberOfEventIndicators="0">
  <CoSimulation
    modelIdentifier="torsion"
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
    <Unit name="rad"><BaseUnit rad="1"/></Unit>
    <Unit name="deg"><BaseUnit rad="1" factor="0.017453292519943295"/></Unit>
    <Unit name="mm"><BaseUnit m="1" factor="0.001"/></Unit>
    <Unit name="s"><BaseUnit s="1"/></Unit>
    <Unit name="Hz"><BaseUnit s="-1"/></Unit>
    <Unit name="1"/>
    <Unit name="mN.m"><BaseUnit kg="1" m="2" s="-2" factor="0.001"/></Unit>
    <Unit name="mN.m/rad"><BaseUnit kg="1" m="2" s="-2" rad="-1" factor="0.001"/></Unit>
    <Unit name="mN.m/mm"><BaseUnit kg="1" m="1" s="-2"/></Unit>
    <Unit name="1/mm"><BaseUnit m="-1" factor="1000"/></Unit>
  </UnitDefinitions>
  <TypeDefinitions>
    <SimpleType name="TorsionModel" description="Torsion model between needle base and tip">
      <Enumeration>
        <Item name="rigid" value="0" description="Rigid: the tip roll equals the base roll"/>
        <Item name="deadband" value="1" description="Static symmetric deadband of full width deadband_deg, with memory (section 2.3.2)"/>
        <Item name="asymmetric" value="2" description="Asymmetric deadband with memory: the twist base - tip stays in [-asymmetric.left_deg, +asymmetric.right_deg] (section 2.3.3, Fig 2.17)"/>
        <Item name="growing" value="3" description="Symmetric deadband with memory whose full width grows linearly with insertion_mm from growing.start_deg to growing.full_deg at full_insertion_mm (Fig 3.4)"/>
        <Item name="stick_slip" value="4" description="Truth model: lumped tip inertia on the shaft's torsional spring with Coulomb static/kinetic friction growing with the inserted length, released by axial sliding"/>
        <Item name="helical" value="5" description="Helical lung-needle truth: the stick-slip tip with the helix's asymmetric band (break-away twists -C_l, +C_r), friction growing with the inserted length (Fig 3.4) and an anisotropic contact that keeps the windup while inserting"/>
      </Enumeration>
    </SimpleType>
  </TypeDefinitions>
  <DefaultExperiment startTime="0" stepSize="0.004"/>
  <ModelVariables>
    <!-- 1 --><ScalarVariable name="base_roll_rad" valueReference="0" causality="input" variability="continuous" description="Cumulative roll angle applied at the needle base (right handed about the distal axis)"><Real unit="rad" start="0"/></ScalarVariable>
    <!-- 2 --><ScalarVariable name="tip_roll_rad" valueReference="1" causality="output" variability="continuous" initial="calculated" description="Cumulative roll angle of the needle tip at the end of the step"><Real unit="rad"/></ScalarVariable>
    <!-- 3 --><ScalarVariable name="model" valueReference="3" causality="parameter" variability="fixed" description="Torsion model: rigid, deadband, asymmetric, growing, stick_slip (a truth model) or helical (the helical lung-needle truth)"><Enumeration declaredType="TorsionModel" start="0"/></ScalarVariable>
    <!-- 4 --><ScalarVariable name="deadband_deg" valueReference="2" causality="parameter" variability="fixed" description="deadband: full width 2C; the base turns this far on a reversal before the tip follows (section 2.3.2: 30 deg)"><Real unit="deg" start="30" min="0"/></ScalarVariable>
    <!-- 5 --><ScalarVariable name="insertion_mm" valueReference="4" causality="input" variability="continuous" description="Cumulative insertion of the needle into tissue (growing, stick_slip, helical); its change over a step is the axial sliding speed"><Real unit="mm" start="0"/></ScalarVariable>
    <!-- 6 --><ScalarVariable name="twist_rad" valueReference="5" causality="output" variability="continuous" initial="calculated" description="Twist base_roll_rad - tip_roll_rad at the end of the step"><Real unit="rad"/></ScalarVariable>
    <!-- 7 --><ScalarVariable name="asymmetric.left_deg" valueReference="6" causality="parameter" variability="fixed" description="asymmetric: C_l, the tip's lag behind a base turning negative (section 2.3.3: 217 deg)"><Real unit="deg" start="217" min="0"/></ScalarVariable>
    <!-- 8 --><ScalarVariable name="asymmetric.right_deg" valueReference="7" causality="parameter" variability="fixed" description="asymmetric: C_r, the tip's lag behind a base turning positive (section 2.3.3: 29 deg)"><Real unit="deg" start="29" min="0"/></ScalarVariable>
    <!-- 9 --><ScalarVariable name="growing.start_deg" valueReference="8" causality="parameter" variability="fixed" description="growing: full deadband width at zero insertion (Fig 3.4: 80 deg)"><Real unit="deg" start="80" min="0"/></ScalarVariable>
    <!-- 10 --><ScalarVariable name="growing.full_deg" valueReference="9" causality="parameter" variability="fixed" description="growing: full deadband width at full_insertion_mm and beyond (Fig 3.4: 150 deg)"><Real unit="deg" start="150" min="0"/></ScalarVariable>
    <!-- 11 --><ScalarVariable name="full_insertion_mm" valueReference="10" causality="parameter" variability="fixed" description="growing: the insertion at which the width reaches growing.full_deg (section 3.8.1's longest insertion, 75 mm)"><Real unit="mm" start="75" min="0"/></ScalarVariable>
    <!-- 12 --><ScalarVariable name="stick_slip.stiffness_mNm_per_rad" valueReference="11" causality="parameter" variability="fixed" description="stick_slip: shaft torsional stiffness k = G J_p / L (Nitinol G 28 GPa, 1.24/1.0 mm tube, L 1.3 m)"><Real unit="mN.m/rad" start="2.9" min="0"/></ScalarVariable>
    <!-- 13 --><ScalarVariable name="stick_slip.frequency_hz" valueReference="12" causality="parameter" variability="fixed" description="stick_slip: natural frequency sqrt(k/J) / 2 pi of the lumped tip (fixed-free tube's first torsion mode)"><Real unit="Hz" start="400" min="0"/></ScalarVariable>
    <!-- 14 --><ScalarVariable name="stick_slip.damping_ratio" valueReference="13" causality="parameter" variability="fixed" description="stick_slip: damping ratio of the shaft's torsion mode (sets the overshoot of a slip)"><Real unit="1" start="0.2" min="0"/></ScalarVariable>
    <!-- 15 --><ScalarVariable name="stick_slip.static_friction_mNm" valueReference="14" causality="parameter" variability="fixed" description="stick_slip: static friction torque at zero insertion (bronchoscope channel, lumped at the tip), tuned to Fig 3.4's 80 deg plateau"><Real unit="mN.m" start="2.1" min="0"/></ScalarVariable>
    <!-- 16 --><ScalarVariable name="stick_slip.static_friction_per_mm_mNm" valueReference="15" causality="parameter" variability="fixed" description="stick_slip: growth of the static friction torque per mm of inserted length (tissue), tuned to Fig 3.4's 150 deg plateau at 75 mm"><Real unit="mN.m/mm" start="0.0245" min="0"/></ScalarVariable>
    <!-- 17 --><ScalarVariable name="stick_slip.kinetic_ratio" valueReference="16" causality="parameter" variability="fixed" description="stick_slip: kinetic over static friction (0..1); each slip moves the tip about (1 - ratio) Ts/k"><Real unit="1" start="0.9" min="0" max="1"/></ScalarVariable>
    <!-- 18 --><ScalarVariable name="stick_slip.contact_radius_mm" valueReference="17" causality="parameter" variability="fixed" description="stick_slip: radius at which the friction acts (needle OD / 2); compares the contact's rolling speed with the axial sliding speed"><Real unit="mm" start="0.62" min="0"/></ScalarVariable>
    <!-- 19 --><ScalarVariable name="stick_slip.max_substep_s" valueReference="18" causality="parameter" variability="fixed" description="stick_slip: longest backward-Euler sub-step; each communication step is split into equal sub-steps no longer than this"><Real unit="s" start="5e-05" min="0"/></ScalarVariable>
    <!-- 20 --><ScalarVariable name="helical.left_deg" valueReference="19" causality="parameter" variability="fixed" description="helical: C_l, the break-away twist behind a base turning negative at reference_insertion_mm (section 2.3.3: 217 deg)"><Real unit="deg" start="217" min="0"/></ScalarVariable>
    <!-- 21 --><ScalarVariable name="helical.right_deg" valueReference="20" causality="parameter" variability="fixed" description="helical: C_r, the break-away twist behind a base turning positive at reference_insertion_mm (section 2.3.3: 29 deg)"><Real unit="deg" start="29" min="0"/></ScalarVariable>
    <!-- 22 --><ScalarVariable name="helical.reference_insertion_mm" valueReference="21" causality="parameter" variability="fixed" description="helical: the inserted length at which left_deg and right_deg hold (the middle of the seed&apos;s 0-70 mm steers, assumed)"><Real unit="mm" start="35" min="0"/></ScalarVariable>
    <!-- 23 --><ScalarVariable name="helical.growth_per_mm" valueReference="22" causality="parameter" variability="fixed" description="helical: relative growth of the friction and the band with the inserted length, (f + g s)/(1 + g s_ref) with f = helical.channel_factor (Fig 3.4: 80 to 150 deg over 75 mm)"><Real unit="1/mm" start="0.011666666666666667" min="0"/></ScalarVariable>
    <!-- 24 --><ScalarVariable name="helical.kinetic_ratio" valueReference="23" causality="parameter" variability="fixed" description="helical: kinetic over static friction (the stick-slip staircase)"><Real unit="1" start="0.9" min="0" max="1"/></ScalarVariable>
    <!-- 25 --><ScalarVariable name="helical.axial_coupling" valueReference="24" causality="parameter" variability="fixed" description="helical: weight of the axial sliding speed in the friction direction (1: isotropic contact as stick_slip; small: windup persists while inserting)"><Real unit="1" start="0.1" min="0"/></ScalarVariable>
    <!-- 26 --><ScalarVariable name="helical.contact_radius_mm" valueReference="25" causality="parameter" variability="fixed" description="helical: radius at which the friction acts (needle OD / 2: 0.68 mm, section 2.2.9)"><Real unit="mm" start="0.34" min="0"/></ScalarVariable>
    <!-- 27 --><ScalarVariable name="helical.frequency_hz" valueReference="26" causality="parameter" variability="fixed" description="helical: natural frequency of the lumped tip on the shaft (fixed-free tube first torsion mode)"><Real unit="Hz" start="400" min="0"/></ScalarVariable>
    <!-- 28 --><ScalarVariable name="helical.damping_ratio" valueReference="27" causality="parameter" variability="fixed" description="helical: damping ratio of the shaft torsion mode"><Real unit="1" start="0.2" min="0"/></ScalarVariable>
    <!-- 29 --><ScalarVariable name="helical.max_substep_s" valueReference="28" causality="parameter" variability="fixed" description="helical: longest backward-Euler sub-step"><Real unit="s" start="5e-05" min="0"/></ScalarVariable>
    <!-- 30 --><ScalarVariable name="helical.channel_factor" valueReference="29" causality="parameter" variability="fixed" description="helical: factor on the working channel's friction (the band at 0 mm): the capstan factor exp(mu Theta) of a bronchoscope bent by Theta along the airways (1: straight, as on the bench)"><Real unit="1" start="1" min="0"/></ScalarVariable>
    <!-- 31 --><ScalarVariable name="friction_scale" valueReference="30" causality="input" variability="continuous" description="helical: factor on the whole band (friction and offset), held over each step: the tissue's grip on the needle, another each insertion (1: the parameters as given)"><Real unit="1" start="1"/></ScalarVariable>
  </ModelVariables>
  <ModelStructure>
    <Outputs>
      <Unknown index="2" dependencies=""/>
      <Unknown index="6" dependencies=""/>
    </Outputs>
    <InitialUnknowns>
      <Unknown index="2" dependencies="1"/>
      <Unknown index="6" dependencies=""/>
    </InitialUnknowns>
  </ModelStructure>
</fmiModelDescription>
