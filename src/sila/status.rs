//! SiLA 2 errors as gRPC statuses (Part B, "Error Handling"): a `SiLAError` message,
//! protobuf-encoded then base64-encoded, as the message of an ABORTED status.

use base64::Engine;
use prost::Message;
use tonic::Status;

use super::pb::framework::{self, si_la_error::Error};

fn aborted(error: Error) -> Status {
    let bytes = framework::SiLaError { error: Some(error) }.encode_to_vec();
    Status::aborted(base64::engine::general_purpose::STANDARD.encode(bytes))
}

/// A parameter the standard's rules refuse: missing, or outside its constraints.
/// `parameter` is its fully qualified identifier.
pub fn validation(parameter: &str, message: impl Into<String>) -> Status {
    aborted(Error::ValidationError(framework::ValidationError {
        parameter: parameter.to_owned(),
        message: message.into(),
    }))
}

/// One of the errors a feature's definition names; `error` is its fully qualified
/// identifier.
pub fn defined(error: &str, message: impl Into<String>) -> Status {
    aborted(Error::DefinedExecutionError(
        framework::DefinedExecutionError {
            error_identifier: error.to_owned(),
            message: message.into(),
        },
    ))
}

/// A failure no definition foresees.
pub fn undefined(message: impl Into<String>) -> Status {
    aborted(Error::UndefinedExecutionError(
        framework::UndefinedExecutionError {
            message: message.into(),
        },
    ))
}

/// A misuse of the SiLA protocol itself: an unknown execution UUID, a result asked for
/// before the end.
pub fn framework(
    kind: framework::framework_error::ErrorType,
    message: impl Into<String>,
) -> Status {
    aborted(Error::FrameworkError(framework::FrameworkError {
        error_type: kind as i32,
        message: message.into(),
    }))
}

/// The fully qualified identifier of a command's parameter.
pub fn parameter(feature: &str, command: &str, parameter: &str) -> String {
    format!("{feature}/Command/{command}/Parameter/{parameter}")
}

/// The fully qualified identifier of a feature's defined execution error.
pub fn error_id(feature: &str, error: &str) -> String {
    format!("{feature}/DefinedExecutionError/{error}")
}

/// A parameter's string, or the validation error for a missing one.
pub fn required<'a>(
    value: &'a Option<framework::String>,
    parameter: &str,
) -> Result<&'a str, Status> {
    value
        .as_ref()
        .map(|s| s.value.as_str())
        .ok_or_else(|| validation(parameter, "the parameter is missing"))
}

pub fn string(value: impl Into<String>) -> Option<framework::String> {
    Some(framework::String {
        value: value.into(),
    })
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn an_error_travels_as_a_base64_silaerror_in_an_aborted_status() {
        let s = validation("a/b/C/v1/Command/D/Parameter/E", "too long");
        assert_eq!(s.code(), tonic::Code::Aborted);
        let bytes = base64::engine::general_purpose::STANDARD
            .decode(s.message())
            .unwrap();
        let e = framework::SiLaError::decode(bytes.as_slice()).unwrap();
        assert_eq!(
            e.error,
            Some(Error::ValidationError(framework::ValidationError {
                parameter: "a/b/C/v1/Command/D/Parameter/E".into(),
                message: "too long".into()
            }))
        );
    }
}
