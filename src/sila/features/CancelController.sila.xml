<?xml version="1.0" encoding="utf-8"?>
<Feature xmlns="http://www.sila-standard.org" xmlns:xsi="http://www.w3.org/2001/XMLSchema-instance" SiLA2Version="1.1" FeatureVersion="1.0" MaturityLevel="Verified" Originator="org.silastandard" Category="core.commands" xsi:schemaLocation="http://www.sila-standard.org https://gitlab.com/SiLA2/sila_base/raw/master/schema/FeatureDefinition.xsd">
  <Identifier>CancelController</Identifier>
  <DisplayName>Cancel Controller</DisplayName>
  <Description>Cancels commands under way, for good. After a cancellation the server takes further commands. On a labrun bench, cancelling a run is its safe stop: the gantry finishes the move it is in, parks clear of the rotor and lets go of nothing; the run then ends with Run Stopped, its journal kept, and can be resumed from the web page or with `labrun resume`.</Description>
  <Command>
    <Identifier>CancelCommand</Identifier>
    <DisplayName>Cancel Command</DisplayName>
    <Description>Cancels an observable command under way. Its execution then finishes with an error that says it was cancelled.</Description>
    <Observable>No</Observable>
    <Parameter>
      <Identifier>CommandExecutionUUID</Identifier>
      <DisplayName>Command Execution UUID</DisplayName>
      <Description>The execution to cancel, as its command's confirmation gave it.</Description>
      <DataType>
        <Constrained>
          <DataType>
            <Basic>String</Basic>
          </DataType>
          <Constraints>
            <Length>36</Length>
            <Pattern>[0-9a-f]{8}\-[0-9a-f]{4}\-[0-9a-f]{4}\-[0-9a-f]{4}\-[0-9a-f]{12}</Pattern>
          </Constraints>
        </Constrained>
      </DataType>
    </Parameter>
    <DefinedExecutionErrors>
      <Identifier>InvalidCommandExecutionUUID</Identifier>
      <Identifier>OperationNotSupported</Identifier>
    </DefinedExecutionErrors>
  </Command>
  <Command>
    <Identifier>CancelAll</Identifier>
    <DisplayName>Cancel All</DisplayName>
    <Description>Cancels every command under way on this server: the run under way is stopped safely, and the runs queued behind it are not started.</Description>
    <Observable>No</Observable>
  </Command>
  <DefinedExecutionError>
    <Identifier>InvalidCommandExecutionUUID</Identifier>
    <DisplayName>Invalid Command Execution UUID</DisplayName>
    <Description>No execution of that UUID is under way.</Description>
  </DefinedExecutionError>
  <DefinedExecutionError>
    <Identifier>OperationNotSupported</Identifier>
    <DisplayName>Operation Not Supported</DisplayName>
    <Description>The command that execution belongs to cannot be cancelled.</Description>
  </DefinedExecutionError>
</Feature>
