<?xml version="1.0" encoding="UTF-8"?>
<fmiModelDescription fmiVersion="2.0" modelName="ChainPayloadC" guid="{6c1e3c6e-1b8e-4d59-9a57-0c1a3f6b2a11}"
  description="Chain load on the tool point, hand-written in C (swap test)" generationTool="hand-written" variableNamingConvention="structured">
  <CoSimulation modelIdentifier="ChainPayloadC" canHandleVariableCommunicationStepSize="true" canGetAndSetFMUstate="false"/>
  <UnitDefinitions>
    <Unit name="N"><BaseUnit kg="1" m="1" s="-2"/></Unit>
    <Unit name="m"><BaseUnit m="1"/></Unit>
    <Unit name="m/s"><BaseUnit m="1" s="-1"/></Unit>
  </UnitDefinitions>
  <DefaultExperiment startTime="0" stepSize="0.001"/>
  <ModelVariables>
    <ScalarVariable name="kind" valueReference="0" causality="parameter" variability="fixed" description="must be chain"><String start="chain"/></ScalarVariable>
    <ScalarVariable name="tool_x" valueReference="1" causality="input" description="tool point x"><Real unit="m" start="0"/></ScalarVariable>
    <ScalarVariable name="tool_y" valueReference="2" causality="input" description="tool point y"><Real unit="m" start="0"/></ScalarVariable>
    <ScalarVariable name="tool_vx" valueReference="3" causality="input" description="tool velocity x"><Real unit="m/s" start="0"/></ScalarVariable>
    <ScalarVariable name="tool_vy" valueReference="4" causality="input" description="tool velocity y"><Real unit="m/s" start="0"/></ScalarVariable>
    <ScalarVariable name="f_x" valueReference="5" causality="output" initial="calculated" description="load force x"><Real unit="N"/></ScalarVariable>
    <ScalarVariable name="f_y" valueReference="6" causality="output" initial="calculated" description="load force y"><Real unit="N"/></ScalarVariable>
    <ScalarVariable name="density" valueReference="7" causality="parameter" variability="fixed" description="chain mass per length"><Real start="30"/></ScalarVariable>
    <ScalarVariable name="length" valueReference="8" causality="parameter" variability="fixed" description="chain length"><Real unit="m" start="3.5"/></ScalarVariable>
    <ScalarVariable name="ground_y" valueReference="9" causality="parameter" variability="fixed" description="ground height"><Real unit="m" start="-1"/></ScalarVariable>
    <ScalarVariable name="f_mean_x" valueReference="10" causality="output" initial="calculated" description="mean load force over the last step, x"><Real unit="N"/></ScalarVariable>
    <ScalarVariable name="f_mean_y" valueReference="11" causality="output" initial="calculated" description="mean load force over the last step, y"><Real unit="N"/></ScalarVariable>
  </ModelVariables>
  <ModelStructure>
    <Outputs>
      <Unknown index="6" dependencies=""/>
      <Unknown index="7" dependencies="3"/>
      <Unknown index="11" dependencies=""/>
      <Unknown index="12" dependencies=""/>
    </Outputs>
    <InitialUnknowns>
      <Unknown index="6" dependencies=""/>
      <Unknown index="7" dependencies="3"/>
      <Unknown index="11" dependencies=""/>
      <Unknown index="12" dependencies="3"/>
    </InitialUnknowns>
  </ModelStructure>
</fmiModelDescription>
