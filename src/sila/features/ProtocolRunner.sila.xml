<?xml version="1.0" encoding="utf-8"?>
<Feature xmlns="http://www.sila-standard.org" xmlns:xsi="http://www.w3.org/2001/XMLSchema-instance" SiLA2Version="1.1" FeatureVersion="1.0" MaturityLevel="Draft" Originator="org.labrun" Category="protocol" xsi:schemaLocation="http://www.sila-standard.org https://gitlab.com/SiLA2/sila_base/raw/master/schema/FeatureDefinition.xsd">
  <Identifier>ProtocolRunner</Identifier>
  <DisplayName>Protocol Runner</DisplayName>
  <Description>Checks labrun protocols on this bench: a bench-top gantry that tends a centrifuge. A protocol is written in the labrun language (.proto) or as YAML, and is checked against this bench's machine, as `labrun check` does.</Description>
  <Command>
    <Identifier>CheckProtocol</Identifier>
    <DisplayName>Check Protocol</DisplayName>
    <Description>Checks a protocol for this bench without running it: every problem it has, each with its labrun code, where it is and how to mend it. Nothing on the bench moves.</Description>
    <Observable>No</Observable>
    <Parameter>
      <Identifier>ProtocolText</Identifier>
      <DisplayName>Protocol Text</DisplayName>
      <Description>The protocol's text, UTF-8, at most 1 MiB.</Description>
      <DataType>
        <Constrained>
          <DataType>
            <Basic>String</Basic>
          </DataType>
          <Constraints>
            <MaximalLength>1048576</MaximalLength>
          </Constraints>
        </Constrained>
      </DataType>
    </Parameter>
    <Parameter>
      <Identifier>Format</Identifier>
      <DisplayName>Format</DisplayName>
      <Description>The form the protocol is written in: "proto" for the labrun language, "yaml" for YAML.</Description>
      <DataType>
        <Constrained>
          <DataType>
            <Basic>String</Basic>
          </DataType>
          <Constraints>
            <Set>
              <Value>proto</Value>
              <Value>yaml</Value>
            </Set>
          </Constraints>
        </Constrained>
      </DataType>
    </Parameter>
    <Response>
      <Identifier>Valid</Identifier>
      <DisplayName>Valid</DisplayName>
      <Description>Whether the protocol has no errors, so that it can be run on this bench. Warnings do not make it invalid.</Description>
      <DataType>
        <Basic>Boolean</Basic>
      </DataType>
    </Response>
    <Response>
      <Identifier>StepCount</Identifier>
      <DisplayName>Step Count</DisplayName>
      <Description>How many steps the protocol's plan has, the planner's own included; 0 for an invalid protocol.</Description>
      <DataType>
        <Basic>Integer</Basic>
      </DataType>
    </Response>
    <Response>
      <Identifier>Diagnostics</Identifier>
      <DisplayName>Diagnostics</DisplayName>
      <Description>Every problem found, errors first, each group in the order of the text.</Description>
      <DataType>
        <List>
          <DataType>
            <Structure>
              <Element>
                <Identifier>Code</Identifier>
                <DisplayName>Code</DisplayName>
                <Description>The problem's labrun code, e.g. "labrun::plan::unknown_tube".</Description>
                <DataType>
                  <Basic>String</Basic>
                </DataType>
              </Element>
              <Element>
                <Identifier>Severity</Identifier>
                <DisplayName>Severity</DisplayName>
                <Description>"error" (the protocol cannot run) or "warning".</Description>
                <DataType>
                  <Constrained>
                    <DataType>
                      <Basic>String</Basic>
                    </DataType>
                    <Constraints>
                      <Set>
                        <Value>error</Value>
                        <Value>warning</Value>
                      </Set>
                    </Constraints>
                  </Constrained>
                </DataType>
              </Element>
              <Element>
                <Identifier>Message</Identifier>
                <DisplayName>Message</DisplayName>
                <Description>What is wrong, in one sentence.</Description>
                <DataType>
                  <Basic>String</Basic>
                </DataType>
              </Element>
              <Element>
                <Identifier>Help</Identifier>
                <DisplayName>Help</DisplayName>
                <Description>How to mend it; empty where labrun has no advice.</Description>
                <DataType>
                  <Basic>String</Basic>
                </DataType>
              </Element>
              <Element>
                <Identifier>Line</Identifier>
                <DisplayName>Line</DisplayName>
                <Description>The line the problem starts on, from 1; 0 where it lies in another file (the machine file the protocol names).</Description>
                <DataType>
                  <Basic>Integer</Basic>
                </DataType>
              </Element>
              <Element>
                <Identifier>Column</Identifier>
                <DisplayName>Column</DisplayName>
                <Description>The column the problem starts at, from 1, counted in characters; 0 with a Line of 0.</Description>
                <DataType>
                  <Basic>Integer</Basic>
                </DataType>
              </Element>
              <Element>
                <Identifier>Rendered</Identifier>
                <DisplayName>Rendered</DisplayName>
                <Description>The problem as `labrun check` prints it, without colour, the source line and its labels included.</Description>
                <DataType>
                  <Basic>String</Basic>
                </DataType>
              </Element>
            </Structure>
          </DataType>
        </List>
      </DataType>
    </Response>
  </Command>
</Feature>
