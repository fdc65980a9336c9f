<?xml version="1.0" encoding="UTF-8"?>
<!-- NativeIbvsController: a hand-written FMI 2.0 co-simulation FMU in C (ibvs_controller.c, same
     folder), the calibrated IBVS law (24) with frozen estimates behind wmr-fmu's published
     kinematic controller contract. Value references: Real 0-71, Boolean 0-1 (see the C file). -->
<fmiModelDescription fmiVersion="2.0" modelName="NativeIbvsController" guid="{5a0d3c51-2f6e-4b8a-9c1d-7e3f0b6a4d21}"
  description="Calibrated IBVS controller (law (24) with fixed estimates phi_*_initial) in plain C: the published kinematic controller contract, built by another tool than wmr-fmu."
  author="wmr-fmu tests" version="1.0" generationTool="hand-written C (cc)" variableNamingConvention="structured" numberOfEventIndicators="0">
  <CoSimulation modelIdentifier="native_ibvs_controller" needsExecutionTool="false" canHandleVariableCommunicationStepSize="true"
    canInterpolateInputs="false" maxOutputDerivativeOrder="0" canRunAsynchronuously="false" canBeInstantiatedOnlyOncePerProcess="false"
    canNotUseMemoryManagementFunctions="false" canGetAndSetFMUstate="true" canSerializeFMUstate="true" providesDirectionalDerivative="false"/>
  <UnitDefinitions>
    <Unit name="1" />
    <Unit name="1/s">
      <BaseUnit s="-1" />
    </Unit>
    <Unit name="m">
      <BaseUnit m="1" />
    </Unit>
    <Unit name="m/s">
      <BaseUnit m="1" s="-1" />
    </Unit>
    <Unit name="px" />
    <Unit name="px.m" />
    <Unit name="px/s" />
    <Unit name="px/s2" />
    <Unit name="rad">
      <BaseUnit rad="1" />
    </Unit>
    <Unit name="rad/s">
      <BaseUnit rad="1" s="-1" />
    </Unit>
  </UnitDefinitions>
  <LogCategories>
    <Category name="logStatusWarning" description="Log messages with fmi2Warning status."/>
    <Category name="logStatusDiscard" description="Log messages with fmi2Discard status."/>
    <Category name="logStatusError" description="Log messages with fmi2Error status."/>
    <Category name="logStatusFatal" description="Log messages with fmi2Fatal status."/>
    <Category name="logAll" description="Log all messages."/>
  </LogCategories>
  <DefaultExperiment startTime="0.0" stopTime="20.0" stepSize="0.01"/>
  <ModelVariables>
    <ScalarVariable name="alpha" valueReference="0" description="image error gain α of (24)" causality="parameter" variability="fixed">
      <Real start="10.0" unit="1/s" min="0"/>
    </ScalarVariable>
    <ScalarVariable name="adaptation_gain_a" valueReference="1" description="adaptation gain Φ_a (Φ_a I) (unused: no adaptation)" causality="parameter" variability="fixed">
      <Real start="10000.0" unit="1" min="0"/>
    </ScalarVariable>
    <ScalarVariable name="adaptation_gain_b" valueReference="2" description="adaptation gain Φ_b (Φ_b I) (unused: no adaptation)" causality="parameter" variability="fixed">
      <Real start="10000.0" unit="1" min="0"/>
    </ScalarVariable>
    <ScalarVariable name="phi_a_initial_1" valueReference="3" description="initial estimate of phi_a element 1" causality="parameter" variability="fixed">
      <Real start="64.0" unit="px"/>
    </ScalarVariable>
    <ScalarVariable name="phi_a_initial_2" valueReference="4" description="initial estimate of phi_a element 2" causality="parameter" variability="fixed">
      <Real start="0.0" unit="px"/>
    </ScalarVariable>
    <ScalarVariable name="phi_a_initial_3" valueReference="5" description="initial estimate of phi_a element 3" causality="parameter" variability="fixed">
      <Real start="19.200000000000003" unit="px.m"/>
    </ScalarVariable>
    <ScalarVariable name="phi_a_initial_4" valueReference="6" description="initial estimate of phi_a element 4" causality="parameter" variability="fixed">
      <Real start="0.0" unit="px.m"/>
    </ScalarVariable>
    <ScalarVariable name="phi_a_initial_5" valueReference="7" description="initial estimate of phi_a element 5" causality="parameter" variability="fixed">
      <Real start="0.0" unit="px"/>
    </ScalarVariable>
    <ScalarVariable name="phi_a_initial_6" valueReference="8" description="initial estimate of phi_a element 6" causality="parameter" variability="fixed">
      <Real start="-64.00000000000004" unit="px"/>
    </ScalarVariable>
    <ScalarVariable name="phi_a_initial_7" valueReference="9" description="initial estimate of phi_a element 7" causality="parameter" variability="fixed">
      <Real start="0.0" unit="px.m"/>
    </ScalarVariable>
    <ScalarVariable name="phi_a_initial_8" valueReference="10" description="initial estimate of phi_a element 8" causality="parameter" variability="fixed">
      <Real start="-19.20000000000001" unit="px.m"/>
    </ScalarVariable>
    <ScalarVariable name="phi_a_lower_1" valueReference="11" description="lower bound of phi_a element 1 (projection)" causality="parameter" variability="fixed">
      <Real start="48.0" unit="px"/>
    </ScalarVariable>
    <ScalarVariable name="phi_a_lower_2" valueReference="12" description="lower bound of phi_a element 2 (projection)" causality="parameter" variability="fixed">
      <Real start="0.0" unit="px"/>
    </ScalarVariable>
    <ScalarVariable name="phi_a_lower_3" valueReference="13" description="lower bound of phi_a element 3 (projection)" causality="parameter" variability="fixed">
      <Real start="14.399999999999999" unit="px.m"/>
    </ScalarVariable>
    <ScalarVariable name="phi_a_lower_4" valueReference="14" description="lower bound of phi_a element 4 (projection)" causality="parameter" variability="fixed">
      <Real start="0.0" unit="px.m"/>
    </ScalarVariable>
    <ScalarVariable name="phi_a_lower_5" valueReference="15" description="lower bound of phi_a element 5 (projection)" causality="parameter" variability="fixed">
      <Real start="0.0" unit="px"/>
    </ScalarVariable>
    <ScalarVariable name="phi_a_lower_6" valueReference="16" description="lower bound of phi_a element 6 (projection)" causality="parameter" variability="fixed">
      <Real start="-104.00000000000006" unit="px"/>
    </ScalarVariable>
    <ScalarVariable name="phi_a_lower_7" valueReference="17" description="lower bound of phi_a element 7 (projection)" causality="parameter" variability="fixed">
      <Real start="0.0" unit="px.m"/>
    </ScalarVariable>
    <ScalarVariable name="phi_a_lower_8" valueReference="18" description="lower bound of phi_a element 8 (projection)" causality="parameter" variability="fixed">
      <Real start="-31.200000000000014" unit="px.m"/>
    </ScalarVariable>
    <ScalarVariable name="phi_a_upper_1" valueReference="19" description="upper bound of phi_a element 1 (projection)" causality="parameter" variability="fixed">
      <Real start="104.0" unit="px"/>
    </ScalarVariable>
    <ScalarVariable name="phi_a_upper_2" valueReference="20" description="upper bound of phi_a element 2 (projection)" causality="parameter" variability="fixed">
      <Real start="0.0" unit="px"/>
    </ScalarVariable>
    <ScalarVariable name="phi_a_upper_3" valueReference="21" description="upper bound of phi_a element 3 (projection)" causality="parameter" variability="fixed">
      <Real start="31.200000000000003" unit="px.m"/>
    </ScalarVariable>
    <ScalarVariable name="phi_a_upper_4" valueReference="22" description="upper bound of phi_a element 4 (projection)" causality="parameter" variability="fixed">
      <Real start="0.0" unit="px.m"/>
    </ScalarVariable>
    <ScalarVariable name="phi_a_upper_5" valueReference="23" description="upper bound of phi_a element 5 (projection)" causality="parameter" variability="fixed">
      <Real start="0.0" unit="px"/>
    </ScalarVariable>
    <ScalarVariable name="phi_a_upper_6" valueReference="24" description="upper bound of phi_a element 6 (projection)" causality="parameter" variability="fixed">
      <Real start="-48.00000000000002" unit="px"/>
    </ScalarVariable>
    <ScalarVariable name="phi_a_upper_7" valueReference="25" description="upper bound of phi_a element 7 (projection)" causality="parameter" variability="fixed">
      <Real start="0.0" unit="px.m"/>
    </ScalarVariable>
    <ScalarVariable name="phi_a_upper_8" valueReference="26" description="upper bound of phi_a element 8 (projection)" causality="parameter" variability="fixed">
      <Real start="-14.400000000000006" unit="px.m"/>
    </ScalarVariable>
    <ScalarVariable name="phi_b_initial_1" valueReference="27" description="initial estimate of phi_b element 1" causality="parameter" variability="fixed">
      <Real start="0.0" unit="1"/>
    </ScalarVariable>
    <ScalarVariable name="phi_b_initial_2" valueReference="28" description="initial estimate of phi_b element 2" causality="parameter" variability="fixed">
      <Real start="0.0" unit="1"/>
    </ScalarVariable>
    <ScalarVariable name="phi_b_initial_3" valueReference="29" description="initial estimate of phi_b element 3" causality="parameter" variability="fixed">
      <Real start="0.0" unit="m"/>
    </ScalarVariable>
    <ScalarVariable name="phi_b_initial_4" valueReference="30" description="initial estimate of phi_b element 4" causality="parameter" variability="fixed">
      <Real start="0.0" unit="m"/>
    </ScalarVariable>
    <ScalarVariable name="phi_b_initial_5" valueReference="31" description="initial estimate of phi_b element 5" causality="parameter" variability="fixed">
      <Real start="2.4000000000000004" unit="m"/>
    </ScalarVariable>
    <ScalarVariable name="phi_b_lower_1" valueReference="32" description="lower bound of phi_b element 1 (projection)" causality="parameter" variability="fixed">
      <Real start="0.0" unit="1"/>
    </ScalarVariable>
    <ScalarVariable name="phi_b_lower_2" valueReference="33" description="lower bound of phi_b element 2 (projection)" causality="parameter" variability="fixed">
      <Real start="0.0" unit="1"/>
    </ScalarVariable>
    <ScalarVariable name="phi_b_lower_3" valueReference="34" description="lower bound of phi_b element 3 (projection)" causality="parameter" variability="fixed">
      <Real start="0.0" unit="m"/>
    </ScalarVariable>
    <ScalarVariable name="phi_b_lower_4" valueReference="35" description="lower bound of phi_b element 4 (projection)" causality="parameter" variability="fixed">
      <Real start="0.0" unit="m"/>
    </ScalarVariable>
    <ScalarVariable name="phi_b_lower_5" valueReference="36" description="lower bound of phi_b element 5 (projection)" causality="parameter" variability="fixed">
      <Real start="1.7999999999999998" unit="m"/>
    </ScalarVariable>
    <ScalarVariable name="phi_b_upper_1" valueReference="37" description="upper bound of phi_b element 1 (projection)" causality="parameter" variability="fixed">
      <Real start="0.0" unit="1"/>
    </ScalarVariable>
    <ScalarVariable name="phi_b_upper_2" valueReference="38" description="upper bound of phi_b element 2 (projection)" causality="parameter" variability="fixed">
      <Real start="0.0" unit="1"/>
    </ScalarVariable>
    <ScalarVariable name="phi_b_upper_3" valueReference="39" description="upper bound of phi_b element 3 (projection)" causality="parameter" variability="fixed">
      <Real start="0.0" unit="m"/>
    </ScalarVariable>
    <ScalarVariable name="phi_b_upper_4" valueReference="40" description="upper bound of phi_b element 4 (projection)" causality="parameter" variability="fixed">
      <Real start="0.0" unit="m"/>
    </ScalarVariable>
    <ScalarVariable name="phi_b_upper_5" valueReference="41" description="upper bound of phi_b element 5 (projection)" causality="parameter" variability="fixed">
      <Real start="3.9000000000000004" unit="m"/>
    </ScalarVariable>
    <ScalarVariable name="u" valueReference="42" description="measured image point u" causality="input" variability="continuous">
      <Real start="0.0" unit="px"/>
    </ScalarVariable>
    <ScalarVariable name="v" valueReference="43" description="measured image point v" causality="input" variability="continuous">
      <Real start="0.0" unit="px"/>
    </ScalarVariable>
    <ScalarVariable name="visible" valueReference="0" description="the image point is valid; when false the controller holds its last command and freezes adaptation; false when initialisation ends is an error (nothing to hold)" causality="input" variability="discrete">
      <Boolean start="true"/>
    </ScalarVariable>
    <ScalarVariable name="u_d" valueReference="44" description="desired image point u" causality="input" variability="continuous">
      <Real start="0.0" unit="px"/>
    </ScalarVariable>
    <ScalarVariable name="v_d" valueReference="45" description="desired image point v" causality="input" variability="continuous">
      <Real start="0.0" unit="px"/>
    </ScalarVariable>
    <ScalarVariable name="u_d_dot" valueReference="46" description="desired image velocity u" causality="input" variability="continuous">
      <Real start="0.0" unit="px/s"/>
    </ScalarVariable>
    <ScalarVariable name="v_d_dot" valueReference="47" description="desired image velocity v" causality="input" variability="continuous">
      <Real start="0.0" unit="px/s"/>
    </ScalarVariable>
    <ScalarVariable name="u_d_ddot" valueReference="48" description="desired image acceleration u" causality="input" variability="continuous">
      <Real start="0.0" unit="px/s2"/>
    </ScalarVariable>
    <ScalarVariable name="v_d_ddot" valueReference="49" description="desired image acceleration v" causality="input" variability="continuous">
      <Real start="0.0" unit="px/s2"/>
    </ScalarVariable>
    <ScalarVariable name="theta" valueReference="50" description="robot heading θ (odometry)" causality="input" variability="continuous">
      <Real start="0.0" unit="rad"/>
    </ScalarVariable>
    <ScalarVariable name="x_b" valueReference="51" description="robot axle midpoint x_b (odometry)" causality="input" variability="continuous">
      <Real start="0.0" unit="m"/>
    </ScalarVariable>
    <ScalarVariable name="y_b" valueReference="52" description="robot axle midpoint y_b (odometry)" causality="input" variability="continuous">
      <Real start="0.0" unit="m"/>
    </ScalarVariable>
    <ScalarVariable name="v_cmd" valueReference="53" description="commanded linear velocity" causality="output" variability="continuous" initial="calculated">
      <Real unit="m/s"/>
    </ScalarVariable>
    <ScalarVariable name="omega_cmd" valueReference="54" description="commanded angular velocity" causality="output" variability="continuous" initial="calculated">
      <Real unit="rad/s"/>
    </ScalarVariable>
    <ScalarVariable name="image_error_u" valueReference="55" description="image error Δu = u − u_d (of the last sample with visible true)" causality="output" variability="continuous" initial="calculated">
      <Real unit="px"/>
    </ScalarVariable>
    <ScalarVariable name="image_error_v" valueReference="56" description="image error Δv = v − v_d (of the last sample with visible true)" causality="output" variability="continuous" initial="calculated">
      <Real unit="px"/>
    </ScalarVariable>
    <ScalarVariable name="image_error_norm" valueReference="57" description="|Δy| (of the last sample with visible true)" causality="output" variability="continuous" initial="calculated">
      <Real unit="px" min="0"/>
    </ScalarVariable>
    <ScalarVariable name="depth_estimate" valueReference="58" description="estimated depth ẑ of the feature point" causality="output" variability="continuous" initial="calculated">
      <Real unit="m"/>
    </ScalarVariable>
    <ScalarVariable name="phi_a_1" valueReference="59" description="estimate of φ_a element 1" causality="output" variability="continuous" initial="calculated">
      <Real unit="px"/>
    </ScalarVariable>
    <ScalarVariable name="phi_a_2" valueReference="60" description="estimate of φ_a element 2" causality="output" variability="continuous" initial="calculated">
      <Real unit="px"/>
    </ScalarVariable>
    <ScalarVariable name="phi_a_3" valueReference="61" description="estimate of φ_a element 3" causality="output" variability="continuous" initial="calculated">
      <Real unit="px.m"/>
    </ScalarVariable>
    <ScalarVariable name="phi_a_4" valueReference="62" description="estimate of φ_a element 4" causality="output" variability="continuous" initial="calculated">
      <Real unit="px.m"/>
    </ScalarVariable>
    <ScalarVariable name="phi_a_5" valueReference="63" description="estimate of φ_a element 5" causality="output" variability="continuous" initial="calculated">
      <Real unit="px"/>
    </ScalarVariable>
    <ScalarVariable name="phi_a_6" valueReference="64" description="estimate of φ_a element 6" causality="output" variability="continuous" initial="calculated">
      <Real unit="px"/>
    </ScalarVariable>
    <ScalarVariable name="phi_a_7" valueReference="65" description="estimate of φ_a element 7" causality="output" variability="continuous" initial="calculated">
      <Real unit="px.m"/>
    </ScalarVariable>
    <ScalarVariable name="phi_a_8" valueReference="66" description="estimate of φ_a element 8" causality="output" variability="continuous" initial="calculated">
      <Real unit="px.m"/>
    </ScalarVariable>
    <ScalarVariable name="phi_b_1" valueReference="67" description="estimate of φ_b element 1" causality="output" variability="continuous" initial="calculated">
      <Real unit="1"/>
    </ScalarVariable>
    <ScalarVariable name="phi_b_2" valueReference="68" description="estimate of φ_b element 2" causality="output" variability="continuous" initial="calculated">
      <Real unit="1"/>
    </ScalarVariable>
    <ScalarVariable name="phi_b_3" valueReference="69" description="estimate of φ_b element 3" causality="output" variability="continuous" initial="calculated">
      <Real unit="m"/>
    </ScalarVariable>
    <ScalarVariable name="phi_b_4" valueReference="70" description="estimate of φ_b element 4" causality="output" variability="continuous" initial="calculated">
      <Real unit="m"/>
    </ScalarVariable>
    <ScalarVariable name="phi_b_5" valueReference="71" description="estimate of φ_b element 5" causality="output" variability="continuous" initial="calculated">
      <Real unit="m"/>
    </ScalarVariable>
    <ScalarVariable name="projection_active" valueReference="1" description="a parameter estimate is held at a bound by the projection (36)-(37)" causality="output" variability="discrete" initial="calculated">
      <Boolean/>
    </ScalarVariable>
  </ModelVariables>
  <ModelStructure>
    <Outputs>
      <Unknown index="55" dependencies="43 44 45 46 47 48 49 50 51 52 53 54"/>
      <Unknown index="56" dependencies="43 44 45 46 47 48 49 50 51 52 53 54"/>
      <Unknown index="57" dependencies="43 44 45 46 47 48 49 50 51 52 53 54"/>
      <Unknown index="58" dependencies="43 44 45 46 47 48 49 50 51 52 53 54"/>
      <Unknown index="59" dependencies="43 44 45 46 47 48 49 50 51 52 53 54"/>
      <Unknown index="60" dependencies="43 44 45 46 47 48 49 50 51 52 53 54"/>
      <Unknown index="61" dependencies="43 44 45 46 47 48 49 50 51 52 53 54"/>
      <Unknown index="62" dependencies="43 44 45 46 47 48 49 50 51 52 53 54"/>
      <Unknown index="63" dependencies="43 44 45 46 47 48 49 50 51 52 53 54"/>
      <Unknown index="64" dependencies="43 44 45 46 47 48 49 50 51 52 53 54"/>
      <Unknown index="65" dependencies="43 44 45 46 47 48 49 50 51 52 53 54"/>
      <Unknown index="66" dependencies="43 44 45 46 47 48 49 50 51 52 53 54"/>
      <Unknown index="67" dependencies="43 44 45 46 47 48 49 50 51 52 53 54"/>
      <Unknown index="68" dependencies="43 44 45 46 47 48 49 50 51 52 53 54"/>
      <Unknown index="69" dependencies="43 44 45 46 47 48 49 50 51 52 53 54"/>
      <Unknown index="70" dependencies="43 44 45 46 47 48 49 50 51 52 53 54"/>
      <Unknown index="71" dependencies="43 44 45 46 47 48 49 50 51 52 53 54"/>
      <Unknown index="72" dependencies="43 44 45 46 47 48 49 50 51 52 53 54"/>
      <Unknown index="73" dependencies="43 44 45 46 47 48 49 50 51 52 53 54"/>
      <Unknown index="74" dependencies="43 44 45 46 47 48 49 50 51 52 53 54"/>
    </Outputs>
    <InitialUnknowns>
      <Unknown index="55" dependencies="43 44 45 46 47 48 49 50 51 52 53 54"/>
      <Unknown index="56" dependencies="43 44 45 46 47 48 49 50 51 52 53 54"/>
      <Unknown index="57" dependencies="43 44 45 46 47 48 49 50 51 52 53 54"/>
      <Unknown index="58" dependencies="43 44 45 46 47 48 49 50 51 52 53 54"/>
      <Unknown index="59" dependencies="43 44 45 46 47 48 49 50 51 52 53 54"/>
      <Unknown index="60" dependencies="43 44 45 46 47 48 49 50 51 52 53 54"/>
      <Unknown index="61" dependencies="43 44 45 46 47 48 49 50 51 52 53 54"/>
      <Unknown index="62" dependencies="43 44 45 46 47 48 49 50 51 52 53 54"/>
      <Unknown index="63" dependencies="43 44 45 46 47 48 49 50 51 52 53 54"/>
      <Unknown index="64" dependencies="43 44 45 46 47 48 49 50 51 52 53 54"/>
      <Unknown index="65" dependencies="43 44 45 46 47 48 49 50 51 52 53 54"/>
      <Unknown index="66" dependencies="43 44 45 46 47 48 49 50 51 52 53 54"/>
      <Unknown index="67" dependencies="43 44 45 46 47 48 49 50 51 52 53 54"/>
      <Unknown index="68" dependencies="43 44 45 46 47 48 49 50 51 52 53 54"/>
      <Unknown index="69" dependencies="43 44 45 46 47 48 49 50 51 52 53 54"/>
      <Unknown index="70" dependencies="43 44 45 46 47 48 49 50 51 52 53 54"/>
      <Unknown index="71" dependencies="43 44 45 46 47 48 49 50 51 52 53 54"/>
      <Unknown index="72" dependencies="43 44 45 46 47 48 49 50 51 52 53 54"/>
      <Unknown index="73" dependencies="43 44 45 46 47 48 49 50 51 52 53 54"/>
      <Unknown index="74" dependencies="43 44 45 46 47 48 49 50 51 52 53 54"/>
    </InitialUnknowns>
  </ModelStructure>
</fmiModelDescription>
