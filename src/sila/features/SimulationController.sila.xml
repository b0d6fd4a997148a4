<?xml version="1.0" encoding="utf-8"?>
<Feature xmlns="http://www.sila-standard.org" xmlns:xsi="http://www.w3.org/2001/XMLSchema-instance" SiLA2Version="1.1" FeatureVersion="1.0" MaturityLevel="Verified" Originator="org.silastandard" Category="core" xsi:schemaLocation="http://www.sila-standard.org https://gitlab.com/SiLA2/sila_base/raw/master/schema/FeatureDefinition.xsd">
  <Identifier>SimulationController</Identifier>
  <DisplayName>Simulation Controller</DisplayName>
  <Description>Whether the server acts on the real world or only simulates it. In real mode, commands move real hardware; in simulation mode, every command is simulated.</Description>
  <Command>
    <Identifier>StartSimulationMode</Identifier>
    <DisplayName>Start Simulation Mode</DisplayName>
    <Description>Runs every following command in simulation mode, until Start Real Mode.</Description>
    <Observable>No</Observable>
    <DefinedExecutionErrors>
      <Identifier>StartSimulationModeFailed</Identifier>
    </DefinedExecutionErrors>
  </Command>
  <Command>
    <Identifier>StartRealMode</Identifier>
    <DisplayName>Start Real Mode</DisplayName>
    <Description>Runs every following command in real mode, until Start Simulation Mode.</Description>
    <Observable>No</Observable>
    <DefinedExecutionErrors>
      <Identifier>StartRealModeFailed</Identifier>
    </DefinedExecutionErrors>
  </Command>
  <DefinedExecutionError>
    <Identifier>StartSimulationModeFailed</Identifier>
    <DisplayName>Start Simulation Mode Failed</DisplayName>
    <Description>The server cannot go into simulation mode.</Description>
  </DefinedExecutionError>
  <DefinedExecutionError>
    <Identifier>StartRealModeFailed</Identifier>
    <DisplayName>Start Real Mode Failed</DisplayName>
    <Description>The server cannot go into real mode.</Description>
  </DefinedExecutionError>
  <Property>
    <Identifier>SimulationMode</Identifier>
    <DisplayName>Simulation Mode</DisplayName>
    <Description>Whether the server is in simulation mode.</Description>
    <Observable>No</Observable>
    <DataType>
      <Basic>Boolean</Basic>
    </DataType>
  </Property>
</Feature>
