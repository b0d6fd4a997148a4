//! labrun's own feature, `org.labrun/protocol/ProtocolRunner/v1`: protocols checked (and,
//! in time, run) on this bench.

use std::sync::Arc;

use tonic::{Request, Response, Status};

use super::pb::framework;
use super::pb::framework::framework_error::ErrorType;
use super::pb::protocol_runner::{
    self as pr, check_protocol_responses::DiagnosticsStruct,
    protocol_runner_server::ProtocolRunnerServer,
};
use super::run::{self, End};
use super::status::{self, string};
use super::Bench;
use crate::syntax::Format;

const FEATURE: &str = "org.labrun/protocol/ProtocolRunner/v1";

/// The longest protocol text, in characters, as the feature definition constrains it.
pub const MAX_TEXT_CHARS: usize = 1 << 20;
/// The largest request a client may send: the longest text, in the widest UTF-8, and room.
pub const MAX_REQUEST_BYTES: usize = 4 * MAX_TEXT_CHARS + 64 * 1024;

pub(super) fn runner(bench: Arc<Bench>) -> ProtocolRunnerServer<Runner> {
    ProtocolRunnerServer::new(Runner(bench)).max_decoding_message_size(MAX_REQUEST_BYTES)
}

pub(super) struct Runner(Arc<Bench>);

type Stream<T> = tokio_stream::wrappers::ReceiverStream<Result<T, Status>>;

fn unknown(uuid: &str) -> Status {
    status::framework(
        ErrorType::InvalidCommandExecutionUuid,
        format!(
            "no execution `{}` of RunProtocol is known here (or it ended long ago)",
            crate::diag::shown(uuid, 60)
        ),
    )
}

fn execution_uuid(r: &framework::CommandExecutionUuid) -> Result<String, Status> {
    if super::identity::is_uuid(&r.value) {
        Ok(r.value.clone())
    } else {
        Err(unknown(&r.value))
    }
}

/// The problems of a protocol that cannot run, one per line: code, line and column, and
/// message, as `CheckProtocol` gives them.
fn listed(d: &crate::diag::Diagnostics, text: &str) -> String {
    diagnostics(d, text)
        .iter()
        .filter(|p| p.severity.as_ref().is_some_and(|s| s.value == "error"))
        .map(|p| {
            let v = |s: &Option<framework::String>| {
                s.as_ref().map(|s| s.value.clone()).unwrap_or_default()
            };
            let n = |i: &Option<framework::Integer>| i.as_ref().map_or(0, |i| i.value);
            format!(
                "{} at {}:{}: {}",
                v(&p.code),
                n(&p.line),
                n(&p.column),
                v(&p.message)
            )
        })
        .collect::<Vec<_>>()
        .join("\n")
}

fn integer(v: usize) -> Option<framework::Integer> {
    Some(framework::Integer {
        value: i64::try_from(v).unwrap_or(i64::MAX),
    })
}

/// A protocol's text and format from a command's parameters, or the validation error.
fn protocol_text<'a>(
    command: &str,
    text: &'a Option<framework::String>,
    format: &Option<framework::String>,
) -> Result<(&'a str, Format), Status> {
    let text_param = status::parameter(FEATURE, command, "ProtocolText");
    let format_param = status::parameter(FEATURE, command, "Format");
    let text = status::required(text, &text_param)?;
    // Counted without walking a text far too long by bytes alone.
    if text.len() > 4 * MAX_TEXT_CHARS || text.chars().count() > MAX_TEXT_CHARS {
        return Err(status::validation(
            &text_param,
            format!("a protocol's text is at most {MAX_TEXT_CHARS} characters"),
        ));
    }
    let format = match status::required(format, &format_param)? {
        "proto" => Format::Proto,
        "yaml" => Format::Yaml,
        other => {
            return Err(status::validation(
                &format_param,
                format!(
                    "`{}` is not a protocol format: \"proto\" (the labrun language) or \"yaml\"",
                    crate::diag::shown(other, 40)
                ),
            ))
        }
    };
    Ok((text, format))
}

/// The problems a check found, as the feature's `Diagnostics` structures. Lines and
/// columns are given for problems in the protocol's own text (its first source).
fn diagnostics(d: &crate::diag::Diagnostics, text: &str) -> Vec<DiagnosticsStruct> {
    d.problems()
        .into_iter()
        .map(|p| {
            let (line, column) = if p.source == 0 {
                p.line_col(text).unwrap_or((0, 0))
            } else {
                (0, 0)
            };
            DiagnosticsStruct {
                code: string(p.code),
                severity: string(if p.is_error { "error" } else { "warning" }),
                message: string(p.message),
                help: string(p.help.unwrap_or_default()),
                line: integer(line),
                column: integer(column),
                rendered: string(p.rendered),
            }
        })
        .collect()
}

#[tonic::async_trait]
impl pr::protocol_runner_server::ProtocolRunner for Runner {
    async fn check_protocol(
        &self,
        request: Request<pr::CheckProtocolParameters>,
    ) -> Result<Response<pr::CheckProtocolResponses>, Status> {
        let p = request.into_inner();
        let (text, format) = protocol_text("CheckProtocol", &p.protocol_text, &p.format)?;
        let name = match format {
            Format::Proto => "protocol.proto",
            Format::Yaml => "protocol.yaml",
        };
        let text = text.to_owned();
        let bench = self.0.clone();
        // A check is quick, but a hostile text may take a parser a while: off the runtime.
        let reply = tokio::task::spawn_blocking(move || {
            match bench.web.check(name, text.as_bytes(), format) {
                Ok(c) => pr::CheckProtocolResponses {
                    valid: Some(framework::Boolean { value: true }),
                    step_count: integer(c.plan.steps.len()),
                    diagnostics: diagnostics(&c.warnings, &text),
                },
                Err(d) => pr::CheckProtocolResponses {
                    valid: Some(framework::Boolean { value: false }),
                    step_count: integer(0),
                    diagnostics: diagnostics(&d, &text),
                },
            }
        })
        .await
        .map_err(|e| status::undefined(format!("the check failed: {e}")))?;
        Ok(Response::new(reply))
    }

    async fn run_protocol(
        &self,
        request: Request<pr::RunProtocolParameters>,
    ) -> Result<Response<framework::CommandConfirmation>, Status> {
        let p = request.into_inner();
        let name_param = status::parameter(FEATURE, "RunProtocol", "ProtocolName");
        let name = status::required(&p.protocol_name, &name_param)?.to_owned();
        let (text, format) = protocol_text("RunProtocol", &p.protocol_text, &p.format)?;
        let text = text.to_owned();
        if text.is_empty() == name.is_empty() {
            return Err(status::validation(
                &name_param,
                "give either the protocol's text or the name of a protocol on the bench, not both",
            ));
        }
        if name.chars().count() > 255 {
            return Err(status::validation(
                &name_param,
                "a protocol's name is at most 255 characters",
            ));
        }
        let uuid = super::identity::new_uuid();
        let bench = self.0.clone();
        let id = uuid.clone();
        tokio::task::spawn_blocking(move || {
            let tracker = &bench.tracker;
            let (file_name, file, bytes) = if name.is_empty() {
                let n = match format {
                    Format::Proto => "protocol.proto",
                    Format::Yaml => "protocol.yaml",
                };
                (n.to_owned(), std::path::PathBuf::new(), text.into_bytes())
            } else {
                match bench.web.protocol(&name) {
                    Some(Ok((file, bytes))) => (name.clone(), file, bytes),
                    Some(Err(e)) => {
                        return tracker.refuse(
                            &id,
                            "BenchUnavailable".into(),
                            format!("cannot read {name}: {e}"),
                        )
                    }
                    None => {
                        return tracker.refuse(
                            &id,
                            "UnknownProtocol".into(),
                            format!(
                                "no protocol `{}` is kept on this bench",
                                crate::diag::shown(&name, 80)
                            ),
                        )
                    }
                }
            };
            let format = Format::from_path(&file_name);
            let compiled = match bench.web.check(&file_name, &bytes, format) {
                Ok(c) => c,
                Err(d) => {
                    let text = String::from_utf8_lossy(&bytes);
                    // Named by its first error's code; the message lists them all.
                    let error = d
                        .problems()
                        .iter()
                        .find(|p| p.is_error)
                        .map_or_else(|| "InvalidProtocol".to_owned(), |p| run::code_error(p.code));
                    return tracker.refuse(&id, error, listed(&d, &text));
                }
            };
            let queued = tracker.begin(&id, || bench.web.queue(&file_name, file, &bytes, compiled));
            if let Err(e) = queued {
                let why = match e {
                    crate::web::QueueError::Save(why) => why,
                    crate::web::QueueError::ShuttingDown => "the server is stopping".into(),
                };
                tracker.refuse(&id, "BenchUnavailable".into(), why);
            }
        })
        .await
        .map_err(|e| status::undefined(format!("the run could not be queued: {e}")))?;
        Ok(Response::new(framework::CommandConfirmation {
            command_execution_uuid: Some(framework::CommandExecutionUuid { value: uuid }),
            lifetime_of_execution: None,
        }))
    }

    type RunProtocol_InfoStream = Stream<framework::ExecutionInfo>;

    async fn run_protocol_info(
        &self,
        request: Request<framework::CommandExecutionUuid>,
    ) -> Result<Response<Self::RunProtocol_InfoStream>, Status> {
        let uuid = execution_uuid(request.get_ref())?;
        let tracker = self.0.tracker.clone();
        if tracker.info(&uuid).is_none() {
            return Err(unknown(&uuid));
        }
        let (tx, rx) = tokio::sync::mpsc::channel(16);
        let mut changed = tracker.watch();
        tokio::spawn(async move {
            let mut last = None;
            loop {
                let Some(info) = tracker.info(&uuid) else {
                    let _ = tx.send(Err(unknown(&uuid))).await;
                    return;
                };
                let end = info.status != framework::execution_info::CommandStatus::Running
                    && info.status != framework::execution_info::CommandStatus::Waiting;
                if last.as_ref() != Some(&info) {
                    let msg = framework::ExecutionInfo {
                        command_status: info.status as i32,
                        progress_info: Some(framework::Real {
                            value: info.progress,
                        }),
                        estimated_remaining_time: Some(framework::Duration {
                            seconds: info.remaining_s.floor() as i64,
                            nanos: (info.remaining_s.fract() * 1e9) as i32,
                        }),
                        updated_lifetime_of_execution: None,
                    };
                    if tx.send(Ok(msg)).await.is_err() {
                        return;
                    }
                    last = Some(info);
                }
                if end || changed.changed().await.is_err() {
                    return;
                }
            }
        });
        Ok(Response::new(tokio_stream::wrappers::ReceiverStream::new(
            rx,
        )))
    }

    type RunProtocol_IntermediateStream = Stream<pr::RunProtocolIntermediateResponses>;

    async fn run_protocol_intermediate(
        &self,
        request: Request<framework::CommandExecutionUuid>,
    ) -> Result<Response<Self::RunProtocol_IntermediateStream>, Status> {
        let uuid = execution_uuid(request.get_ref())?;
        let tracker = self.0.tracker.clone();
        if tracker.info(&uuid).is_none() {
            return Err(unknown(&uuid));
        }
        let (tx, rx) = tokio::sync::mpsc::channel(64);
        let mut changed = tracker.watch();
        tokio::spawn(async move {
            // Every response from the run's start, so that a client that subscribes late
            // misses no step.
            let mut sent = 0;
            loop {
                let Some((events, ended)) = tracker.events(&uuid, sent) else {
                    return;
                };
                for e in events {
                    sent += 1;
                    let msg = pr::RunProtocolIntermediateResponses { progress: Some(e) };
                    if tx.send(Ok(msg)).await.is_err() {
                        return;
                    }
                }
                if ended || changed.changed().await.is_err() {
                    return;
                }
            }
        });
        Ok(Response::new(tokio_stream::wrappers::ReceiverStream::new(
            rx,
        )))
    }

    async fn run_protocol_result(
        &self,
        request: Request<framework::CommandExecutionUuid>,
    ) -> Result<Response<pr::RunProtocolResponses>, Status> {
        let uuid = execution_uuid(request.get_ref())?;
        match self.0.tracker.end(&uuid) {
            None => Err(unknown(&uuid)),
            Some(None) => Err(status::framework(
                ErrorType::CommandExecutionNotFinished,
                "the run has not ended yet; follow RunProtocol_Info until it has",
            )),
            Some(Some(End::Finished { run, ledger })) => {
                Ok(Response::new(pr::RunProtocolResponses {
                    run_id: string(run),
                    ledger: run::ledger(&ledger),
                }))
            }
            Some(Some(End::Failed { error, message })) => {
                Err(status::defined(&status::error_id(FEATURE, &error), message))
            }
        }
    }

    async fn answer_operator(
        &self,
        request: Request<pr::AnswerOperatorParameters>,
    ) -> Result<Response<pr::AnswerOperatorResponses>, Status> {
        let param = status::parameter(FEATURE, "AnswerOperator", "RunId");
        let run = status::required(&request.get_ref().run_id, &param)?;
        if self.0.web.answer(run) {
            Ok(Response::new(pr::AnswerOperatorResponses {}))
        } else {
            Err(status::defined(
                &status::error_id(FEATURE, "NoPromptWaiting"),
                format!(
                    "run `{}` is not waiting for the operator",
                    crate::diag::shown(run, 80)
                ),
            ))
        }
    }

    type Subscribe_BenchStateStream = Stream<pr::SubscribeBenchStateResponses>;

    async fn subscribe_bench_state(
        &self,
        _: Request<pr::SubscribeBenchStateParameters>,
    ) -> Result<Response<Self::Subscribe_BenchStateStream>, Status> {
        let tracker = self.0.tracker.clone();
        let (tx, rx) = tokio::sync::mpsc::channel(16);
        let mut changed = tracker.watch();
        tokio::spawn(async move {
            let mut last = None;
            loop {
                let now = tracker.now();
                if last.as_ref() != Some(&now) {
                    let msg = pr::SubscribeBenchStateResponses {
                        bench_state: Some(run::bench_state(&now)),
                    };
                    if tx.send(Ok(msg)).await.is_err() {
                        return;
                    }
                    last = Some(now);
                }
                // A client that has gone is noticed at the next change.
                if changed.changed().await.is_err() {
                    return;
                }
            }
        });
        Ok(Response::new(tokio_stream::wrappers::ReceiverStream::new(
            rx,
        )))
    }
}
