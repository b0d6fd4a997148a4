<?xml version="1.0" encoding="utf-8"?>
<Feature xmlns="http://www.sila-standard.org" xmlns:xsi="http://www.w3.org/2001/XMLSchema-instance" SiLA2Version="1.1" FeatureVersion="1.0" MaturityLevel="Draft" Originator="org.labrun" Category="protocol" xsi:schemaLocation="http://www.sila-standard.org https://gitlab.com/SiLA2/sila_base/raw/master/schema/FeatureDefinition.xsd">
  <Identifier>ProtocolRunner</Identifier>
  <DisplayName>Protocol Runner</DisplayName>
  <Description>Checks and runs labrun protocols on this bench: a bench-top gantry that tends a centrifuge. A protocol is written in the labrun language (.proto) or as YAML, and is checked against this bench's machine, as `labrun check` does.</Description>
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
  <Command>
    <Identifier>RunProtocol</Identifier>
    <DisplayName>Run Protocol</DisplayName>
    <Description>Runs a protocol on this bench, after the runs already queued here (from the bench's web page or other clients). Give either its text or the name of a protocol kept on the bench, not both. The run is journalled in its own run folder, as `labrun FILE` does, and can be watched and stopped from the web page too. Its execution info carries the progress and the machine time left; its intermediate responses are each step as it finishes and each operator prompt, from the run's start.</Description>
    <Observable>Yes</Observable>
    <Parameter>
      <Identifier>ProtocolText</Identifier>
      <DisplayName>Protocol Text</DisplayName>
      <Description>The protocol's text, UTF-8, at most 1 MiB; empty to run a protocol by its name.</Description>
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
      <Identifier>ProtocolName</Identifier>
      <DisplayName>Protocol Name</DisplayName>
      <Description>The file name of a protocol in the bench's protocols folder (e.g. minimal.proto); empty to run the given text.</Description>
      <DataType>
        <Constrained>
          <DataType>
            <Basic>String</Basic>
          </DataType>
          <Constraints>
            <MaximalLength>255</MaximalLength>
          </Constraints>
        </Constrained>
      </DataType>
    </Parameter>
    <Parameter>
      <Identifier>Format</Identifier>
      <DisplayName>Format</DisplayName>
      <Description>The form of the protocol's text: "proto" or "yaml". A protocol run by name has its file's form, whatever this says.</Description>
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
      <Identifier>RunId</Identifier>
      <DisplayName>Run Id</DisplayName>
      <Description>The run's folder under the bench's runs folder: what the web page and `labrun status` name it by.</Description>
      <DataType>
        <Basic>String</Basic>
      </DataType>
    </Response>
    <Response>
      <Identifier>Ledger</Identifier>
      <DisplayName>Ledger</DisplayName>
      <Description>Where each tube is at the end of the run.</Description>
      <DataType>
        <List>
          <DataType>
            <Structure>
              <Element>
                <Identifier>Tube</Identifier>
                <DisplayName>Tube</DisplayName>
                <Description>The tube's name in the protocol.</Description>
                <DataType>
                  <Basic>String</Basic>
                </DataType>
              </Element>
              <Element>
                <Identifier>Location</Identifier>
                <DisplayName>Location</DisplayName>
                <Description>Where the ledger has it: a rack slot (rack.a1), a bucket (bucket 2), off the bench, or in the gripper.</Description>
                <DataType>
                  <Basic>String</Basic>
                </DataType>
              </Element>
              <Element>
                <Identifier>InDoubt</Identifier>
                <DisplayName>In Doubt</DisplayName>
                <Description>Empty, or why the tube may be somewhere else (a move cut off midway); a person must say where it is before a resume.</Description>
                <DataType>
                  <Basic>String</Basic>
                </DataType>
              </Element>
            </Structure>
          </DataType>
        </List>
      </DataType>
    </Response>
    <IntermediateResponse>
      <Identifier>Progress</Identifier>
      <DisplayName>Progress</DisplayName>
      <Description>A step finished, or an operator prompt.</Description>
      <DataType>
        <Structure>
          <Element>
            <Identifier>Kind</Identifier>
            <DisplayName>Kind</DisplayName>
            <Description>"step" when a step has finished, "prompt" when the run waits for the operator (answer with Answer Operator), "answered" once they have.</Description>
            <DataType>
              <Constrained>
                <DataType>
                  <Basic>String</Basic>
                </DataType>
                <Constraints>
                  <Set>
                    <Value>step</Value>
                    <Value>prompt</Value>
                    <Value>answered</Value>
                  </Set>
                </Constraints>
              </Constrained>
            </DataType>
          </Element>
          <Element>
            <Identifier>StepNumber</Identifier>
            <DisplayName>Step Number</DisplayName>
            <Description>The plan step, from 1.</Description>
            <DataType>
              <Basic>Integer</Basic>
            </DataType>
          </Element>
          <Element>
            <Identifier>StepCount</Identifier>
            <DisplayName>Step Count</DisplayName>
            <Description>How many steps the plan has.</Description>
            <DataType>
              <Basic>Integer</Basic>
            </DataType>
          </Element>
          <Element>
            <Identifier>StepKind</Identifier>
            <DisplayName>Step Kind</DisplayName>
            <Description>The step's kind: detect, load, spin, unload, pause, ...</Description>
            <DataType>
              <Basic>String</Basic>
            </DataType>
          </Element>
          <Element>
            <Identifier>StepText</Identifier>
            <DisplayName>Step Text</DisplayName>
            <Description>The step as `labrun plan` writes it.</Description>
            <DataType>
              <Basic>String</Basic>
            </DataType>
          </Element>
          <Element>
            <Identifier>MachineSeconds</Identifier>
            <DisplayName>Machine Seconds</DisplayName>
            <Description>The run's machine time when it happened, in seconds.</Description>
            <DataType>
              <Basic>Real</Basic>
            </DataType>
          </Element>
          <Element>
            <Identifier>Prompt</Identifier>
            <DisplayName>Prompt</DisplayName>
            <Description>What the operator is asked to do; empty but for a prompt.</Description>
            <DataType>
              <Basic>String</Basic>
            </DataType>
          </Element>
        </Structure>
      </DataType>
    </IntermediateResponse>
    <DefinedExecutionErrors>
      <Identifier>InvalidProtocol</Identifier>
      <Identifier>UnknownProtocol</Identifier>
      <Identifier>RunStopped</Identifier>
      <Identifier>BenchUnavailable</Identifier>
    </DefinedExecutionErrors>
  </Command>
  <Command>
    <Identifier>AnswerOperator</Identifier>
    <DisplayName>Answer Operator</DisplayName>
    <Description>Says that the operator has done what the run waiting on them asked (a Progress of kind "prompt"), as Continue on the web page does; the run then goes on.</Description>
    <Observable>No</Observable>
    <Parameter>
      <Identifier>RunId</Identifier>
      <DisplayName>Run Id</DisplayName>
      <Description>The run whose prompt is answered: an answer is never given to a run it was not meant for.</Description>
      <DataType>
        <Constrained>
          <DataType>
            <Basic>String</Basic>
          </DataType>
          <Constraints>
            <MaximalLength>255</MaximalLength>
          </Constraints>
        </Constrained>
      </DataType>
    </Parameter>
    <DefinedExecutionErrors>
      <Identifier>NoPromptWaiting</Identifier>
    </DefinedExecutionErrors>
  </Command>
  <DefinedExecutionError>
    <Identifier>InvalidProtocol</Identifier>
    <DisplayName>Invalid Protocol</DisplayName>
    <Description>The protocol has errors, so it cannot run on this bench. The message lists each problem with its labrun code, line and column, as Check Protocol gives them.</Description>
  </DefinedExecutionError>
  <DefinedExecutionError>
    <Identifier>UnknownProtocol</Identifier>
    <DisplayName>Unknown Protocol</DisplayName>
    <Description>No protocol of that name is kept on the bench.</Description>
  </DefinedExecutionError>
  <DefinedExecutionError>
    <Identifier>RunStopped</Identifier>
    <DisplayName>Run Stopped</DisplayName>
    <Description>The run stopped before its end, safely: cancelled, or on a fault the bench or its camera reported (the message says which, with its labrun code). The run folder keeps the journal, and the run can be resumed from the web page or with `labrun resume`.</Description>
  </DefinedExecutionError>
  <DefinedExecutionError>
    <Identifier>BenchUnavailable</Identifier>
    <DisplayName>Bench Unavailable</DisplayName>
    <Description>The run could not start: the board did not answer, the run folder could not be made, or the server is stopping.</Description>
  </DefinedExecutionError>
  <DefinedExecutionError>
    <Identifier>NoPromptWaiting</Identifier>
    <DisplayName>No Prompt Waiting</DisplayName>
    <Description>That run is not waiting for the operator.</Description>
  </DefinedExecutionError>
  <Property>
    <Identifier>BenchState</Identifier>
    <DisplayName>Bench State</DisplayName>
    <Description>What the bench is doing: the run under way and its step, the operator prompt waiting, the centrifuge, and where each tube is. A new value comes with every step, prompt and answer.</Description>
    <Observable>Yes</Observable>
    <DataType>
      <Structure>
        <Element>
          <Identifier>RunId</Identifier>
          <DisplayName>Run Id</DisplayName>
          <Description>The run under way; empty when the bench is idle.</Description>
          <DataType>
            <Basic>String</Basic>
          </DataType>
        </Element>
        <Element>
          <Identifier>StepNumber</Identifier>
          <DisplayName>Step Number</DisplayName>
          <Description>The step under way, from 1; 0 when idle.</Description>
          <DataType>
            <Basic>Integer</Basic>
          </DataType>
        </Element>
        <Element>
          <Identifier>StepCount</Identifier>
          <DisplayName>Step Count</DisplayName>
          <Description>How many steps the run has; 0 when idle.</Description>
          <DataType>
            <Basic>Integer</Basic>
          </DataType>
        </Element>
        <Element>
          <Identifier>StepText</Identifier>
          <DisplayName>Step Text</DisplayName>
          <Description>The step under way as `labrun plan` writes it.</Description>
          <DataType>
            <Basic>String</Basic>
          </DataType>
        </Element>
        <Element>
          <Identifier>Prompt</Identifier>
          <DisplayName>Prompt</DisplayName>
          <Description>The operator prompt waiting; empty when none is.</Description>
          <DataType>
            <Basic>String</Basic>
          </DataType>
        </Element>
        <Element>
          <Identifier>Centrifuge</Identifier>
          <DisplayName>Centrifuge</DisplayName>
          <Description>"spinning" during a spin step, else "at rest".</Description>
          <DataType>
            <Constrained>
              <DataType>
                <Basic>String</Basic>
              </DataType>
              <Constraints>
                <Set>
                  <Value>spinning</Value>
                  <Value>at rest</Value>
                </Set>
              </Constraints>
            </Constrained>
          </DataType>
        </Element>
        <Element>
          <Identifier>Ledger</Identifier>
          <DisplayName>Ledger</DisplayName>
          <Description>Where the run under way (or the last one) has each tube.</Description>
          <DataType>
            <List>
              <DataType>
                <Structure>
                  <Element>
                    <Identifier>Tube</Identifier>
                    <DisplayName>Tube</DisplayName>
                    <Description>The tube's name in the protocol.</Description>
                    <DataType>
                      <Basic>String</Basic>
                    </DataType>
                  </Element>
                  <Element>
                    <Identifier>Location</Identifier>
                    <DisplayName>Location</DisplayName>
                    <Description>Where the ledger has it: a rack slot (rack.a1), a bucket (bucket 2), off the bench, or in the gripper.</Description>
                    <DataType>
                      <Basic>String</Basic>
                    </DataType>
                  </Element>
                  <Element>
                    <Identifier>InDoubt</Identifier>
                    <DisplayName>In Doubt</DisplayName>
                    <Description>Empty, or why the tube may be somewhere else (a move cut off midway); a person must say where it is before a resume.</Description>
                    <DataType>
                      <Basic>String</Basic>
                    </DataType>
                  </Element>
                </Structure>
              </DataType>
            </List>
          </DataType>
        </Element>
      </Structure>
    </DataType>
  </Property>
</Feature>
