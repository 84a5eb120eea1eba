<?xml version="1.0" encoding="UTF-8"?>
<!-- The value references mirror the layout in sources/fmu_transmission.c (VR_* there). -->
<fmiModelDescription
  fmiVersion="2.0"
  modelName="transmission"
  guid="{7d1f4a9e-3c2b-4e6f-9a8d-5b0c1e2f3a47}"
  description="Robot transmission of seed section 2.2.1: 7 brushless motors on four carriages (lead screws, square shafts and spur gears), quadrature encoders, 1 kHz PID per motor, homing, software and hardware limits, hold on host-link loss"
  generationTool="needle-twin (hand-written)"
  variableNamingConvention="flat"
  numberOfEventIndicators="0">
  <CoSimulation
    modelIdentifier="transmission"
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
    <Unit name="s"><BaseUnit s="1"/></Unit>
    <Unit name="Hz"><BaseUnit s="-1"/></Unit>
    <Unit name="A"><BaseUnit A="1"/></Unit>
    <Unit name="kg"><BaseUnit kg="1"/></Unit>
    <Unit name="kg.m2"><BaseUnit kg="1" m="2"/></Unit>
    <Unit name="N.m"><BaseUnit kg="1" m="2" s="-2"/></Unit>
    <Unit name="N.m/A"><BaseUnit kg="1" m="2" s="-2" A="-1"/></Unit>
    <Unit name="N.m.s/rad"><BaseUnit kg="1" m="2" s="-1" rad="-1"/></Unit>
    <Unit name="mm/s"><BaseUnit m="1" s="-1" factor="0.001"/></Unit>
    <Unit name="rad/s"><BaseUnit rad="1" s="-1"/></Unit>
    <Unit name="mm/rev"><BaseUnit m="1" rad="-1" factor="0.00015915494309189535"/></Unit>
    <Unit name="count/rev"><BaseUnit rad="-1" factor="0.15915494309189535"/></Unit>
    <Unit name="A/rad"><BaseUnit A="1" rad="-1"/></Unit>
    <Unit name="A/(rad.s)"><BaseUnit A="1" rad="-1" s="-1"/></Unit>
    <Unit name="A.s/rad"><BaseUnit A="1" rad="-1" s="1"/></Unit>
    <Unit name="1"><BaseUnit/></Unit>
  </UnitDefinitions>
  <DefaultExperiment startTime="0" stepSize="0.004"/>
  <!-- truth firewall (twin.truth): the robot's own readings: encoders, currents, limits, homing; the load-side positions are the true mechanics -->
  <VendorAnnotations>
    <Tool name="twin"><Firewall role="model" measured="encoder motor_current soft_limit limit_switch axis_homed homed holding"/></Tool>
  </VendorAnnotations>
  <ModelVariables>
    <!-- 1 --><ScalarVariable name="sheath_insertion_setpoint_mm" valueReference="0" causality="input" variability="continuous" description="Position setpoint from the host (250 Hz), cumulative, relative to home: carriage 1 (sheath) translation; ignored until homed, clamped to the software limits"><Real unit="mm" start="0.0"/></ScalarVariable>
    <!-- 2 --><ScalarVariable name="aiming_insertion_setpoint_mm" valueReference="1" causality="input" variability="continuous" description="Position setpoint from the host (250 Hz), cumulative, relative to home: carriage 2 (aiming device) translation; ignored until homed, clamped to the software limits"><Real unit="mm" start="0.0"/></ScalarVariable>
    <!-- 3 --><ScalarVariable name="aiming_roll_setpoint_rad" valueReference="2" causality="input" variability="continuous" description="Position setpoint from the host (250 Hz), cumulative, relative to home: carriage 2 (aiming device) rotation: bending-plane angle; ignored until homed, clamped to the software limits"><Real unit="rad" start="0.0"/></ScalarVariable>
    <!-- 4 --><ScalarVariable name="tendon_insertion_setpoint_mm" valueReference="3" causality="input" variability="continuous" description="Position setpoint from the host (250 Hz), cumulative, relative to home: carriage 3 (aiming-device tendon pull-wire) translation; pull = aiming - tendon; ignored until homed, clamped to the software limits"><Real unit="mm" start="0.0"/></ScalarVariable>
    <!-- 5 --><ScalarVariable name="tendon_roll_setpoint_rad" valueReference="4" causality="input" variability="continuous" description="Position setpoint from the host (250 Hz), cumulative, relative to home: carriage 3 (tendon) rotation, co-rotates with the aiming device; ignored until homed, clamped to the software limits"><Real unit="rad" start="0.0"/></ScalarVariable>
    <!-- 6 --><ScalarVariable name="needle_insertion_setpoint_mm" valueReference="5" causality="input" variability="continuous" description="Position setpoint from the host (250 Hz), cumulative, relative to home: carriage 4 (steerable needle or piercing stylet) translation; ignored until homed, clamped to the software limits"><Real unit="mm" start="0.0"/></ScalarVariable>
    <!-- 7 --><ScalarVariable name="needle_roll_setpoint_rad" valueReference="6" causality="input" variability="continuous" description="Position setpoint from the host (250 Hz), cumulative, relative to home: carriage 4 (steerable needle or piercing stylet) rotation; ignored until homed, clamped to the software limits"><Real unit="rad" start="0.0"/></ScalarVariable>
    <!-- 8 --><ScalarVariable name="host_heartbeat" valueReference="7" causality="input" variability="continuous" description="Counter the host increments with every setpoint message (every 4 ms); unchanged for longer than link_timeout_s = link lost: hold"><Real start="0.0"/></ScalarVariable>
    <!-- 9 --><ScalarVariable name="sheath_insertion_mm" valueReference="10" causality="output" variability="continuous" initial="calculated" description="Actual load-side position relative to home (true mechanics, not the encoder): carriage 1 (sheath) translation"><Real unit="mm"/></ScalarVariable>
    <!-- 10 --><ScalarVariable name="aiming_insertion_mm" valueReference="11" causality="output" variability="continuous" initial="calculated" description="Actual load-side position relative to home (true mechanics, not the encoder): carriage 2 (aiming device) translation"><Real unit="mm"/></ScalarVariable>
    <!-- 11 --><ScalarVariable name="aiming_roll_rad" valueReference="12" causality="output" variability="continuous" initial="calculated" description="Actual load-side position relative to home (true mechanics, not the encoder): carriage 2 (aiming device) rotation: bending-plane angle"><Real unit="rad"/></ScalarVariable>
    <!-- 12 --><ScalarVariable name="tendon_insertion_mm" valueReference="13" causality="output" variability="continuous" initial="calculated" description="Actual load-side position relative to home (true mechanics, not the encoder): carriage 3 (aiming-device tendon pull-wire) translation; pull = aiming - tendon"><Real unit="mm"/></ScalarVariable>
    <!-- 13 --><ScalarVariable name="tendon_roll_rad" valueReference="14" causality="output" variability="continuous" initial="calculated" description="Actual load-side position relative to home (true mechanics, not the encoder): carriage 3 (tendon) rotation, co-rotates with the aiming device"><Real unit="rad"/></ScalarVariable>
    <!-- 14 --><ScalarVariable name="needle_insertion_mm" valueReference="15" causality="output" variability="continuous" initial="calculated" description="Actual load-side position relative to home (true mechanics, not the encoder): carriage 4 (steerable needle or piercing stylet) translation"><Real unit="mm"/></ScalarVariable>
    <!-- 15 --><ScalarVariable name="needle_roll_rad" valueReference="16" causality="output" variability="continuous" initial="calculated" description="Actual load-side position relative to home (true mechanics, not the encoder): carriage 4 (steerable needle or piercing stylet) rotation"><Real unit="rad"/></ScalarVariable>
    <!-- 16 --><ScalarVariable name="encoder.sheath_insertion" valueReference="20" causality="output" variability="continuous" initial="calculated" description="Encoder-measured load-side position (quantized; relative to the latched home, to power-up before homing): carriage 1 (sheath) translation"><Real unit="mm"/></ScalarVariable>
    <!-- 17 --><ScalarVariable name="encoder.aiming_insertion" valueReference="21" causality="output" variability="continuous" initial="calculated" description="Encoder-measured load-side position (quantized; relative to the latched home, to power-up before homing): carriage 2 (aiming device) translation"><Real unit="mm"/></ScalarVariable>
    <!-- 18 --><ScalarVariable name="encoder.aiming_roll" valueReference="22" causality="output" variability="continuous" initial="calculated" description="Encoder-measured load-side position (quantized; relative to the latched home, to power-up before homing): carriage 2 (aiming device) rotation: bending-plane angle"><Real unit="rad"/></ScalarVariable>
    <!-- 19 --><ScalarVariable name="encoder.tendon_insertion" valueReference="23" causality="output" variability="continuous" initial="calculated" description="Encoder-measured load-side position (quantized; relative to the latched home, to power-up before homing): carriage 3 (aiming-device tendon pull-wire) translation; pull = aiming - tendon"><Real unit="mm"/></ScalarVariable>
    <!-- 20 --><ScalarVariable name="encoder.tendon_roll" valueReference="24" causality="output" variability="continuous" initial="calculated" description="Encoder-measured load-side position (quantized; relative to the latched home, to power-up before homing): carriage 3 (tendon) rotation, co-rotates with the aiming device"><Real unit="rad"/></ScalarVariable>
    <!-- 21 --><ScalarVariable name="encoder.needle_insertion" valueReference="25" causality="output" variability="continuous" initial="calculated" description="Encoder-measured load-side position (quantized; relative to the latched home, to power-up before homing): carriage 4 (steerable needle or piercing stylet) translation"><Real unit="mm"/></ScalarVariable>
    <!-- 22 --><ScalarVariable name="encoder.needle_roll" valueReference="26" causality="output" variability="continuous" initial="calculated" description="Encoder-measured load-side position (quantized; relative to the latched home, to power-up before homing): carriage 4 (steerable needle or piercing stylet) rotation"><Real unit="rad"/></ScalarVariable>
    <!-- 23 --><ScalarVariable name="motor_current.sheath_insertion" valueReference="30" causality="output" variability="continuous" initial="calculated" description="Motor current at the end of the step (after saturation and limit-switch cut): carriage 1 (sheath) translation"><Real unit="A"/></ScalarVariable>
    <!-- 24 --><ScalarVariable name="motor_current.aiming_insertion" valueReference="31" causality="output" variability="continuous" initial="calculated" description="Motor current at the end of the step (after saturation and limit-switch cut): carriage 2 (aiming device) translation"><Real unit="A"/></ScalarVariable>
    <!-- 25 --><ScalarVariable name="motor_current.aiming_roll" valueReference="32" causality="output" variability="continuous" initial="calculated" description="Motor current at the end of the step (after saturation and limit-switch cut): carriage 2 (aiming device) rotation: bending-plane angle"><Real unit="A"/></ScalarVariable>
    <!-- 26 --><ScalarVariable name="motor_current.tendon_insertion" valueReference="33" causality="output" variability="continuous" initial="calculated" description="Motor current at the end of the step (after saturation and limit-switch cut): carriage 3 (aiming-device tendon pull-wire) translation; pull = aiming - tendon"><Real unit="A"/></ScalarVariable>
    <!-- 27 --><ScalarVariable name="motor_current.tendon_roll" valueReference="34" causality="output" variability="continuous" initial="calculated" description="Motor current at the end of the step (after saturation and limit-switch cut): carriage 3 (tendon) rotation, co-rotates with the aiming device"><Real unit="A"/></ScalarVariable>
    <!-- 28 --><ScalarVariable name="motor_current.needle_insertion" valueReference="35" causality="output" variability="continuous" initial="calculated" description="Motor current at the end of the step (after saturation and limit-switch cut): carriage 4 (steerable needle or piercing stylet) translation"><Real unit="A"/></ScalarVariable>
    <!-- 29 --><ScalarVariable name="motor_current.needle_roll" valueReference="36" causality="output" variability="continuous" initial="calculated" description="Motor current at the end of the step (after saturation and limit-switch cut): carriage 4 (steerable needle or piercing stylet) rotation"><Real unit="A"/></ScalarVariable>
    <!-- 30 --><ScalarVariable name="soft_limit.sheath_insertion" valueReference="40" causality="output" variability="continuous" initial="calculated" description="1 when the last PID tick clamped the setpoint to a software limit, else 0: carriage 1 (sheath) translation"><Real /></ScalarVariable>
    <!-- 31 --><ScalarVariable name="soft_limit.aiming_insertion" valueReference="41" causality="output" variability="continuous" initial="calculated" description="1 when the last PID tick clamped the setpoint to a software limit, else 0: carriage 2 (aiming device) translation"><Real /></ScalarVariable>
    <!-- 32 --><ScalarVariable name="soft_limit.aiming_roll" valueReference="42" causality="output" variability="continuous" initial="calculated" description="1 when the last PID tick clamped the setpoint to a software limit, else 0: carriage 2 (aiming device) rotation: bending-plane angle"><Real /></ScalarVariable>
    <!-- 33 --><ScalarVariable name="soft_limit.tendon_insertion" valueReference="43" causality="output" variability="continuous" initial="calculated" description="1 when the last PID tick clamped the setpoint to a software limit, else 0: carriage 3 (aiming-device tendon pull-wire) translation; pull = aiming - tendon"><Real /></ScalarVariable>
    <!-- 34 --><ScalarVariable name="soft_limit.tendon_roll" valueReference="44" causality="output" variability="continuous" initial="calculated" description="1 when the last PID tick clamped the setpoint to a software limit, else 0: carriage 3 (tendon) rotation, co-rotates with the aiming device"><Real /></ScalarVariable>
    <!-- 35 --><ScalarVariable name="soft_limit.needle_insertion" valueReference="45" causality="output" variability="continuous" initial="calculated" description="1 when the last PID tick clamped the setpoint to a software limit, else 0: carriage 4 (steerable needle or piercing stylet) translation"><Real /></ScalarVariable>
    <!-- 36 --><ScalarVariable name="soft_limit.needle_roll" valueReference="46" causality="output" variability="continuous" initial="calculated" description="1 when the last PID tick clamped the setpoint to a software limit, else 0: carriage 4 (steerable needle or piercing stylet) rotation"><Real /></ScalarVariable>
    <!-- 37 --><ScalarVariable name="limit_switch.sheath_insertion" valueReference="50" causality="output" variability="continuous" initial="calculated" description="1 while the carriage is at or beyond an end-of-travel switch (motor current into that end is cut), else 0: carriage 1 (sheath) translation"><Real /></ScalarVariable>
    <!-- 38 --><ScalarVariable name="limit_switch.aiming_insertion" valueReference="51" causality="output" variability="continuous" initial="calculated" description="1 while the carriage is at or beyond an end-of-travel switch (motor current into that end is cut), else 0: carriage 2 (aiming device) translation"><Real /></ScalarVariable>
    <!-- 39 --><ScalarVariable name="limit_switch.tendon_insertion" valueReference="53" causality="output" variability="continuous" initial="calculated" description="1 while the carriage is at or beyond an end-of-travel switch (motor current into that end is cut), else 0: carriage 3 (aiming-device tendon pull-wire) translation; pull = aiming - tendon"><Real /></ScalarVariable>
    <!-- 40 --><ScalarVariable name="limit_switch.needle_insertion" valueReference="55" causality="output" variability="continuous" initial="calculated" description="1 while the carriage is at or beyond an end-of-travel switch (motor current into that end is cut), else 0: carriage 4 (steerable needle or piercing stylet) translation"><Real /></ScalarVariable>
    <!-- 41 --><ScalarVariable name="axis_homed.sheath_insertion" valueReference="60" causality="output" variability="continuous" initial="calculated" description="1 once this axis has latched its home and settled, else 0: carriage 1 (sheath) translation"><Real /></ScalarVariable>
    <!-- 42 --><ScalarVariable name="axis_homed.aiming_insertion" valueReference="61" causality="output" variability="continuous" initial="calculated" description="1 once this axis has latched its home and settled, else 0: carriage 2 (aiming device) translation"><Real /></ScalarVariable>
    <!-- 43 --><ScalarVariable name="axis_homed.aiming_roll" valueReference="62" causality="output" variability="continuous" initial="calculated" description="1 once this axis has latched its home and settled, else 0: carriage 2 (aiming device) rotation: bending-plane angle"><Real /></ScalarVariable>
    <!-- 44 --><ScalarVariable name="axis_homed.tendon_insertion" valueReference="63" causality="output" variability="continuous" initial="calculated" description="1 once this axis has latched its home and settled, else 0: carriage 3 (aiming-device tendon pull-wire) translation; pull = aiming - tendon"><Real /></ScalarVariable>
    <!-- 45 --><ScalarVariable name="axis_homed.tendon_roll" valueReference="64" causality="output" variability="continuous" initial="calculated" description="1 once this axis has latched its home and settled, else 0: carriage 3 (tendon) rotation, co-rotates with the aiming device"><Real /></ScalarVariable>
    <!-- 46 --><ScalarVariable name="axis_homed.needle_insertion" valueReference="65" causality="output" variability="continuous" initial="calculated" description="1 once this axis has latched its home and settled, else 0: carriage 4 (steerable needle or piercing stylet) translation"><Real /></ScalarVariable>
    <!-- 47 --><ScalarVariable name="axis_homed.needle_roll" valueReference="66" causality="output" variability="continuous" initial="calculated" description="1 once this axis has latched its home and settled, else 0: carriage 4 (steerable needle or piercing stylet) rotation"><Real /></ScalarVariable>
    <!-- 48 --><ScalarVariable name="homed" valueReference="70" causality="output" variability="continuous" initial="calculated" description="1 when every axis is homed (setpoints are followed from then on), else 0"><Real /></ScalarVariable>
    <!-- 49 --><ScalarVariable name="holding" valueReference="71" causality="output" variability="continuous" initial="calculated" description="1 while the host link is lost (host_heartbeat unchanged for longer than link_timeout_s): every axis holds its last setpoint"><Real /></ScalarVariable>
    <!-- 50 --><ScalarVariable name="motor_torque_constant_nm_per_a" valueReference="100" causality="parameter" variability="fixed" description="Torque constant of each brushless motor (Maxon EC-max 22 class; datasheet-like, not in the seed)"><Real unit="N.m/A" start="0.0136" min="1e-09"/></ScalarVariable>
    <!-- 51 --><ScalarVariable name="motor_inertia_kg_m2" valueReference="101" causality="parameter" variability="fixed" description="Rotor plus gearhead-input inertia at the motor shaft (4.2 + 0.3 g cm^2; datasheet-like, not in the seed)"><Real unit="kg.m2" start="4.5e-07" min="1e-12"/></ScalarVariable>
    <!-- 52 --><ScalarVariable name="motor_viscous_friction_nm_s_per_rad" valueReference="102" causality="parameter" variability="fixed" description="Viscous friction at the motor shaft (motor, gearhead, lead screw or square shaft; datasheet-like, not in the seed)"><Real unit="N.m.s/rad" start="2e-07" min="0.0"/></ScalarVariable>
    <!-- 53 --><ScalarVariable name="coulomb_friction_nm" valueReference="103" causality="parameter" variability="fixed" description="Coulomb (dry) friction at the motor shaft: motor no-load torque plus lead-screw/guide or square-shaft friction, reflected (datasheet-like, not in the seed); 0 makes the axis linear"><Real unit="N.m" start="0.0003" min="0.0"/></ScalarVariable>
    <!-- 54 --><ScalarVariable name="current_limit_a" valueReference="104" causality="parameter" variability="fixed" description="Current limit of the amplifier (the PID's current command saturates here; datasheet-like, not in the seed)"><Real unit="A" start="1.0" min="1e-09"/></ScalarVariable>
    <!-- 55 --><ScalarVariable name="gear_ratio" valueReference="105" causality="parameter" variability="fixed" description="Planetary gearhead reduction, motor turns per output turn (Maxon GP 16/22 class 19:1; seed: planetary gear sets, ratio datasheet-like, not in the seed)"><Real unit="1" start="19.0" min="1e-09"/></ScalarVariable>
    <!-- 56 --><ScalarVariable name="encoder_counts_per_rev" valueReference="106" causality="parameter" variability="fixed" description="Quadrature encoder counts per motor turn (512 CPT x 4; seed: quadrature encoders, resolution datasheet-like, not in the seed)"><Real unit="count/rev" start="2048.0" min="1.0"/></ScalarVariable>
    <!-- 57 --><ScalarVariable name="lead_mm_per_rev" valueReference="107" causality="parameter" variability="fixed" description="Lead-screw lead, carriage travel per screw turn (seed: lead screws, lead datasheet-like, not in the seed)"><Real unit="mm/rev" start="2.0" min="1e-09"/></ScalarVariable>
    <!-- 58 --><ScalarVariable name="spur_gear_ratio" valueReference="108" causality="parameter" variability="fixed" description="Square-shaft turns per tool turn through the carriage's brass spur gears (seed: square shafts and brass gearing, ratio datasheet-like, not in the seed)"><Real unit="1" start="2.0" min="1e-09"/></ScalarVariable>
    <!-- 59 --><ScalarVariable name="carriage_mass_kg" valueReference="109" causality="parameter" variability="fixed" description="Moving mass of one carriage with its tool, reflected through lead screw and gearhead (datasheet-like, not in the seed)"><Real unit="kg" start="0.2" min="0.0"/></ScalarVariable>
    <!-- 60 --><ScalarVariable name="tool_inertia_kg_m2" valueReference="110" causality="parameter" variability="fixed" description="Rotating inertia at the tool (gear hub, collet, tool, square shaft), reflected through spur gears and gearhead (datasheet-like, not in the seed)"><Real unit="kg.m2" start="2e-06" min="0.0"/></ScalarVariable>
    <!-- 61 --><ScalarVariable name="pid_kp_a_per_rad" valueReference="111" causality="parameter" variability="fixed" description="Proportional gain on the motor-shaft position error (design: triple closed-loop pole at 80 rad/s for the default inertia; not in the seed)"><Real unit="A/rad" start="0.64" min="0.0"/></ScalarVariable>
    <!-- 62 --><ScalarVariable name="pid_ki_a_per_rad_s" valueReference="112" causality="parameter" variability="fixed" description="Integral gain, backward-Euler integrator with conditional-integration anti-windup (design value, not in the seed)"><Real unit="A/(rad.s)" start="17.0" min="0.0"/></ScalarVariable>
    <!-- 63 --><ScalarVariable name="pid_kd_a_s_per_rad" valueReference="113" causality="parameter" variability="fixed" description="Derivative gain, backward difference on the measured motor position, not on the error (design value, not in the seed)"><Real unit="A.s/rad" start="0.008" min="0.0"/></ScalarVariable>
    <!-- 64 --><ScalarVariable name="pid_rate_hz" valueReference="114" causality="parameter" variability="fixed" description="Rate of the PID position loop on each motor (seed section 2.2.1: Teensy PID at 1 kHz)"><Real unit="Hz" start="1000.0" min="1.0"/></ScalarVariable>
    <!-- 65 --><ScalarVariable name="substeps_per_pid" valueReference="115" causality="parameter" variability="fixed" description="Sub-steps of the motor mechanics per PID period (integer; 10 gives 10 kHz; events such as switches resolve to one sub-step)"><Real unit="1" start="10.0" min="1.0"/></ScalarVariable>
    <!-- 66 --><ScalarVariable name="homing_speed_mm_per_s" valueReference="116" causality="parameter" variability="fixed" description="Retraction speed of a carriage while it seeks its photointerruptor (datasheet-like, not in the seed)"><Real unit="mm/s" start="10.0" min="1e-09"/></ScalarVariable>
    <!-- 67 --><ScalarVariable name="homing_speed_rad_per_s" valueReference="117" causality="parameter" variability="fixed" description="Unidirectional advance speed of a tool rotation while it seeks its reflective mark (datasheet-like, not in the seed)"><Real unit="rad/s" start="6.283185307179586" min="1e-09"/></ScalarVariable>
    <!-- 68 --><ScalarVariable name="homing_settle_s" valueReference="118" causality="parameter" variability="fixed" description="Hold at a latched home before the axis counts as homed (lets the overshoot after the latch settle)"><Real unit="s" start="0.2" min="0.0"/></ScalarVariable>
    <!-- 69 --><ScalarVariable name="link_timeout_s" valueReference="119" causality="parameter" variability="fixed" description="The host link counts as lost when host_heartbeat has not changed for longer than this; 0 disables the check"><Real unit="s" start="0.1" min="0.0"/></ScalarVariable>
    <!-- 70 --><ScalarVariable name="pid_integrator_limit_a" valueReference="120" causality="parameter" variability="fixed" description="Clamp of the PID integrator term (backstop; windup is stopped by conditional integration). Above current_limit_a because the derivative acts on the measurement: at constant speed the integrator carries kd * motor speed (10 A covers 1250 rad/s at the motor, 21 mm/s)"><Real unit="A" start="10.0" min="1e-09"/></ScalarVariable>
    <!-- 71 --><ScalarVariable name="max_speed_mm_per_s" valueReference="121" causality="parameter" variability="fixed" description="Slew limit of the PID reference on translation axes after homing: a setpoint jump becomes a ramp at this speed (firmware safety limit; not in the seed; set large to disable)"><Real unit="mm/s" start="20.0" min="1e-09"/></ScalarVariable>
    <!-- 72 --><ScalarVariable name="max_speed_rad_per_s" valueReference="122" causality="parameter" variability="fixed" description="Slew limit of the PID reference on rotation axes after homing, 3 rev/s (firmware safety limit; not in the seed; set large to disable)"><Real unit="rad/s" start="18.84955592153876" min="1e-09"/></ScalarVariable>
    <!-- 73 --><ScalarVariable name="start_offset_sheath_insertion" valueReference="200" causality="parameter" variability="fixed" description="Power-up distance of the carriage in front of its home photointerruptor (homing retracts this far; datasheet-like, not in the seed, scenario choice)"><Real unit="mm" start="3.0" min="0.0"/></ScalarVariable>
    <!-- 74 --><ScalarVariable name="soft_min_sheath_insertion" valueReference="201" causality="parameter" variability="fixed" description="Software lower limit of the setpoint (seed: the photointerruptor at home doubles as a software limit)"><Real unit="mm" start="0.0"/></ScalarVariable>
    <!-- 75 --><ScalarVariable name="soft_max_sheath_insertion" valueReference="202" causality="parameter" variability="fixed" description="Software upper limit of the setpoint (datasheet-like, not in the seed)"><Real unit="mm" start="120.0"/></ScalarVariable>
    <!-- 76 --><ScalarVariable name="hard_min_sheath_insertion" valueReference="203" causality="parameter" variability="fixed" description="Rear end-of-travel optical switch position, behind home (seed: optical hardware limit switches at the ends of travel; position datasheet-like, not in the seed)"><Real unit="mm" start="-2.0"/></ScalarVariable>
    <!-- 77 --><ScalarVariable name="hard_max_sheath_insertion" valueReference="204" causality="parameter" variability="fixed" description="Front end-of-travel optical switch position (seed: optical hardware limit switches; position datasheet-like, not in the seed)"><Real unit="mm" start="125.0"/></ScalarVariable>
    <!-- 78 --><ScalarVariable name="start_offset_aiming_insertion" valueReference="210" causality="parameter" variability="fixed" description="Power-up distance of the carriage in front of its home photointerruptor (homing retracts this far; datasheet-like, not in the seed, scenario choice)"><Real unit="mm" start="3.0" min="0.0"/></ScalarVariable>
    <!-- 79 --><ScalarVariable name="soft_min_aiming_insertion" valueReference="211" causality="parameter" variability="fixed" description="Software lower limit of the setpoint (seed: the photointerruptor at home doubles as a software limit)"><Real unit="mm" start="0.0"/></ScalarVariable>
    <!-- 80 --><ScalarVariable name="soft_max_aiming_insertion" valueReference="212" causality="parameter" variability="fixed" description="Software upper limit of the setpoint (datasheet-like, not in the seed)"><Real unit="mm" start="120.0"/></ScalarVariable>
    <!-- 81 --><ScalarVariable name="hard_min_aiming_insertion" valueReference="213" causality="parameter" variability="fixed" description="Rear end-of-travel optical switch position, behind home (seed: optical hardware limit switches at the ends of travel; position datasheet-like, not in the seed)"><Real unit="mm" start="-2.0"/></ScalarVariable>
    <!-- 82 --><ScalarVariable name="hard_max_aiming_insertion" valueReference="214" causality="parameter" variability="fixed" description="Front end-of-travel optical switch position (seed: optical hardware limit switches; position datasheet-like, not in the seed)"><Real unit="mm" start="125.0"/></ScalarVariable>
    <!-- 83 --><ScalarVariable name="start_offset_aiming_roll" valueReference="220" causality="parameter" variability="fixed" description="Power-up angle of the tool before its reflective mark, in the advance direction (homing turns this far; datasheet-like, not in the seed, scenario choice)"><Real unit="rad" start="1.0" min="0.0" max="6.283185307179586"/></ScalarVariable>
    <!-- 84 --><ScalarVariable name="soft_min_aiming_roll" valueReference="221" causality="parameter" variability="fixed" description="Software lower limit of the setpoint (datasheet-like, not in the seed)"><Real unit="rad" start="-6.283185307179586"/></ScalarVariable>
    <!-- 85 --><ScalarVariable name="soft_max_aiming_roll" valueReference="222" causality="parameter" variability="fixed" description="Software upper limit of the setpoint (datasheet-like, not in the seed)"><Real unit="rad" start="6.283185307179586"/></ScalarVariable>
    <!-- 86 --><ScalarVariable name="start_offset_tendon_insertion" valueReference="230" causality="parameter" variability="fixed" description="Power-up distance of the carriage in front of its home photointerruptor (homing retracts this far; datasheet-like, not in the seed, scenario choice)"><Real unit="mm" start="3.0" min="0.0"/></ScalarVariable>
    <!-- 87 --><ScalarVariable name="soft_min_tendon_insertion" valueReference="231" causality="parameter" variability="fixed" description="Software lower limit of the setpoint (seed: the photointerruptor at home doubles as a software limit)"><Real unit="mm" start="0.0"/></ScalarVariable>
    <!-- 88 --><ScalarVariable name="soft_max_tendon_insertion" valueReference="232" causality="parameter" variability="fixed" description="Software upper limit of the setpoint (datasheet-like, not in the seed)"><Real unit="mm" start="120.0"/></ScalarVariable>
    <!-- 89 --><ScalarVariable name="hard_min_tendon_insertion" valueReference="233" causality="parameter" variability="fixed" description="Rear end-of-travel optical switch position, behind home (seed: optical hardware limit switches at the ends of travel; position datasheet-like, not in the seed)"><Real unit="mm" start="-2.0"/></ScalarVariable>
    <!-- 90 --><ScalarVariable name="hard_max_tendon_insertion" valueReference="234" causality="parameter" variability="fixed" description="Front end-of-travel optical switch position (seed: optical hardware limit switches; position datasheet-like, not in the seed)"><Real unit="mm" start="125.0"/></ScalarVariable>
    <!-- 91 --><ScalarVariable name="start_offset_tendon_roll" valueReference="240" causality="parameter" variability="fixed" description="Power-up angle of the tool before its reflective mark, in the advance direction (homing turns this far; datasheet-like, not in the seed, scenario choice)"><Real unit="rad" start="1.0" min="0.0" max="6.283185307179586"/></ScalarVariable>
    <!-- 92 --><ScalarVariable name="soft_min_tendon_roll" valueReference="241" causality="parameter" variability="fixed" description="Software lower limit of the setpoint (datasheet-like, not in the seed)"><Real unit="rad" start="-6.283185307179586"/></ScalarVariable>
    <!-- 93 --><ScalarVariable name="soft_max_tendon_roll" valueReference="242" causality="parameter" variability="fixed" description="Software upper limit of the setpoint (datasheet-like, not in the seed)"><Real unit="rad" start="6.283185307179586"/></ScalarVariable>
    <!-- 94 --><ScalarVariable name="start_offset_needle_insertion" valueReference="250" causality="parameter" variability="fixed" description="Power-up distance of the carriage in front of its home photointerruptor (homing retracts this far; datasheet-like, not in the seed, scenario choice)"><Real unit="mm" start="3.0" min="0.0"/></ScalarVariable>
    <!-- 95 --><ScalarVariable name="soft_min_needle_insertion" valueReference="251" causality="parameter" variability="fixed" description="Software lower limit of the setpoint (seed: the photointerruptor at home doubles as a software limit)"><Real unit="mm" start="0.0"/></ScalarVariable>
    <!-- 96 --><ScalarVariable name="soft_max_needle_insertion" valueReference="252" causality="parameter" variability="fixed" description="Software upper limit of the setpoint (datasheet-like, not in the seed)"><Real unit="mm" start="120.0"/></ScalarVariable>
    <!-- 97 --><ScalarVariable name="hard_min_needle_insertion" valueReference="253" causality="parameter" variability="fixed" description="Rear end-of-travel optical switch position, behind home (seed: optical hardware limit switches at the ends of travel; position datasheet-like, not in the seed)"><Real unit="mm" start="-2.0"/></ScalarVariable>
    <!-- 98 --><ScalarVariable name="hard_max_needle_insertion" valueReference="254" causality="parameter" variability="fixed" description="Front end-of-travel optical switch position (seed: optical hardware limit switches; position datasheet-like, not in the seed)"><Real unit="mm" start="125.0"/></ScalarVariable>
    <!-- 99 --><ScalarVariable name="start_offset_needle_roll" valueReference="260" causality="parameter" variability="fixed" description="Power-up angle of the tool before its reflective mark, in the advance direction (homing turns this far; datasheet-like, not in the seed, scenario choice)"><Real unit="rad" start="1.0" min="0.0" max="6.283185307179586"/></ScalarVariable>
    <!-- 100 --><ScalarVariable name="soft_min_needle_roll" valueReference="261" causality="parameter" variability="fixed" description="Software lower limit of the setpoint (datasheet-like, not in the seed)"><Real unit="rad" start="-1000.0"/></ScalarVariable>
    <!-- 101 --><ScalarVariable name="soft_max_needle_roll" valueReference="262" causality="parameter" variability="fixed" description="Software upper limit of the setpoint (datasheet-like, not in the seed)"><Real unit="rad" start="1000.0"/></ScalarVariable>
  </ModelVariables>
  <ModelStructure>
    <Outputs>
      <Unknown index="9" dependencies=""/>
      <Unknown index="10" dependencies=""/>
      <Unknown index="11" dependencies=""/>
      <Unknown index="12" dependencies=""/>
      <Unknown index="13" dependencies=""/>
      <Unknown index="14" dependencies=""/>
      <Unknown index="15" dependencies=""/>
      <Unknown index="16" dependencies=""/>
      <Unknown index="17" dependencies=""/>
      <Unknown index="18" dependencies=""/>
      <Unknown index="19" dependencies=""/>
      <Unknown index="20" dependencies=""/>
      <Unknown index="21" dependencies=""/>
      <Unknown index="22" dependencies=""/>
      <Unknown index="23" dependencies=""/>
      <Unknown index="24" dependencies=""/>
      <Unknown index="25" dependencies=""/>
      <Unknown index="26" dependencies=""/>
      <Unknown index="27" dependencies=""/>
      <Unknown index="28" dependencies=""/>
      <Unknown index="29" dependencies=""/>
      <Unknown index="30" dependencies=""/>
      <Unknown index="31" dependencies=""/>
      <Unknown index="32" dependencies=""/>
      <Unknown index="33" dependencies=""/>
      <Unknown index="34" dependencies=""/>
      <Unknown index="35" dependencies=""/>
      <Unknown index="36" dependencies=""/>
      <Unknown index="37" dependencies=""/>
      <Unknown index="38" dependencies=""/>
      <Unknown index="39" dependencies=""/>
      <Unknown index="40" dependencies=""/>
      <Unknown index="41" dependencies=""/>
      <Unknown index="42" dependencies=""/>
      <Unknown index="43" dependencies=""/>
      <Unknown index="44" dependencies=""/>
      <Unknown index="45" dependencies=""/>
      <Unknown index="46" dependencies=""/>
      <Unknown index="47" dependencies=""/>
      <Unknown index="48" dependencies=""/>
      <Unknown index="49" dependencies=""/>
    </Outputs>
    <InitialUnknowns>
      <Unknown index="9"/>
      <Unknown index="10"/>
      <Unknown index="11"/>
      <Unknown index="12"/>
      <Unknown index="13"/>
      <Unknown index="14"/>
      <Unknown index="15"/>
      <Unknown index="16"/>
      <Unknown index="17"/>
      <Unknown index="18"/>
      <Unknown index="19"/>
      <Unknown index="20"/>
      <Unknown index="21"/>
      <Unknown index="22"/>
      <Unknown index="23"/>
      <Unknown index="24"/>
      <Unknown index="25"/>
      <Unknown index="26"/>
      <Unknown index="27"/>
      <Unknown index="28"/>
      <Unknown index="29"/>
      <Unknown index="30"/>
      <Unknown index="31"/>
      <Unknown index="32"/>
      <Unknown index="33"/>
      <Unknown index="34"/>
      <Unknown index="35"/>
      <Unknown index="36"/>
      <Unknown index="37"/>
      <Unknown index="38"/>
      <Unknown index="39"/>
      <Unknown index="40"/>
      <Unknown index="41"/>
      <Unknown index="42"/>
      <Unknown index="43"/>
      <Unknown index="44"/>
      <Unknown index="45"/>
      <Unknown index="46"/>
      <Unknown index="47"/>
      <Unknown index="48"/>
      <Unknown index="49"/>
    </InitialUnknowns>
  </ModelStructure>
</fmiModelDescription>
