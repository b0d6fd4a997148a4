//! labrun's own feature, `org.labrun/protocol/ProtocolRunner/v1`: protocols checked (and,
//! in time, run) on this bench.

use std::sync::Arc;

use tonic::{Request, Response, Status};

use super::pb::framework;
use super::pb::protocol_runner::{
    self as pr, check_protocol_responses::DiagnosticsStruct,
    protocol_runner_server::ProtocolRunnerServer,
};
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
            match crate::driver::compile_for_bench(
                name,
                text.as_bytes(),
                format,
                &bench.machine,
                &bench.machine_name,
            ) {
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
}
