<?xml version="1.0" encoding="UTF-8"?>
<fmiModelDescription
  fmiVersion="2.0"
  modelName="lung"
  guid="{3980afbc-0599-4a3a-9cab-aa98036cbedd}"
  description="Volume-controlled ventilator on a single-compartment lung (compliance, resistance), with end-inspiratory breath holds that leak after leak_onset_s (seed section 2.3.5) and a deterministic per-breath tidal-volume variation. See README.md in the FMU's source folder"
  generationTool="needle-twin (hand-written)"
  variableNamingConvention="flat"
  numberOfEventIndicators="0">
  <CoSimulation
    modelIdentifier="lung"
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
    <Unit name="mL"><BaseUnit m="3" factor="1e-06"/></Unit>
    <Unit name="cmH2O"><BaseUnit kg="1" m="-1" s="-2" factor="98.0665"/></Unit>
    <Unit name="s"><BaseUnit s="1"/></Unit>
    <Unit name="1/min"><BaseUnit s="-1" factor="0.016666666666666666"/></Unit>
    <Unit name="mL/cmH2O"><BaseUnit kg="-1" m="4" s="2" factor="1.0197162129779282e-08"/></Unit>
    <Unit name="cmH2O.s/L"><BaseUnit kg="1" m="-4" s="-1" factor="98066.5"/></Unit>
    <Unit name="1"/>
  </UnitDefinitions>
  <DefaultExperiment startTime="0" stepSize="0.004"/>
  <!-- truth firewall (twin.truth): the ventilator's own readings: its manometer, its phase and hold timer; volume_ml is the lung's true volume -->
  <VendorAnnotations>
    <Tool name="twin"><Firewall role="model" measured="pressure_cmH2O phase hold_time_s"/></Tool>
  </VendorAnnotations>
  <ModelVariables>
    <!-- 1 --><ScalarVariable name="breath_hold" valueReference="0" causality="input" variability="continuous" description="Breath-hold request, 0 or 1 (values >= 0.5 request): the next end of inspiration (the current one during inspiration) becomes a hold that lasts while the request stays; releasing it starts an expiration at once"><Real unit="1" start="0"/></ScalarVariable>
    <!-- 2 --><ScalarVariable name="volume_ml" valueReference="1" causality="output" variability="continuous" initial="calculated" description="Lung volume above the end-expiratory volume at PEEP (FRC at the set PEEP)"><Real unit="mL"/></ScalarVariable>
    <!-- 3 --><ScalarVariable name="pressure_cmH2O" valueReference="2" causality="output" variability="continuous" initial="calculated" description="Airway opening pressure at the ventilator: PEEP + V/C + R Q in inspiration, PEEP + V/C in a hold, PEEP in expiration"><Real unit="cmH2O"/></ScalarVariable>
    <!-- 4 --><ScalarVariable name="phase" valueReference="3" causality="output" variability="continuous" initial="calculated" description="Ventilator phase: 0 expiration, 1 inspiration, 2 breath hold"><Real unit="1"/></ScalarVariable>
    <!-- 5 --><ScalarVariable name="hold_time_s" valueReference="4" causality="output" variability="continuous" initial="calculated" description="Time since the current breath hold began (0 outside a hold)"><Real unit="s"/></ScalarVariable>
    <!-- 6 --><ScalarVariable name="tidal_volume_ml" valueReference="5" causality="parameter" variability="fixed" description="Mean delivered tidal volume (seed section 2.3.5: 750 mL inspiratory volume, 100 kg pig)"><Real unit="mL" start="750" min="0"/></ScalarVariable>
    <!-- 7 --><ScalarVariable name="rate_bpm" valueReference="6" causality="parameter" variability="fixed" description="Respiratory rate, breaths per minute (assumed: 15; the seed gives none)"><Real unit="1/min" start="15" min="0"/></ScalarVariable>
    <!-- 8 --><ScalarVariable name="peep_cmH2O" valueReference="7" causality="parameter" variability="fixed" description="Positive end-expiratory pressure; one of 0, 5, 10 (the settings the seed swept, section 2.3.5; 10 was chosen)"><Real unit="cmH2O" start="10" min="0" max="10"/></ScalarVariable>
    <!-- 9 --><ScalarVariable name="ie_ratio" valueReference="8" causality="parameter" variability="fixed" description="I:E ratio as inspiratory over expiratory time (0.5 is 1:2); inspiratory fraction ie/(1+ie)"><Real unit="1" start="0.5" min="0"/></ScalarVariable>
    <!-- 10 --><ScalarVariable name="compliance_ml_per_cmH2O" valueReference="9" causality="parameter" variability="fixed" description="Static compliance of the respiratory system (assumed 45: with the defaults the peak pressure is about 30 cmH2O at 750 mL, seed section 2.3.5)"><Real unit="mL/cmH2O" start="45" min="0"/></ScalarVariable>
    <!-- 11 --><ScalarVariable name="resistance_cmH2O_s_per_L" valueReference="10" causality="parameter" variability="fixed" description="Airway resistance (assumed 5); passive expiration has time constant R C"><Real unit="cmH2O.s/L" start="5" min="0"/></ScalarVariable>
    <!-- 12 --><ScalarVariable name="leak_onset_s" valueReference="11" causality="parameter" variability="fixed" description="Hold time after which the circuit leak lets the held volume decay (seed section 2.3.5: usually about 10 s)"><Real unit="s" start="10" min="0"/></ScalarVariable>
    <!-- 13 --><ScalarVariable name="leak_time_constant_s" valueReference="12" causality="parameter" variability="fixed" description="Time constant of the exponential decay of the held volume after the leak onset (assumed 30 s)"><Real unit="s" start="30" min="0"/></ScalarVariable>
    <!-- 14 --><ScalarVariable name="breath_volume_std_ml" valueReference="13" causality="parameter" variability="fixed" description="Standard deviation of the per-breath delivered volume (Gaussian truncated at 3 std; assumed 10 mL, 1.3 % of 750); at most tidal_volume_ml / 4"><Real unit="mL" start="10" min="0"/></ScalarVariable>
    <!-- 15 --><ScalarVariable name="seed" valueReference="0" causality="parameter" variability="fixed" description="Seed of the per-breath volume variation: same seed, same breath volumes"><Integer start="0"/></ScalarVariable>
  </ModelVariables>
  <ModelStructure>
    <Outputs>
      <Unknown index="2" dependencies=""/>
      <Unknown index="3" dependencies=""/>
      <Unknown index="4" dependencies=""/>
      <Unknown index="5" dependencies=""/>
    </Outputs>
    <InitialUnknowns>
      <Unknown index="2" dependencies=""/>
      <Unknown index="3" dependencies=""/>
      <Unknown index="4" dependencies=""/>
      <Unknown index="5" dependencies=""/>
    </InitialUnknowns>
  </ModelStructure>
</fmiModelDescription>
