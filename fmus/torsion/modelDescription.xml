<?xml version="1.0" encoding="UTF-8"?>
<fmiModelDescription
  fmiVersion="2.0"
  modelName="torsion"
  guid="{0c6e2a5d-91f4-4d8b-8e3a-2f7b6c1d4e02}"
  description="Needle torsion from base roll to tip roll: rigid, or the seed's static symmetric deadband (section 2.3.2, 2C = 30 deg) with memory"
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
    canGetAndSetFMUstate="false"
    canSerializeFMUstate="false"
    providesDirectionalDerivative="false"/>
  <UnitDefinitions>
    <Unit name="rad"><BaseUnit rad="1"/></Unit>
    <Unit name="deg"><BaseUnit rad="1" factor="0.017453292519943295"/></Unit>
  </UnitDefinitions>
  <TypeDefinitions>
    <SimpleType name="TorsionModel" description="Torsion model between needle base and tip">
      <Enumeration>
        <Item name="rigid" value="0" description="Rigid: the tip roll equals the base roll"/>
        <Item name="deadband" value="1" description="Static symmetric deadband of full width deadband_deg, with memory (section 2.3.2)"/>
      </Enumeration>
    </SimpleType>
  </TypeDefinitions>
  <DefaultExperiment startTime="0" stepSize="0.004"/>
  <ModelVariables>
    <!-- 1 --><ScalarVariable name="base_roll_rad" valueReference="0" causality="input" variability="continuous" description="Cumulative roll angle applied at the needle base"><Real unit="rad" start="0"/></ScalarVariable>
    <!-- 2 --><ScalarVariable name="tip_roll_rad" valueReference="1" causality="output" variability="continuous" initial="calculated" description="Cumulative roll angle of the needle tip at the end of the step"><Real unit="rad"/></ScalarVariable>
    <!-- 3 --><ScalarVariable name="model" valueReference="3" causality="parameter" variability="fixed" description="Torsion model: rigid (tip = base) or deadband (static symmetric deadband of width deadband_deg)"><Enumeration declaredType="TorsionModel" start="0"/></ScalarVariable>
    <!-- 4 --><ScalarVariable name="deadband_deg" valueReference="2" causality="parameter" variability="fixed" description="Full deadband width 2C: the base turns this far on a reversal before the tip follows"><Real unit="deg" start="30" min="0"/></ScalarVariable>
  </ModelVariables>
  <ModelStructure>
    <Outputs>
      <Unknown index="2" dependencies=""/>
    </Outputs>
    <InitialUnknowns>
      <Unknown index="2" dependencies="1"/>
    </InitialUnknowns>
  </ModelStructure>
</fmiModelDescription>
