<?xml version="1.0" encoding="UTF-8"?>
<fmiModelDescription
  fmiVersion="2.0"
  modelName="typed"
  guid="{5b1e7c3a-2d4f-4e8a-9b6c-7d0e1f2a3b4c}"
  description="Test FMU with inputs, outputs and parameters of every FMI 2.0 type; strict about its communication points (as the Reference FMUs are)"
  generationTool="needle-twin tests (hand-written)"
  variableNamingConvention="flat"
  numberOfEventIndicators="0">
  <CoSimulation
    modelIdentifier="typed"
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
    <Unit name="s"><BaseUnit s="1"/></Unit>
  </UnitDefinitions>
  <TypeDefinitions>
    <SimpleType name="Mode">
      <Enumeration>
        <Item name="off" value="1" description="off: mode_out takes default_mode"/>
        <Item name="slow" value="2"/>
        <Item name="fast" value="3"/>
      </Enumeration>
    </SimpleType>
  </TypeDefinitions>
  <LogCategories>
    <Category name="logEvents" description="everything else (not enabled by the twin)"/>
    <Category name="logStatusError" description="errors"/>
  </LogCategories>
  <ModelVariables>
    <!-- 1 --><ScalarVariable name="u" valueReference="0" causality="input" variability="continuous" description="integrated while enable"><Real start="0"/></ScalarVariable>
    <!-- 2 --><ScalarVariable name="y" valueReference="1" causality="output" variability="continuous" initial="exact" description="integral of gain * u while enable"><Real start="0"/></ScalarVariable>
    <!-- 3 --><ScalarVariable name="gain" valueReference="2" causality="parameter" variability="fixed" description="integrator gain"><Real start="2" min="0" max="10"/></ScalarVariable>
    <!-- 4 --><ScalarVariable name="fail_at_s" valueReference="3" causality="parameter" variability="fixed" description="doStep fails from this time on (negative: never)"><Real unit="s" start="-1"/></ScalarVariable>
    <!-- 5 --><ScalarVariable name="count_in" valueReference="0" causality="input" variability="discrete" description="a count to add to"><Integer start="0"/></ScalarVariable>
    <!-- 6 --><ScalarVariable name="count_out" valueReference="1" causality="output" variability="discrete" initial="calculated" description="count_in + offset_count + steps done"><Integer/></ScalarVariable>
    <!-- 7 --><ScalarVariable name="offset_count" valueReference="2" causality="parameter" variability="fixed" description="added to count_in"><Integer start="5" min="0" max="100"/></ScalarVariable>
    <!-- 8 --><ScalarVariable name="mode_in" valueReference="3" causality="input" variability="discrete" description="requested mode"><Enumeration declaredType="Mode" start="1"/></ScalarVariable>
    <!-- 9 --><ScalarVariable name="mode_out" valueReference="4" causality="output" variability="discrete" initial="calculated" description="mode_in, or default_mode when mode_in is off"><Enumeration declaredType="Mode"/></ScalarVariable>
    <!-- 10 --><ScalarVariable name="default_mode" valueReference="5" causality="parameter" variability="fixed" description="mode_out while mode_in is off"><Enumeration declaredType="Mode" start="2"/></ScalarVariable>
    <!-- 11 --><ScalarVariable name="enable" valueReference="0" causality="input" variability="discrete" description="integrate u"><Boolean start="true"/></ScalarVariable>
    <!-- 12 --><ScalarVariable name="enabled_out" valueReference="1" causality="output" variability="discrete" initial="calculated" description="enable xor invert"><Boolean/></ScalarVariable>
    <!-- 13 --><ScalarVariable name="invert" valueReference="2" causality="parameter" variability="fixed" description="invert enabled_out"><Boolean start="false"/></ScalarVariable>
    <!-- 14 --><ScalarVariable name="label_in" valueReference="0" causality="input" variability="discrete" description="a label (at most 63 bytes)"><String start="a"/></ScalarVariable>
    <!-- 15 --><ScalarVariable name="label_out" valueReference="1" causality="output" variability="discrete" initial="calculated" description="prefix + label_in + ':' + steps done"><String/></ScalarVariable>
    <!-- 16 --><ScalarVariable name="prefix" valueReference="2" causality="parameter" variability="fixed" description="put before label_in (at most 31 bytes)"><String start="tag-"/></ScalarVariable>
  </ModelVariables>
  <ModelStructure>
    <Outputs>
      <Unknown index="2"/>
      <Unknown index="6"/>
      <Unknown index="9"/>
      <Unknown index="12"/>
      <Unknown index="15"/>
    </Outputs>
    <InitialUnknowns>
      <Unknown index="6"/>
      <Unknown index="9"/>
      <Unknown index="12"/>
      <Unknown index="15"/>
    </InitialUnknowns>
  </ModelStructure>
</fmiModelDescription>
