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
      <!-- run errors: made by scripts/sila_codes.py -->
      <Identifier>BackendDisconnected</Identifier>
      <Identifier>BackendFault</Identifier>
      <Identifier>BackendRejected</Identifier>
      <Identifier>BackendTimeout</Identifier>
      <Identifier>CliMain</Identifier>
      <Identifier>CodegenGuard</Identifier>
      <Identifier>CodegenLineTooLong</Identifier>
      <Identifier>CodegenOutOfReach</Identifier>
      <Identifier>CodegenSpinSlices</Identifier>
      <Identifier>ExecBackend</Identifier>
      <Identifier>ExecCodegen</Identifier>
      <Identifier>ExecGuard</Identifier>
      <Identifier>ExecInterrupted</Identifier>
      <Identifier>ExecJournal</Identifier>
      <Identifier>ExecOperator</Identifier>
      <Identifier>ExecRotorStill</Identifier>
      <Identifier>ExecSpinPower</Identifier>
      <Identifier>ExecVision</Identifier>
      <Identifier>GuardKeepOut</Identifier>
      <Identifier>GuardLongDwell</Identifier>
      <Identifier>GuardOffDeadline</Identifier>
      <Identifier>GuardRelative</Identifier>
      <Identifier>GuardSoftLimit</Identifier>
      <Identifier>GuardUnknownPosition</Identifier>
      <Identifier>GuardUnreadable</Identifier>
      <Identifier>GuardUnsupported</Identifier>
      <Identifier>InputRead</Identifier>
      <Identifier>JournalBadRecord</Identifier>
      <Identifier>JournalEmpty</Identifier>
      <Identifier>JournalOrder</Identifier>
      <Identifier>JournalOtherProtocol</Identifier>
      <Identifier>JournalReadOnly</Identifier>
      <Identifier>JournalTorn</Identifier>
      <Identifier>JournalUnreadable</Identifier>
      <Identifier>JournalVersion</Identifier>
      <Identifier>MachineFieldType</Identifier>
      <Identifier>MachineKeepOut</Identifier>
      <Identifier>MachineLimits</Identifier>
      <Identifier>MachineMissingField</Identifier>
      <Identifier>MachinePort</Identifier>
      <Identifier>MachineReach</Identifier>
      <Identifier>MachineText</Identifier>
      <Identifier>MachineUnknown</Identifier>
      <Identifier>MachineUnknownField</Identifier>
      <Identifier>MachineValue</Identifier>
      <Identifier>MachineYaml</Identifier>
      <Identifier>PlanBucketOccupied</Identifier>
      <Identifier>PlanDuplicate</Identifier>
      <Identifier>PlanDuration</Identifier>
      <Identifier>PlanEmptySpin</Identifier>
      <Identifier>PlanEmptyStep</Identifier>
      <Identifier>PlanLeftInRotor</Identifier>
      <Identifier>PlanLoadedTwice</Identifier>
      <Identifier>PlanLookAlike</Identifier>
      <Identifier>PlanMessage</Identifier>
      <Identifier>PlanNeedsPause</Identifier>
      <Identifier>PlanNeverRuns</Identifier>
      <Identifier>PlanNoOpposite</Identifier>
      <Identifier>PlanNoSuchBucket</Identifier>
      <Identifier>PlanNotInCentrifuge</Identifier>
      <Identifier>PlanNotPlaced</Identifier>
      <Identifier>PlanOutOfReach</Identifier>
      <Identifier>PlanRotorFull</Identifier>
      <Identifier>PlanSlotOccupied</Identifier>
      <Identifier>PlanSpeed</Identifier>
      <Identifier>PlanTooLarge</Identifier>
      <Identifier>PlanUnbalanced</Identifier>
      <Identifier>PlanUnitKind</Identifier>
      <Identifier>PlanUnknownColor</Identifier>
      <Identifier>PlanUnknownLocation</Identifier>
      <Identifier>PlanUnknownName</Identifier>
      <Identifier>PlanUnknownTube</Identifier>
      <Identifier>PlanUnusedName</Identifier>
      <Identifier>PlanUnusedTube</Identifier>
      <Identifier>PlanVolume</Identifier>
      <Identifier>ProtocolProtocolrunner</Identifier>
      <Identifier>ResumeCodegen</Identifier>
      <Identifier>ResumeFinished</Identifier>
      <Identifier>ResumeInDoubt</Identifier>
      <Identifier>ResumeJournal</Identifier>
      <Identifier>ResumeNoBench</Identifier>
      <Identifier>ResumePlanChanged</Identifier>
      <Identifier>ResumeRebuild</Identifier>
      <Identifier>ResumeSettle</Identifier>
      <Identifier>RrfWithLineNumber</Identifier>
      <Identifier>ServerHttp</Identifier>
      <Identifier>SilaDiscovery</Identifier>
      <Identifier>SilaIdentity</Identifier>
      <Identifier>SilaListen</Identifier>
      <Identifier>SilaRuntime</Identifier>
      <Identifier>SilaTls</Identifier>
      <Identifier>SyntaxConfusable</Identifier>
      <Identifier>SyntaxControl</Identifier>
      <Identifier>SyntaxEncoding</Identifier>
      <Identifier>SyntaxEscape</Identifier>
      <Identifier>SyntaxInvisible</Identifier>
      <Identifier>SyntaxNonAscii</Identifier>
      <Identifier>SyntaxNumber</Identifier>
      <Identifier>SyntaxParse</Identifier>
      <Identifier>SyntaxTooDeep</Identifier>
      <Identifier>SyntaxTooLarge</Identifier>
      <Identifier>SyntaxTooLong</Identifier>
      <Identifier>SyntaxYaml</Identifier>
      <Identifier>SyntaxYamlKey</Identifier>
      <Identifier>SyntaxYamlValue</Identifier>
      <Identifier>TrialsBench</Identifier>
      <Identifier>TrialsMachine</Identifier>
      <Identifier>TrialsProtocol</Identifier>
      <Identifier>TrialsVision</Identifier>
      <Identifier>VisionBadPattern</Identifier>
      <Identifier>VisionLabels</Identifier>
      <Identifier>VisionLearn</Identifier>
      <Identifier>VisionMachineEdit</Identifier>
      <Identifier>VisionNotColor</Identifier>
      <Identifier>VisionOpencv</Identifier>
      <Identifier>VisionRotorFit</Identifier>
      <Identifier>VisionTooFewViews</Identifier>
      <Identifier>VisionUnreadable</Identifier>
      <Identifier>VisionWrite</Identifier>
      <Identifier>VisionWrongSize</Identifier>
      <Identifier>WebArchive</Identifier>
      <Identifier>WebBench</Identifier>
      <Identifier>WebBody</Identifier>
      <Identifier>WebBusy</Identifier>
      <Identifier>WebCancelled</Identifier>
      <Identifier>WebContentType</Identifier>
      <Identifier>WebFormat</Identifier>
      <Identifier>WebFrame</Identifier>
      <Identifier>WebJson</Identifier>
      <Identifier>WebListen</Identifier>
      <Identifier>WebMachine</Identifier>
      <Identifier>WebMethod</Identifier>
      <Identifier>WebNoPrompt</Identifier>
      <Identifier>WebNoProtocol</Identifier>
      <Identifier>WebNoRun</Identifier>
      <Identifier>WebNotFound</Identifier>
      <Identifier>WebNotRunning</Identifier>
      <Identifier>WebRead</Identifier>
      <Identifier>WebResumeBoard</Identifier>
      <Identifier>WebSave</Identifier>
      <Identifier>WebShuttingDown</Identifier>
      <Identifier>WebSlow</Identifier>
      <Identifier>WebThread</Identifier>
      <Identifier>WebToken</Identifier>
      <!-- run errors: end -->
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
  <!-- code errors: made by scripts/sila_codes.py -->
  <DefinedExecutionError>
    <Identifier>BackendDisconnected</Identifier>
    <DisplayName>labrun::backend::disconnected</DisplayName>
    <Description>The protocol was refused, or the run stopped, with the labrun diagnostic labrun::backend::disconnected; the message says what and where, as `labrun check` or the run's journal does.</Description>
  </DefinedExecutionError>
  <DefinedExecutionError>
    <Identifier>BackendFault</Identifier>
    <DisplayName>labrun::backend::fault</DisplayName>
    <Description>The protocol was refused, or the run stopped, with the labrun diagnostic labrun::backend::fault; the message says what and where, as `labrun check` or the run's journal does.</Description>
  </DefinedExecutionError>
  <DefinedExecutionError>
    <Identifier>BackendRejected</Identifier>
    <DisplayName>labrun::backend::rejected</DisplayName>
    <Description>The protocol was refused, or the run stopped, with the labrun diagnostic labrun::backend::rejected; the message says what and where, as `labrun check` or the run's journal does.</Description>
  </DefinedExecutionError>
  <DefinedExecutionError>
    <Identifier>BackendTimeout</Identifier>
    <DisplayName>labrun::backend::timeout</DisplayName>
    <Description>The protocol was refused, or the run stopped, with the labrun diagnostic labrun::backend::timeout; the message says what and where, as `labrun check` or the run's journal does.</Description>
  </DefinedExecutionError>
  <DefinedExecutionError>
    <Identifier>CliMain</Identifier>
    <DisplayName>labrun::cli::main</DisplayName>
    <Description>The protocol was refused, or the run stopped, with the labrun diagnostic labrun::cli::main; the message says what and where, as `labrun check` or the run's journal does.</Description>
  </DefinedExecutionError>
  <DefinedExecutionError>
    <Identifier>CodegenGuard</Identifier>
    <DisplayName>labrun::codegen::guard</DisplayName>
    <Description>The protocol was refused, or the run stopped, with the labrun diagnostic labrun::codegen::guard; the message says what and where, as `labrun check` or the run's journal does.</Description>
  </DefinedExecutionError>
  <DefinedExecutionError>
    <Identifier>CodegenLineTooLong</Identifier>
    <DisplayName>labrun::codegen::line_too_long</DisplayName>
    <Description>The protocol was refused, or the run stopped, with the labrun diagnostic labrun::codegen::line_too_long; the message says what and where, as `labrun check` or the run's journal does.</Description>
  </DefinedExecutionError>
  <DefinedExecutionError>
    <Identifier>CodegenOutOfReach</Identifier>
    <DisplayName>labrun::codegen::out_of_reach</DisplayName>
    <Description>The protocol was refused, or the run stopped, with the labrun diagnostic labrun::codegen::out_of_reach; the message says what and where, as `labrun check` or the run's journal does.</Description>
  </DefinedExecutionError>
  <DefinedExecutionError>
    <Identifier>CodegenSpinSlices</Identifier>
    <DisplayName>labrun::codegen::spin_slices</DisplayName>
    <Description>The protocol was refused, or the run stopped, with the labrun diagnostic labrun::codegen::spin_slices; the message says what and where, as `labrun check` or the run's journal does.</Description>
  </DefinedExecutionError>
  <DefinedExecutionError>
    <Identifier>ExecBackend</Identifier>
    <DisplayName>labrun::exec::backend</DisplayName>
    <Description>The protocol was refused, or the run stopped, with the labrun diagnostic labrun::exec::backend; the message says what and where, as `labrun check` or the run's journal does.</Description>
  </DefinedExecutionError>
  <DefinedExecutionError>
    <Identifier>ExecCodegen</Identifier>
    <DisplayName>labrun::exec::codegen</DisplayName>
    <Description>The protocol was refused, or the run stopped, with the labrun diagnostic labrun::exec::codegen; the message says what and where, as `labrun check` or the run's journal does.</Description>
  </DefinedExecutionError>
  <DefinedExecutionError>
    <Identifier>ExecGuard</Identifier>
    <DisplayName>labrun::exec::guard</DisplayName>
    <Description>The protocol was refused, or the run stopped, with the labrun diagnostic labrun::exec::guard; the message says what and where, as `labrun check` or the run's journal does.</Description>
  </DefinedExecutionError>
  <DefinedExecutionError>
    <Identifier>ExecInterrupted</Identifier>
    <DisplayName>labrun::exec::interrupted</DisplayName>
    <Description>The protocol was refused, or the run stopped, with the labrun diagnostic labrun::exec::interrupted; the message says what and where, as `labrun check` or the run's journal does.</Description>
  </DefinedExecutionError>
  <DefinedExecutionError>
    <Identifier>ExecJournal</Identifier>
    <DisplayName>labrun::exec::journal</DisplayName>
    <Description>The protocol was refused, or the run stopped, with the labrun diagnostic labrun::exec::journal; the message says what and where, as `labrun check` or the run's journal does.</Description>
  </DefinedExecutionError>
  <DefinedExecutionError>
    <Identifier>ExecOperator</Identifier>
    <DisplayName>labrun::exec::operator</DisplayName>
    <Description>The protocol was refused, or the run stopped, with the labrun diagnostic labrun::exec::operator; the message says what and where, as `labrun check` or the run's journal does.</Description>
  </DefinedExecutionError>
  <DefinedExecutionError>
    <Identifier>ExecRotorStill</Identifier>
    <DisplayName>labrun::exec::rotor_still</DisplayName>
    <Description>The protocol was refused, or the run stopped, with the labrun diagnostic labrun::exec::rotor_still; the message says what and where, as `labrun check` or the run's journal does.</Description>
  </DefinedExecutionError>
  <DefinedExecutionError>
    <Identifier>ExecSpinPower</Identifier>
    <DisplayName>labrun::exec::spin_power</DisplayName>
    <Description>The protocol was refused, or the run stopped, with the labrun diagnostic labrun::exec::spin_power; the message says what and where, as `labrun check` or the run's journal does.</Description>
  </DefinedExecutionError>
  <DefinedExecutionError>
    <Identifier>ExecVision</Identifier>
    <DisplayName>labrun::exec::vision</DisplayName>
    <Description>The protocol was refused, or the run stopped, with the labrun diagnostic labrun::exec::vision; the message says what and where, as `labrun check` or the run's journal does.</Description>
  </DefinedExecutionError>
  <DefinedExecutionError>
    <Identifier>GuardKeepOut</Identifier>
    <DisplayName>labrun::guard::keep_out</DisplayName>
    <Description>The protocol was refused, or the run stopped, with the labrun diagnostic labrun::guard::keep_out; the message says what and where, as `labrun check` or the run's journal does.</Description>
  </DefinedExecutionError>
  <DefinedExecutionError>
    <Identifier>GuardLongDwell</Identifier>
    <DisplayName>labrun::guard::long_dwell</DisplayName>
    <Description>The protocol was refused, or the run stopped, with the labrun diagnostic labrun::guard::long_dwell; the message says what and where, as `labrun check` or the run's journal does.</Description>
  </DefinedExecutionError>
  <DefinedExecutionError>
    <Identifier>GuardOffDeadline</Identifier>
    <DisplayName>labrun::guard::off_deadline</DisplayName>
    <Description>The protocol was refused, or the run stopped, with the labrun diagnostic labrun::guard::off_deadline; the message says what and where, as `labrun check` or the run's journal does.</Description>
  </DefinedExecutionError>
  <DefinedExecutionError>
    <Identifier>GuardRelative</Identifier>
    <DisplayName>labrun::guard::relative</DisplayName>
    <Description>The protocol was refused, or the run stopped, with the labrun diagnostic labrun::guard::relative; the message says what and where, as `labrun check` or the run's journal does.</Description>
  </DefinedExecutionError>
  <DefinedExecutionError>
    <Identifier>GuardSoftLimit</Identifier>
    <DisplayName>labrun::guard::soft_limit</DisplayName>
    <Description>The protocol was refused, or the run stopped, with the labrun diagnostic labrun::guard::soft_limit; the message says what and where, as `labrun check` or the run's journal does.</Description>
  </DefinedExecutionError>
  <DefinedExecutionError>
    <Identifier>GuardUnknownPosition</Identifier>
    <DisplayName>labrun::guard::unknown_position</DisplayName>
    <Description>The protocol was refused, or the run stopped, with the labrun diagnostic labrun::guard::unknown_position; the message says what and where, as `labrun check` or the run's journal does.</Description>
  </DefinedExecutionError>
  <DefinedExecutionError>
    <Identifier>GuardUnreadable</Identifier>
    <DisplayName>labrun::guard::unreadable</DisplayName>
    <Description>The protocol was refused, or the run stopped, with the labrun diagnostic labrun::guard::unreadable; the message says what and where, as `labrun check` or the run's journal does.</Description>
  </DefinedExecutionError>
  <DefinedExecutionError>
    <Identifier>GuardUnsupported</Identifier>
    <DisplayName>labrun::guard::unsupported</DisplayName>
    <Description>The protocol was refused, or the run stopped, with the labrun diagnostic labrun::guard::unsupported; the message says what and where, as `labrun check` or the run's journal does.</Description>
  </DefinedExecutionError>
  <DefinedExecutionError>
    <Identifier>InputRead</Identifier>
    <DisplayName>labrun::input::read</DisplayName>
    <Description>The protocol was refused, or the run stopped, with the labrun diagnostic labrun::input::read; the message says what and where, as `labrun check` or the run's journal does.</Description>
  </DefinedExecutionError>
  <DefinedExecutionError>
    <Identifier>JournalBadRecord</Identifier>
    <DisplayName>labrun::journal::bad_record</DisplayName>
    <Description>The protocol was refused, or the run stopped, with the labrun diagnostic labrun::journal::bad_record; the message says what and where, as `labrun check` or the run's journal does.</Description>
  </DefinedExecutionError>
  <DefinedExecutionError>
    <Identifier>JournalEmpty</Identifier>
    <DisplayName>labrun::journal::empty</DisplayName>
    <Description>The protocol was refused, or the run stopped, with the labrun diagnostic labrun::journal::empty; the message says what and where, as `labrun check` or the run's journal does.</Description>
  </DefinedExecutionError>
  <DefinedExecutionError>
    <Identifier>JournalOrder</Identifier>
    <DisplayName>labrun::journal::order</DisplayName>
    <Description>The protocol was refused, or the run stopped, with the labrun diagnostic labrun::journal::order; the message says what and where, as `labrun check` or the run's journal does.</Description>
  </DefinedExecutionError>
  <DefinedExecutionError>
    <Identifier>JournalOtherProtocol</Identifier>
    <DisplayName>labrun::journal::other_protocol</DisplayName>
    <Description>The protocol was refused, or the run stopped, with the labrun diagnostic labrun::journal::other_protocol; the message says what and where, as `labrun check` or the run's journal does.</Description>
  </DefinedExecutionError>
  <DefinedExecutionError>
    <Identifier>JournalReadOnly</Identifier>
    <DisplayName>labrun::journal::read_only</DisplayName>
    <Description>The protocol was refused, or the run stopped, with the labrun diagnostic labrun::journal::read_only; the message says what and where, as `labrun check` or the run's journal does.</Description>
  </DefinedExecutionError>
  <DefinedExecutionError>
    <Identifier>JournalTorn</Identifier>
    <DisplayName>labrun::journal::torn</DisplayName>
    <Description>The protocol was refused, or the run stopped, with the labrun diagnostic labrun::journal::torn; the message says what and where, as `labrun check` or the run's journal does.</Description>
  </DefinedExecutionError>
  <DefinedExecutionError>
    <Identifier>JournalUnreadable</Identifier>
    <DisplayName>labrun::journal::unreadable</DisplayName>
    <Description>The protocol was refused, or the run stopped, with the labrun diagnostic labrun::journal::unreadable; the message says what and where, as `labrun check` or the run's journal does.</Description>
  </DefinedExecutionError>
  <DefinedExecutionError>
    <Identifier>JournalVersion</Identifier>
    <DisplayName>labrun::journal::version</DisplayName>
    <Description>The protocol was refused, or the run stopped, with the labrun diagnostic labrun::journal::version; the message says what and where, as `labrun check` or the run's journal does.</Description>
  </DefinedExecutionError>
  <DefinedExecutionError>
    <Identifier>MachineFieldType</Identifier>
    <DisplayName>labrun::machine::field_type</DisplayName>
    <Description>The protocol was refused, or the run stopped, with the labrun diagnostic labrun::machine::field_type; the message says what and where, as `labrun check` or the run's journal does.</Description>
  </DefinedExecutionError>
  <DefinedExecutionError>
    <Identifier>MachineKeepOut</Identifier>
    <DisplayName>labrun::machine::keep_out</DisplayName>
    <Description>The protocol was refused, or the run stopped, with the labrun diagnostic labrun::machine::keep_out; the message says what and where, as `labrun check` or the run's journal does.</Description>
  </DefinedExecutionError>
  <DefinedExecutionError>
    <Identifier>MachineLimits</Identifier>
    <DisplayName>labrun::machine::limits</DisplayName>
    <Description>The protocol was refused, or the run stopped, with the labrun diagnostic labrun::machine::limits; the message says what and where, as `labrun check` or the run's journal does.</Description>
  </DefinedExecutionError>
  <DefinedExecutionError>
    <Identifier>MachineMissingField</Identifier>
    <DisplayName>labrun::machine::missing_field</DisplayName>
    <Description>The protocol was refused, or the run stopped, with the labrun diagnostic labrun::machine::missing_field; the message says what and where, as `labrun check` or the run's journal does.</Description>
  </DefinedExecutionError>
  <DefinedExecutionError>
    <Identifier>MachinePort</Identifier>
    <DisplayName>labrun::machine::port</DisplayName>
    <Description>The protocol was refused, or the run stopped, with the labrun diagnostic labrun::machine::port; the message says what and where, as `labrun check` or the run's journal does.</Description>
  </DefinedExecutionError>
  <DefinedExecutionError>
    <Identifier>MachineReach</Identifier>
    <DisplayName>labrun::machine::reach</DisplayName>
    <Description>The protocol was refused, or the run stopped, with the labrun diagnostic labrun::machine::reach; the message says what and where, as `labrun check` or the run's journal does.</Description>
  </DefinedExecutionError>
  <DefinedExecutionError>
    <Identifier>MachineText</Identifier>
    <DisplayName>labrun::machine::text</DisplayName>
    <Description>The protocol was refused, or the run stopped, with the labrun diagnostic labrun::machine::text; the message says what and where, as `labrun check` or the run's journal does.</Description>
  </DefinedExecutionError>
  <DefinedExecutionError>
    <Identifier>MachineUnknown</Identifier>
    <DisplayName>labrun::machine::unknown</DisplayName>
    <Description>The protocol was refused, or the run stopped, with the labrun diagnostic labrun::machine::unknown; the message says what and where, as `labrun check` or the run's journal does.</Description>
  </DefinedExecutionError>
  <DefinedExecutionError>
    <Identifier>MachineUnknownField</Identifier>
    <DisplayName>labrun::machine::unknown_field</DisplayName>
    <Description>The protocol was refused, or the run stopped, with the labrun diagnostic labrun::machine::unknown_field; the message says what and where, as `labrun check` or the run's journal does.</Description>
  </DefinedExecutionError>
  <DefinedExecutionError>
    <Identifier>MachineValue</Identifier>
    <DisplayName>labrun::machine::value</DisplayName>
    <Description>The protocol was refused, or the run stopped, with the labrun diagnostic labrun::machine::value; the message says what and where, as `labrun check` or the run's journal does.</Description>
  </DefinedExecutionError>
  <DefinedExecutionError>
    <Identifier>MachineYaml</Identifier>
    <DisplayName>labrun::machine::yaml</DisplayName>
    <Description>The protocol was refused, or the run stopped, with the labrun diagnostic labrun::machine::yaml; the message says what and where, as `labrun check` or the run's journal does.</Description>
  </DefinedExecutionError>
  <DefinedExecutionError>
    <Identifier>PlanBucketOccupied</Identifier>
    <DisplayName>labrun::plan::bucket_occupied</DisplayName>
    <Description>The protocol was refused, or the run stopped, with the labrun diagnostic labrun::plan::bucket_occupied; the message says what and where, as `labrun check` or the run's journal does.</Description>
  </DefinedExecutionError>
  <DefinedExecutionError>
    <Identifier>PlanDuplicate</Identifier>
    <DisplayName>labrun::plan::duplicate</DisplayName>
    <Description>The protocol was refused, or the run stopped, with the labrun diagnostic labrun::plan::duplicate; the message says what and where, as `labrun check` or the run's journal does.</Description>
  </DefinedExecutionError>
  <DefinedExecutionError>
    <Identifier>PlanDuration</Identifier>
    <DisplayName>labrun::plan::duration</DisplayName>
    <Description>The protocol was refused, or the run stopped, with the labrun diagnostic labrun::plan::duration; the message says what and where, as `labrun check` or the run's journal does.</Description>
  </DefinedExecutionError>
  <DefinedExecutionError>
    <Identifier>PlanEmptySpin</Identifier>
    <DisplayName>labrun::plan::empty_spin</DisplayName>
    <Description>The protocol was refused, or the run stopped, with the labrun diagnostic labrun::plan::empty_spin; the message says what and where, as `labrun check` or the run's journal does.</Description>
  </DefinedExecutionError>
  <DefinedExecutionError>
    <Identifier>PlanEmptyStep</Identifier>
    <DisplayName>labrun::plan::empty_step</DisplayName>
    <Description>The protocol was refused, or the run stopped, with the labrun diagnostic labrun::plan::empty_step; the message says what and where, as `labrun check` or the run's journal does.</Description>
  </DefinedExecutionError>
  <DefinedExecutionError>
    <Identifier>PlanLeftInRotor</Identifier>
    <DisplayName>labrun::plan::left_in_rotor</DisplayName>
    <Description>The protocol was refused, or the run stopped, with the labrun diagnostic labrun::plan::left_in_rotor; the message says what and where, as `labrun check` or the run's journal does.</Description>
  </DefinedExecutionError>
  <DefinedExecutionError>
    <Identifier>PlanLoadedTwice</Identifier>
    <DisplayName>labrun::plan::loaded_twice</DisplayName>
    <Description>The protocol was refused, or the run stopped, with the labrun diagnostic labrun::plan::loaded_twice; the message says what and where, as `labrun check` or the run's journal does.</Description>
  </DefinedExecutionError>
  <DefinedExecutionError>
    <Identifier>PlanLookAlike</Identifier>
    <DisplayName>labrun::plan::look_alike</DisplayName>
    <Description>The protocol was refused, or the run stopped, with the labrun diagnostic labrun::plan::look_alike; the message says what and where, as `labrun check` or the run's journal does.</Description>
  </DefinedExecutionError>
  <DefinedExecutionError>
    <Identifier>PlanMessage</Identifier>
    <DisplayName>labrun::plan::message</DisplayName>
    <Description>The protocol was refused, or the run stopped, with the labrun diagnostic labrun::plan::message; the message says what and where, as `labrun check` or the run's journal does.</Description>
  </DefinedExecutionError>
  <DefinedExecutionError>
    <Identifier>PlanNeedsPause</Identifier>
    <DisplayName>labrun::plan::needs_pause</DisplayName>
    <Description>The protocol was refused, or the run stopped, with the labrun diagnostic labrun::plan::needs_pause; the message says what and where, as `labrun check` or the run's journal does.</Description>
  </DefinedExecutionError>
  <DefinedExecutionError>
    <Identifier>PlanNeverRuns</Identifier>
    <DisplayName>labrun::plan::never_runs</DisplayName>
    <Description>The protocol was refused, or the run stopped, with the labrun diagnostic labrun::plan::never_runs; the message says what and where, as `labrun check` or the run's journal does.</Description>
  </DefinedExecutionError>
  <DefinedExecutionError>
    <Identifier>PlanNoOpposite</Identifier>
    <DisplayName>labrun::plan::no_opposite</DisplayName>
    <Description>The protocol was refused, or the run stopped, with the labrun diagnostic labrun::plan::no_opposite; the message says what and where, as `labrun check` or the run's journal does.</Description>
  </DefinedExecutionError>
  <DefinedExecutionError>
    <Identifier>PlanNoSuchBucket</Identifier>
    <DisplayName>labrun::plan::no_such_bucket</DisplayName>
    <Description>The protocol was refused, or the run stopped, with the labrun diagnostic labrun::plan::no_such_bucket; the message says what and where, as `labrun check` or the run's journal does.</Description>
  </DefinedExecutionError>
  <DefinedExecutionError>
    <Identifier>PlanNotInCentrifuge</Identifier>
    <DisplayName>labrun::plan::not_in_centrifuge</DisplayName>
    <Description>The protocol was refused, or the run stopped, with the labrun diagnostic labrun::plan::not_in_centrifuge; the message says what and where, as `labrun check` or the run's journal does.</Description>
  </DefinedExecutionError>
  <DefinedExecutionError>
    <Identifier>PlanNotPlaced</Identifier>
    <DisplayName>labrun::plan::not_placed</DisplayName>
    <Description>The protocol was refused, or the run stopped, with the labrun diagnostic labrun::plan::not_placed; the message says what and where, as `labrun check` or the run's journal does.</Description>
  </DefinedExecutionError>
  <DefinedExecutionError>
    <Identifier>PlanOutOfReach</Identifier>
    <DisplayName>labrun::plan::out_of_reach</DisplayName>
    <Description>The protocol was refused, or the run stopped, with the labrun diagnostic labrun::plan::out_of_reach; the message says what and where, as `labrun check` or the run's journal does.</Description>
  </DefinedExecutionError>
  <DefinedExecutionError>
    <Identifier>PlanRotorFull</Identifier>
    <DisplayName>labrun::plan::rotor_full</DisplayName>
    <Description>The protocol was refused, or the run stopped, with the labrun diagnostic labrun::plan::rotor_full; the message says what and where, as `labrun check` or the run's journal does.</Description>
  </DefinedExecutionError>
  <DefinedExecutionError>
    <Identifier>PlanSlotOccupied</Identifier>
    <DisplayName>labrun::plan::slot_occupied</DisplayName>
    <Description>The protocol was refused, or the run stopped, with the labrun diagnostic labrun::plan::slot_occupied; the message says what and where, as `labrun check` or the run's journal does.</Description>
  </DefinedExecutionError>
  <DefinedExecutionError>
    <Identifier>PlanSpeed</Identifier>
    <DisplayName>labrun::plan::speed</DisplayName>
    <Description>The protocol was refused, or the run stopped, with the labrun diagnostic labrun::plan::speed; the message says what and where, as `labrun check` or the run's journal does.</Description>
  </DefinedExecutionError>
  <DefinedExecutionError>
    <Identifier>PlanTooLarge</Identifier>
    <DisplayName>labrun::plan::too_large</DisplayName>
    <Description>The protocol was refused, or the run stopped, with the labrun diagnostic labrun::plan::too_large; the message says what and where, as `labrun check` or the run's journal does.</Description>
  </DefinedExecutionError>
  <DefinedExecutionError>
    <Identifier>PlanUnbalanced</Identifier>
    <DisplayName>labrun::plan::unbalanced</DisplayName>
    <Description>The protocol was refused, or the run stopped, with the labrun diagnostic labrun::plan::unbalanced; the message says what and where, as `labrun check` or the run's journal does.</Description>
  </DefinedExecutionError>
  <DefinedExecutionError>
    <Identifier>PlanUnitKind</Identifier>
    <DisplayName>labrun::plan::unit_kind</DisplayName>
    <Description>The protocol was refused, or the run stopped, with the labrun diagnostic labrun::plan::unit_kind; the message says what and where, as `labrun check` or the run's journal does.</Description>
  </DefinedExecutionError>
  <DefinedExecutionError>
    <Identifier>PlanUnknownColor</Identifier>
    <DisplayName>labrun::plan::unknown_color</DisplayName>
    <Description>The protocol was refused, or the run stopped, with the labrun diagnostic labrun::plan::unknown_color; the message says what and where, as `labrun check` or the run's journal does.</Description>
  </DefinedExecutionError>
  <DefinedExecutionError>
    <Identifier>PlanUnknownLocation</Identifier>
    <DisplayName>labrun::plan::unknown_location</DisplayName>
    <Description>The protocol was refused, or the run stopped, with the labrun diagnostic labrun::plan::unknown_location; the message says what and where, as `labrun check` or the run's journal does.</Description>
  </DefinedExecutionError>
  <DefinedExecutionError>
    <Identifier>PlanUnknownName</Identifier>
    <DisplayName>labrun::plan::unknown_name</DisplayName>
    <Description>The protocol was refused, or the run stopped, with the labrun diagnostic labrun::plan::unknown_name; the message says what and where, as `labrun check` or the run's journal does.</Description>
  </DefinedExecutionError>
  <DefinedExecutionError>
    <Identifier>PlanUnknownTube</Identifier>
    <DisplayName>labrun::plan::unknown_tube</DisplayName>
    <Description>The protocol was refused, or the run stopped, with the labrun diagnostic labrun::plan::unknown_tube; the message says what and where, as `labrun check` or the run's journal does.</Description>
  </DefinedExecutionError>
  <DefinedExecutionError>
    <Identifier>PlanUnusedName</Identifier>
    <DisplayName>labrun::plan::unused_name</DisplayName>
    <Description>The protocol was refused, or the run stopped, with the labrun diagnostic labrun::plan::unused_name; the message says what and where, as `labrun check` or the run's journal does.</Description>
  </DefinedExecutionError>
  <DefinedExecutionError>
    <Identifier>PlanUnusedTube</Identifier>
    <DisplayName>labrun::plan::unused_tube</DisplayName>
    <Description>The protocol was refused, or the run stopped, with the labrun diagnostic labrun::plan::unused_tube; the message says what and where, as `labrun check` or the run's journal does.</Description>
  </DefinedExecutionError>
  <DefinedExecutionError>
    <Identifier>PlanVolume</Identifier>
    <DisplayName>labrun::plan::volume</DisplayName>
    <Description>The protocol was refused, or the run stopped, with the labrun diagnostic labrun::plan::volume; the message says what and where, as `labrun check` or the run's journal does.</Description>
  </DefinedExecutionError>
  <DefinedExecutionError>
    <Identifier>ProtocolProtocolrunner</Identifier>
    <DisplayName>labrun::protocol::protocolrunner</DisplayName>
    <Description>The protocol was refused, or the run stopped, with the labrun diagnostic labrun::protocol::protocolrunner; the message says what and where, as `labrun check` or the run's journal does.</Description>
  </DefinedExecutionError>
  <DefinedExecutionError>
    <Identifier>ResumeCodegen</Identifier>
    <DisplayName>labrun::resume::codegen</DisplayName>
    <Description>The protocol was refused, or the run stopped, with the labrun diagnostic labrun::resume::codegen; the message says what and where, as `labrun check` or the run's journal does.</Description>
  </DefinedExecutionError>
  <DefinedExecutionError>
    <Identifier>ResumeFinished</Identifier>
    <DisplayName>labrun::resume::finished</DisplayName>
    <Description>The protocol was refused, or the run stopped, with the labrun diagnostic labrun::resume::finished; the message says what and where, as `labrun check` or the run's journal does.</Description>
  </DefinedExecutionError>
  <DefinedExecutionError>
    <Identifier>ResumeInDoubt</Identifier>
    <DisplayName>labrun::resume::in_doubt</DisplayName>
    <Description>The protocol was refused, or the run stopped, with the labrun diagnostic labrun::resume::in_doubt; the message says what and where, as `labrun check` or the run's journal does.</Description>
  </DefinedExecutionError>
  <DefinedExecutionError>
    <Identifier>ResumeJournal</Identifier>
    <DisplayName>labrun::resume::journal</DisplayName>
    <Description>The protocol was refused, or the run stopped, with the labrun diagnostic labrun::resume::journal; the message says what and where, as `labrun check` or the run's journal does.</Description>
  </DefinedExecutionError>
  <DefinedExecutionError>
    <Identifier>ResumeNoBench</Identifier>
    <DisplayName>labrun::resume::no_bench</DisplayName>
    <Description>The protocol was refused, or the run stopped, with the labrun diagnostic labrun::resume::no_bench; the message says what and where, as `labrun check` or the run's journal does.</Description>
  </DefinedExecutionError>
  <DefinedExecutionError>
    <Identifier>ResumePlanChanged</Identifier>
    <DisplayName>labrun::resume::plan_changed</DisplayName>
    <Description>The protocol was refused, or the run stopped, with the labrun diagnostic labrun::resume::plan_changed; the message says what and where, as `labrun check` or the run's journal does.</Description>
  </DefinedExecutionError>
  <DefinedExecutionError>
    <Identifier>ResumeRebuild</Identifier>
    <DisplayName>labrun::resume::rebuild</DisplayName>
    <Description>The protocol was refused, or the run stopped, with the labrun diagnostic labrun::resume::rebuild; the message says what and where, as `labrun check` or the run's journal does.</Description>
  </DefinedExecutionError>
  <DefinedExecutionError>
    <Identifier>ResumeSettle</Identifier>
    <DisplayName>labrun::resume::settle</DisplayName>
    <Description>The protocol was refused, or the run stopped, with the labrun diagnostic labrun::resume::settle; the message says what and where, as `labrun check` or the run's journal does.</Description>
  </DefinedExecutionError>
  <DefinedExecutionError>
    <Identifier>RrfWithLineNumber</Identifier>
    <DisplayName>labrun::rrf::with_line_number</DisplayName>
    <Description>The protocol was refused, or the run stopped, with the labrun diagnostic labrun::rrf::with_line_number; the message says what and where, as `labrun check` or the run's journal does.</Description>
  </DefinedExecutionError>
  <DefinedExecutionError>
    <Identifier>ServerHttp</Identifier>
    <DisplayName>labrun::server::http</DisplayName>
    <Description>The protocol was refused, or the run stopped, with the labrun diagnostic labrun::server::http; the message says what and where, as `labrun check` or the run's journal does.</Description>
  </DefinedExecutionError>
  <DefinedExecutionError>
    <Identifier>SilaDiscovery</Identifier>
    <DisplayName>labrun::sila::discovery</DisplayName>
    <Description>The protocol was refused, or the run stopped, with the labrun diagnostic labrun::sila::discovery; the message says what and where, as `labrun check` or the run's journal does.</Description>
  </DefinedExecutionError>
  <DefinedExecutionError>
    <Identifier>SilaIdentity</Identifier>
    <DisplayName>labrun::sila::identity</DisplayName>
    <Description>The protocol was refused, or the run stopped, with the labrun diagnostic labrun::sila::identity; the message says what and where, as `labrun check` or the run's journal does.</Description>
  </DefinedExecutionError>
  <DefinedExecutionError>
    <Identifier>SilaListen</Identifier>
    <DisplayName>labrun::sila::listen</DisplayName>
    <Description>The protocol was refused, or the run stopped, with the labrun diagnostic labrun::sila::listen; the message says what and where, as `labrun check` or the run's journal does.</Description>
  </DefinedExecutionError>
  <DefinedExecutionError>
    <Identifier>SilaRuntime</Identifier>
    <DisplayName>labrun::sila::runtime</DisplayName>
    <Description>The protocol was refused, or the run stopped, with the labrun diagnostic labrun::sila::runtime; the message says what and where, as `labrun check` or the run's journal does.</Description>
  </DefinedExecutionError>
  <DefinedExecutionError>
    <Identifier>SilaTls</Identifier>
    <DisplayName>labrun::sila::tls</DisplayName>
    <Description>The protocol was refused, or the run stopped, with the labrun diagnostic labrun::sila::tls; the message says what and where, as `labrun check` or the run's journal does.</Description>
  </DefinedExecutionError>
  <DefinedExecutionError>
    <Identifier>SyntaxConfusable</Identifier>
    <DisplayName>labrun::syntax::confusable</DisplayName>
    <Description>The protocol was refused, or the run stopped, with the labrun diagnostic labrun::syntax::confusable; the message says what and where, as `labrun check` or the run's journal does.</Description>
  </DefinedExecutionError>
  <DefinedExecutionError>
    <Identifier>SyntaxControl</Identifier>
    <DisplayName>labrun::syntax::control</DisplayName>
    <Description>The protocol was refused, or the run stopped, with the labrun diagnostic labrun::syntax::control; the message says what and where, as `labrun check` or the run's journal does.</Description>
  </DefinedExecutionError>
  <DefinedExecutionError>
    <Identifier>SyntaxEncoding</Identifier>
    <DisplayName>labrun::syntax::encoding</DisplayName>
    <Description>The protocol was refused, or the run stopped, with the labrun diagnostic labrun::syntax::encoding; the message says what and where, as `labrun check` or the run's journal does.</Description>
  </DefinedExecutionError>
  <DefinedExecutionError>
    <Identifier>SyntaxEscape</Identifier>
    <DisplayName>labrun::syntax::escape</DisplayName>
    <Description>The protocol was refused, or the run stopped, with the labrun diagnostic labrun::syntax::escape; the message says what and where, as `labrun check` or the run's journal does.</Description>
  </DefinedExecutionError>
  <DefinedExecutionError>
    <Identifier>SyntaxInvisible</Identifier>
    <DisplayName>labrun::syntax::invisible</DisplayName>
    <Description>The protocol was refused, or the run stopped, with the labrun diagnostic labrun::syntax::invisible; the message says what and where, as `labrun check` or the run's journal does.</Description>
  </DefinedExecutionError>
  <DefinedExecutionError>
    <Identifier>SyntaxNonAscii</Identifier>
    <DisplayName>labrun::syntax::non_ascii</DisplayName>
    <Description>The protocol was refused, or the run stopped, with the labrun diagnostic labrun::syntax::non_ascii; the message says what and where, as `labrun check` or the run's journal does.</Description>
  </DefinedExecutionError>
  <DefinedExecutionError>
    <Identifier>SyntaxNumber</Identifier>
    <DisplayName>labrun::syntax::number</DisplayName>
    <Description>The protocol was refused, or the run stopped, with the labrun diagnostic labrun::syntax::number; the message says what and where, as `labrun check` or the run's journal does.</Description>
  </DefinedExecutionError>
  <DefinedExecutionError>
    <Identifier>SyntaxParse</Identifier>
    <DisplayName>labrun::syntax::parse</DisplayName>
    <Description>The protocol was refused, or the run stopped, with the labrun diagnostic labrun::syntax::parse; the message says what and where, as `labrun check` or the run's journal does.</Description>
  </DefinedExecutionError>
  <DefinedExecutionError>
    <Identifier>SyntaxTooDeep</Identifier>
    <DisplayName>labrun::syntax::too_deep</DisplayName>
    <Description>The protocol was refused, or the run stopped, with the labrun diagnostic labrun::syntax::too_deep; the message says what and where, as `labrun check` or the run's journal does.</Description>
  </DefinedExecutionError>
  <DefinedExecutionError>
    <Identifier>SyntaxTooLarge</Identifier>
    <DisplayName>labrun::syntax::too_large</DisplayName>
    <Description>The protocol was refused, or the run stopped, with the labrun diagnostic labrun::syntax::too_large; the message says what and where, as `labrun check` or the run's journal does.</Description>
  </DefinedExecutionError>
  <DefinedExecutionError>
    <Identifier>SyntaxTooLong</Identifier>
    <DisplayName>labrun::syntax::too_long</DisplayName>
    <Description>The protocol was refused, or the run stopped, with the labrun diagnostic labrun::syntax::too_long; the message says what and where, as `labrun check` or the run's journal does.</Description>
  </DefinedExecutionError>
  <DefinedExecutionError>
    <Identifier>SyntaxYaml</Identifier>
    <DisplayName>labrun::syntax::yaml</DisplayName>
    <Description>The protocol was refused, or the run stopped, with the labrun diagnostic labrun::syntax::yaml; the message says what and where, as `labrun check` or the run's journal does.</Description>
  </DefinedExecutionError>
  <DefinedExecutionError>
    <Identifier>SyntaxYamlKey</Identifier>
    <DisplayName>labrun::syntax::yaml_key</DisplayName>
    <Description>The protocol was refused, or the run stopped, with the labrun diagnostic labrun::syntax::yaml_key; the message says what and where, as `labrun check` or the run's journal does.</Description>
  </DefinedExecutionError>
  <DefinedExecutionError>
    <Identifier>SyntaxYamlValue</Identifier>
    <DisplayName>labrun::syntax::yaml_value</DisplayName>
    <Description>The protocol was refused, or the run stopped, with the labrun diagnostic labrun::syntax::yaml_value; the message says what and where, as `labrun check` or the run's journal does.</Description>
  </DefinedExecutionError>
  <DefinedExecutionError>
    <Identifier>TrialsBench</Identifier>
    <DisplayName>labrun::trials::bench</DisplayName>
    <Description>The protocol was refused, or the run stopped, with the labrun diagnostic labrun::trials::bench; the message says what and where, as `labrun check` or the run's journal does.</Description>
  </DefinedExecutionError>
  <DefinedExecutionError>
    <Identifier>TrialsMachine</Identifier>
    <DisplayName>labrun::trials::machine</DisplayName>
    <Description>The protocol was refused, or the run stopped, with the labrun diagnostic labrun::trials::machine; the message says what and where, as `labrun check` or the run's journal does.</Description>
  </DefinedExecutionError>
  <DefinedExecutionError>
    <Identifier>TrialsProtocol</Identifier>
    <DisplayName>labrun::trials::protocol</DisplayName>
    <Description>The protocol was refused, or the run stopped, with the labrun diagnostic labrun::trials::protocol; the message says what and where, as `labrun check` or the run's journal does.</Description>
  </DefinedExecutionError>
  <DefinedExecutionError>
    <Identifier>TrialsVision</Identifier>
    <DisplayName>labrun::trials::vision</DisplayName>
    <Description>The protocol was refused, or the run stopped, with the labrun diagnostic labrun::trials::vision; the message says what and where, as `labrun check` or the run's journal does.</Description>
  </DefinedExecutionError>
  <DefinedExecutionError>
    <Identifier>VisionBadPattern</Identifier>
    <DisplayName>labrun::vision::bad_pattern</DisplayName>
    <Description>The protocol was refused, or the run stopped, with the labrun diagnostic labrun::vision::bad_pattern; the message says what and where, as `labrun check` or the run's journal does.</Description>
  </DefinedExecutionError>
  <DefinedExecutionError>
    <Identifier>VisionLabels</Identifier>
    <DisplayName>labrun::vision::labels</DisplayName>
    <Description>The protocol was refused, or the run stopped, with the labrun diagnostic labrun::vision::labels; the message says what and where, as `labrun check` or the run's journal does.</Description>
  </DefinedExecutionError>
  <DefinedExecutionError>
    <Identifier>VisionLearn</Identifier>
    <DisplayName>labrun::vision::learn</DisplayName>
    <Description>The protocol was refused, or the run stopped, with the labrun diagnostic labrun::vision::learn; the message says what and where, as `labrun check` or the run's journal does.</Description>
  </DefinedExecutionError>
  <DefinedExecutionError>
    <Identifier>VisionMachineEdit</Identifier>
    <DisplayName>labrun::vision::machine_edit</DisplayName>
    <Description>The protocol was refused, or the run stopped, with the labrun diagnostic labrun::vision::machine_edit; the message says what and where, as `labrun check` or the run's journal does.</Description>
  </DefinedExecutionError>
  <DefinedExecutionError>
    <Identifier>VisionNotColor</Identifier>
    <DisplayName>labrun::vision::not_color</DisplayName>
    <Description>The protocol was refused, or the run stopped, with the labrun diagnostic labrun::vision::not_color; the message says what and where, as `labrun check` or the run's journal does.</Description>
  </DefinedExecutionError>
  <DefinedExecutionError>
    <Identifier>VisionOpencv</Identifier>
    <DisplayName>labrun::vision::opencv</DisplayName>
    <Description>The protocol was refused, or the run stopped, with the labrun diagnostic labrun::vision::opencv; the message says what and where, as `labrun check` or the run's journal does.</Description>
  </DefinedExecutionError>
  <DefinedExecutionError>
    <Identifier>VisionRotorFit</Identifier>
    <DisplayName>labrun::vision::rotor_fit</DisplayName>
    <Description>The protocol was refused, or the run stopped, with the labrun diagnostic labrun::vision::rotor_fit; the message says what and where, as `labrun check` or the run's journal does.</Description>
  </DefinedExecutionError>
  <DefinedExecutionError>
    <Identifier>VisionTooFewViews</Identifier>
    <DisplayName>labrun::vision::too_few_views</DisplayName>
    <Description>The protocol was refused, or the run stopped, with the labrun diagnostic labrun::vision::too_few_views; the message says what and where, as `labrun check` or the run's journal does.</Description>
  </DefinedExecutionError>
  <DefinedExecutionError>
    <Identifier>VisionUnreadable</Identifier>
    <DisplayName>labrun::vision::unreadable</DisplayName>
    <Description>The protocol was refused, or the run stopped, with the labrun diagnostic labrun::vision::unreadable; the message says what and where, as `labrun check` or the run's journal does.</Description>
  </DefinedExecutionError>
  <DefinedExecutionError>
    <Identifier>VisionWrite</Identifier>
    <DisplayName>labrun::vision::write</DisplayName>
    <Description>The protocol was refused, or the run stopped, with the labrun diagnostic labrun::vision::write; the message says what and where, as `labrun check` or the run's journal does.</Description>
  </DefinedExecutionError>
  <DefinedExecutionError>
    <Identifier>VisionWrongSize</Identifier>
    <DisplayName>labrun::vision::wrong_size</DisplayName>
    <Description>The protocol was refused, or the run stopped, with the labrun diagnostic labrun::vision::wrong_size; the message says what and where, as `labrun check` or the run's journal does.</Description>
  </DefinedExecutionError>
  <DefinedExecutionError>
    <Identifier>WebArchive</Identifier>
    <DisplayName>labrun::web::archive</DisplayName>
    <Description>The protocol was refused, or the run stopped, with the labrun diagnostic labrun::web::archive; the message says what and where, as `labrun check` or the run's journal does.</Description>
  </DefinedExecutionError>
  <DefinedExecutionError>
    <Identifier>WebBench</Identifier>
    <DisplayName>labrun::web::bench</DisplayName>
    <Description>The protocol was refused, or the run stopped, with the labrun diagnostic labrun::web::bench; the message says what and where, as `labrun check` or the run's journal does.</Description>
  </DefinedExecutionError>
  <DefinedExecutionError>
    <Identifier>WebBody</Identifier>
    <DisplayName>labrun::web::body</DisplayName>
    <Description>The protocol was refused, or the run stopped, with the labrun diagnostic labrun::web::body; the message says what and where, as `labrun check` or the run's journal does.</Description>
  </DefinedExecutionError>
  <DefinedExecutionError>
    <Identifier>WebBusy</Identifier>
    <DisplayName>labrun::web::busy</DisplayName>
    <Description>The protocol was refused, or the run stopped, with the labrun diagnostic labrun::web::busy; the message says what and where, as `labrun check` or the run's journal does.</Description>
  </DefinedExecutionError>
  <DefinedExecutionError>
    <Identifier>WebCancelled</Identifier>
    <DisplayName>labrun::web::cancelled</DisplayName>
    <Description>The protocol was refused, or the run stopped, with the labrun diagnostic labrun::web::cancelled; the message says what and where, as `labrun check` or the run's journal does.</Description>
  </DefinedExecutionError>
  <DefinedExecutionError>
    <Identifier>WebContentType</Identifier>
    <DisplayName>labrun::web::content_type</DisplayName>
    <Description>The protocol was refused, or the run stopped, with the labrun diagnostic labrun::web::content_type; the message says what and where, as `labrun check` or the run's journal does.</Description>
  </DefinedExecutionError>
  <DefinedExecutionError>
    <Identifier>WebFormat</Identifier>
    <DisplayName>labrun::web::format</DisplayName>
    <Description>The protocol was refused, or the run stopped, with the labrun diagnostic labrun::web::format; the message says what and where, as `labrun check` or the run's journal does.</Description>
  </DefinedExecutionError>
  <DefinedExecutionError>
    <Identifier>WebFrame</Identifier>
    <DisplayName>labrun::web::frame</DisplayName>
    <Description>The protocol was refused, or the run stopped, with the labrun diagnostic labrun::web::frame; the message says what and where, as `labrun check` or the run's journal does.</Description>
  </DefinedExecutionError>
  <DefinedExecutionError>
    <Identifier>WebJson</Identifier>
    <DisplayName>labrun::web::json</DisplayName>
    <Description>The protocol was refused, or the run stopped, with the labrun diagnostic labrun::web::json; the message says what and where, as `labrun check` or the run's journal does.</Description>
  </DefinedExecutionError>
  <DefinedExecutionError>
    <Identifier>WebListen</Identifier>
    <DisplayName>labrun::web::listen</DisplayName>
    <Description>The protocol was refused, or the run stopped, with the labrun diagnostic labrun::web::listen; the message says what and where, as `labrun check` or the run's journal does.</Description>
  </DefinedExecutionError>
  <DefinedExecutionError>
    <Identifier>WebMachine</Identifier>
    <DisplayName>labrun::web::machine</DisplayName>
    <Description>The protocol was refused, or the run stopped, with the labrun diagnostic labrun::web::machine; the message says what and where, as `labrun check` or the run's journal does.</Description>
  </DefinedExecutionError>
  <DefinedExecutionError>
    <Identifier>WebMethod</Identifier>
    <DisplayName>labrun::web::method</DisplayName>
    <Description>The protocol was refused, or the run stopped, with the labrun diagnostic labrun::web::method; the message says what and where, as `labrun check` or the run's journal does.</Description>
  </DefinedExecutionError>
  <DefinedExecutionError>
    <Identifier>WebNoPrompt</Identifier>
    <DisplayName>labrun::web::no_prompt</DisplayName>
    <Description>The protocol was refused, or the run stopped, with the labrun diagnostic labrun::web::no_prompt; the message says what and where, as `labrun check` or the run's journal does.</Description>
  </DefinedExecutionError>
  <DefinedExecutionError>
    <Identifier>WebNoProtocol</Identifier>
    <DisplayName>labrun::web::no_protocol</DisplayName>
    <Description>The protocol was refused, or the run stopped, with the labrun diagnostic labrun::web::no_protocol; the message says what and where, as `labrun check` or the run's journal does.</Description>
  </DefinedExecutionError>
  <DefinedExecutionError>
    <Identifier>WebNoRun</Identifier>
    <DisplayName>labrun::web::no_run</DisplayName>
    <Description>The protocol was refused, or the run stopped, with the labrun diagnostic labrun::web::no_run; the message says what and where, as `labrun check` or the run's journal does.</Description>
  </DefinedExecutionError>
  <DefinedExecutionError>
    <Identifier>WebNotFound</Identifier>
    <DisplayName>labrun::web::not_found</DisplayName>
    <Description>The protocol was refused, or the run stopped, with the labrun diagnostic labrun::web::not_found; the message says what and where, as `labrun check` or the run's journal does.</Description>
  </DefinedExecutionError>
  <DefinedExecutionError>
    <Identifier>WebNotRunning</Identifier>
    <DisplayName>labrun::web::not_running</DisplayName>
    <Description>The protocol was refused, or the run stopped, with the labrun diagnostic labrun::web::not_running; the message says what and where, as `labrun check` or the run's journal does.</Description>
  </DefinedExecutionError>
  <DefinedExecutionError>
    <Identifier>WebRead</Identifier>
    <DisplayName>labrun::web::read</DisplayName>
    <Description>The protocol was refused, or the run stopped, with the labrun diagnostic labrun::web::read; the message says what and where, as `labrun check` or the run's journal does.</Description>
  </DefinedExecutionError>
  <DefinedExecutionError>
    <Identifier>WebResumeBoard</Identifier>
    <DisplayName>labrun::web::resume_board</DisplayName>
    <Description>The protocol was refused, or the run stopped, with the labrun diagnostic labrun::web::resume_board; the message says what and where, as `labrun check` or the run's journal does.</Description>
  </DefinedExecutionError>
  <DefinedExecutionError>
    <Identifier>WebSave</Identifier>
    <DisplayName>labrun::web::save</DisplayName>
    <Description>The protocol was refused, or the run stopped, with the labrun diagnostic labrun::web::save; the message says what and where, as `labrun check` or the run's journal does.</Description>
  </DefinedExecutionError>
  <DefinedExecutionError>
    <Identifier>WebShuttingDown</Identifier>
    <DisplayName>labrun::web::shutting_down</DisplayName>
    <Description>The protocol was refused, or the run stopped, with the labrun diagnostic labrun::web::shutting_down; the message says what and where, as `labrun check` or the run's journal does.</Description>
  </DefinedExecutionError>
  <DefinedExecutionError>
    <Identifier>WebSlow</Identifier>
    <DisplayName>labrun::web::slow</DisplayName>
    <Description>The protocol was refused, or the run stopped, with the labrun diagnostic labrun::web::slow; the message says what and where, as `labrun check` or the run's journal does.</Description>
  </DefinedExecutionError>
  <DefinedExecutionError>
    <Identifier>WebThread</Identifier>
    <DisplayName>labrun::web::thread</DisplayName>
    <Description>The protocol was refused, or the run stopped, with the labrun diagnostic labrun::web::thread; the message says what and where, as `labrun check` or the run's journal does.</Description>
  </DefinedExecutionError>
  <DefinedExecutionError>
    <Identifier>WebToken</Identifier>
    <DisplayName>labrun::web::token</DisplayName>
    <Description>The protocol was refused, or the run stopped, with the labrun diagnostic labrun::web::token; the message says what and where, as `labrun check` or the run's journal does.</Description>
  </DefinedExecutionError>
  <!-- code errors: end -->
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
