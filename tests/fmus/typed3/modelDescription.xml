<?xml version="1.0" encoding="UTF-8"?>
<fmiModelDescription
  fmiVersion="3.0"
  modelName="typed3"
  instantiationToken="{8c2d4e6f-1a3b-4c5d-8e9f-0a1b2c3d4e5f}"
  description="Test FMU (FMI 3.0 co-simulation): sized integers, Float32, arrays, Boolean, String, Enumeration; strict about its communication points"
  generationTool="needle-twin tests (hand-written)"
  variableNamingConvention="flat">
  <CoSimulation
    modelIdentifier="typed3"
    canHandleVariableCommunicationStepSize="true"
    canGetAndSetFMUState="true"
    canSerializeFMUState="true"
    hasEventMode="false"/>
  <TypeDefinitions>
    <EnumerationType name="Mode">
      <Item name="off" value="1"/>
      <Item name="slow" value="2"/>
      <Item name="fast" value="3"/>
    </EnumerationType>
  </TypeDefinitions>
  <LogCategories>
    <Category name="logEvents" description="everything else (not enabled by the twin)"/>
    <Category name="logStatusError" description="errors"/>
  </LogCategories>
  <ModelVariables>
    <Float64 name="time" valueReference="0" causality="independent" variability="continuous" description="simulation time"/>
    <Float64 name="u" valueReference="1" causality="input" start="0" description="integrated while enable"/>
    <Float64 name="w" valueReference="2" causality="input" start="1 2" description="weighted into the integrand"><Dimension start="2"/></Float64>
    <Float64 name="y" valueReference="3" causality="output" description="integral of gain * (u + w . weights) while enable"/>
    <Float64 name="pos" valueReference="4" causality="output" description="y, 2 y, 3 y"><Dimension start="3"/></Float64>
    <Float32 name="gain" valueReference="5" causality="parameter" variability="fixed" start="1.5" min="0" max="8" description="integrator gain"/>
    <Int16 name="count_in" valueReference="6" causality="input" variability="discrete" start="0" description="a count to add to"/>
    <Int32 name="count_out" valueReference="7" causality="output" variability="discrete" description="count_in + offset + steps"/>
    <UInt64 name="ticks" valueReference="8" causality="output" variability="discrete" description="1000 per step"/>
    <Int32 name="offset" valueReference="9" causality="parameter" variability="fixed" start="3" min="-100" max="100" description="added to count_in"/>
    <Boolean name="enable" valueReference="10" causality="input" variability="discrete" start="true" description="integrate"/>
    <Boolean name="enabled_out" valueReference="11" causality="output" variability="discrete" description="enable"/>
    <String name="label_in" valueReference="12" causality="input" variability="discrete" description="a label (at most 63 bytes)"><Start value="b"/></String>
    <String name="label_out" valueReference="13" causality="output" variability="discrete" description="label_in + '#' + steps"/>
    <Enumeration name="mode_in" valueReference="14" declaredType="Mode" causality="input" variability="discrete" start="1" description="requested mode"/>
    <Enumeration name="mode_out" valueReference="15" declaredType="Mode" causality="output" variability="discrete" description="mode_in, fast when off"/>
    <Float64 name="weights" valueReference="16" causality="parameter" variability="fixed" start="0.5 0.25" description="weights of w"><Dimension start="2"/></Float64>
    <Int64 name="big" valueReference="17" causality="output" variability="discrete" description="2^40 + steps"/>
  </ModelVariables>
  <ModelStructure>
    <Output valueReference="3"/>
    <Output valueReference="4"/>
    <Output valueReference="7"/>
    <Output valueReference="8"/>
    <Output valueReference="11"/>
    <Output valueReference="13"/>
    <Output valueReference="15"/>
    <Output valueReference="17"/>
    <InitialUnknown valueReference="3"/>
    <InitialUnknown valueReference="4"/>
    <InitialUnknown valueReference="7"/>
    <InitialUnknown valueReference="8"/>
    <InitialUnknown valueReference="11"/>
    <InitialUnknown valueReference="13"/>
    <InitialUnknown valueReference="15"/>
    <InitialUnknown valueReference="17"/>
  </ModelStructure>
</fmiModelDescription>
