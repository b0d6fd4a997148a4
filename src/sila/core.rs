//! The SiLA core features: `SiLAService` (who the server is and what it implements) and
//! `SimulationController` (whether the bench is simulated).

use std::sync::Arc;

use tonic::{Request, Response, Status};

use super::identity::MAX_NAME;
use super::pb::cancel::{self as cancel_pb, cancel_controller_server::CancelControllerServer};
use super::pb::pause::{self as pause_pb, pause_controller_server::PauseControllerServer};
use super::pb::sila_service::{self as svc, si_la_service_server::SiLaServiceServer};
use super::pb::simulation::{
    self as sim, simulation_controller_server::SimulationControllerServer,
};
use super::run::State;
use super::status::{self, string};
use super::{Bench, FEATURES};

const SILA_SERVICE: &str = "org.silastandard/core/SiLAService/v1";
const SIMULATION: &str = "org.silastandard/core/SimulationController/v1";
const CANCEL: &str = "org.silastandard/core.commands/CancelController/v1";
const PAUSE: &str = "org.silastandard/core.commands/PauseController/v1";

/// What `ServerType` reports: the kind of instrument, the same for every labrun bench.
pub const SERVER_TYPE: &str = "LabrunBench";

pub(super) fn sila_service(bench: Arc<Bench>) -> SiLaServiceServer<Service> {
    SiLaServiceServer::new(Service(bench))
}

pub(super) fn simulation(bench: Arc<Bench>) -> SimulationControllerServer<Simulation> {
    SimulationControllerServer::new(Simulation(bench))
}

pub(super) fn cancel(bench: Arc<Bench>) -> CancelControllerServer<Cancel> {
    CancelControllerServer::new(Cancel(bench))
}

pub(super) fn pause(bench: Arc<Bench>) -> PauseControllerServer<Pause> {
    PauseControllerServer::new(Pause(bench))
}

/// What `ServerDescription` (and the discovery record) says of the bench.
pub(super) fn description(m: &crate::machine::Machine, simulated: bool, page: &str) -> String {
    let kind = if simulated {
        "the built-in simulator of the whole bench"
    } else {
        "a real bench"
    };
    format!(
        "A labrun bench: a 3-axis gantry that tends a bench-top centrifuge with {} buckets, \
         checking and running labrun protocols; this one is {kind}. Its web page is {page}",
        m.centrifuge.buckets
    )
}

pub(super) struct Service(Arc<Bench>);

/// Whether `s` is a fully qualified feature identifier: `originator/category/Feature/vN`,
/// with the originator and category lower-case dotted names and the feature UpperCamelCase.
fn is_feature_identifier(s: &str) -> bool {
    let parts: Vec<&str> = s.split('/').collect();
    let dotted = |p: &str| {
        p.starts_with(|c: char| c.is_ascii_lowercase())
            && p.chars().all(|c| c.is_ascii_lowercase() || c == '.')
    };
    match parts.as_slice() {
        [originator, category, feature, version] => {
            dotted(originator)
                && dotted(category)
                && feature.starts_with(|c: char| c.is_ascii_uppercase())
                && feature.chars().all(|c| c.is_ascii_alphanumeric())
                && feature.len() <= 255
                && version
                    .strip_prefix('v')
                    .is_some_and(|n| !n.is_empty() && n.bytes().all(|b| b.is_ascii_digit()))
        }
        _ => false,
    }
}

#[tonic::async_trait]
impl svc::si_la_service_server::SiLaService for Service {
    async fn get_feature_definition(
        &self,
        request: Request<svc::GetFeatureDefinitionParameters>,
    ) -> Result<Response<svc::GetFeatureDefinitionResponses>, Status> {
        let param = status::parameter(SILA_SERVICE, "GetFeatureDefinition", "FeatureIdentifier");
        let id = status::required(&request.get_ref().feature_identifier, &param)?;
        if !is_feature_identifier(id) {
            return Err(status::validation(
                &param,
                format!(
                    "`{}` is not a fully qualified feature identifier (originator/category/Feature/vN)",
                    crate::diag::shown(id, 120)
                ),
            ));
        }
        // Identifiers compare without regard to case (Part A).
        match FEATURES
            .iter()
            .find(|f| f.identifier.eq_ignore_ascii_case(id))
        {
            Some(f) => Ok(Response::new(svc::GetFeatureDefinitionResponses {
                feature_definition: string(f.definition),
            })),
            None => Err(status::defined(
                &status::error_id(SILA_SERVICE, "UnimplementedFeature"),
                format!(
                    "this server does not implement `{}`; ImplementedFeatures lists those it does",
                    crate::diag::shown(id, 120)
                ),
            )),
        }
    }

    async fn set_server_name(
        &self,
        request: Request<svc::SetServerNameParameters>,
    ) -> Result<Response<svc::SetServerNameResponses>, Status> {
        let param = status::parameter(SILA_SERVICE, "SetServerName", "ServerName");
        let name = status::required(&request.get_ref().server_name, &param)?;
        if name.chars().count() > MAX_NAME {
            return Err(status::validation(
                &param,
                format!("a server name is at most {MAX_NAME} characters"),
            ));
        }
        let mut id = self.0.identity.lock().await;
        id.rename(name)
            .map_err(|e| status::undefined(format!("the new name could not be kept: {e}")))?;
        Ok(Response::new(svc::SetServerNameResponses {}))
    }

    async fn get_server_name(
        &self,
        _: Request<svc::GetServerNameParameters>,
    ) -> Result<Response<svc::GetServerNameResponses>, Status> {
        Ok(Response::new(svc::GetServerNameResponses {
            server_name: string(self.0.identity.lock().await.name.clone()),
        }))
    }

    async fn get_server_type(
        &self,
        _: Request<svc::GetServerTypeParameters>,
    ) -> Result<Response<svc::GetServerTypeResponses>, Status> {
        Ok(Response::new(svc::GetServerTypeResponses {
            server_type: string(SERVER_TYPE),
        }))
    }

    async fn get_server_uuid(
        &self,
        _: Request<svc::GetServerUuidParameters>,
    ) -> Result<Response<svc::GetServerUuidResponses>, Status> {
        Ok(Response::new(svc::GetServerUuidResponses {
            server_uuid: string(self.0.identity.lock().await.uuid.clone()),
        }))
    }

    async fn get_server_description(
        &self,
        _: Request<svc::GetServerDescriptionParameters>,
    ) -> Result<Response<svc::GetServerDescriptionResponses>, Status> {
        let b = &self.0;
        Ok(Response::new(svc::GetServerDescriptionResponses {
            server_description: string(description(b.web.machine(), b.simulated, &b.page_url)),
        }))
    }

    async fn get_server_version(
        &self,
        _: Request<svc::GetServerVersionParameters>,
    ) -> Result<Response<svc::GetServerVersionResponses>, Status> {
        Ok(Response::new(svc::GetServerVersionResponses {
            server_version: string(env!("CARGO_PKG_VERSION")),
        }))
    }

    async fn get_server_vendor_url(
        &self,
        _: Request<svc::GetServerVendorUrlParameters>,
    ) -> Result<Response<svc::GetServerVendorUrlResponses>, Status> {
        Ok(Response::new(svc::GetServerVendorUrlResponses {
            server_vendor_url: string(self.0.page_url.clone()),
        }))
    }

    async fn get_implemented_features(
        &self,
        _: Request<svc::GetImplementedFeaturesParameters>,
    ) -> Result<Response<svc::GetImplementedFeaturesResponses>, Status> {
        Ok(Response::new(svc::GetImplementedFeaturesResponses {
            implemented_features: FEATURES
                .iter()
                .filter_map(|f| string(f.identifier))
                .collect(),
        }))
    }
}

pub(super) struct Simulation(Arc<Bench>);

#[tonic::async_trait]
impl sim::simulation_controller_server::SimulationController for Simulation {
    async fn start_simulation_mode(
        &self,
        _: Request<sim::StartSimulationModeParameters>,
    ) -> Result<Response<sim::StartSimulationModeResponses>, Status> {
        if self.0.simulated {
            return Ok(Response::new(sim::StartSimulationModeResponses {}));
        }
        Err(status::defined(
            &status::error_id(SIMULATION, "StartSimulationModeFailed"),
            "this server drives a real board; a simulated bench is its own server: `labrun serve --sim`",
        ))
    }

    async fn start_real_mode(
        &self,
        _: Request<sim::StartRealModeParameters>,
    ) -> Result<Response<sim::StartRealModeResponses>, Status> {
        if !self.0.simulated {
            return Ok(Response::new(sim::StartRealModeResponses {}));
        }
        Err(status::defined(
            &status::error_id(SIMULATION, "StartRealModeFailed"),
            "this server runs the built-in simulator; a real bench is its own server: `labrun serve --port PATH` or `--duet URL`",
        ))
    }

    async fn get_simulation_mode(
        &self,
        _: Request<sim::GetSimulationModeParameters>,
    ) -> Result<Response<sim::GetSimulationModeResponses>, Status> {
        Ok(Response::new(sim::GetSimulationModeResponses {
            simulation_mode: Some(super::pb::framework::Boolean {
                value: self.0.simulated,
            }),
        }))
    }
}

/// The execution a `CommandExecutionUUID` parameter names, or the errors the controllers
/// define for one that is malformed or unknown.
fn execution(
    bench: &Bench,
    feature: &str,
    command: &str,
    value: &Option<super::pb::framework::String>,
) -> Result<(String, State), Status> {
    let param = status::parameter(feature, command, "CommandExecutionUUID");
    let uuid = status::required(value, &param)?;
    if !super::identity::is_uuid(uuid) {
        return Err(status::validation(
            &param,
            "a command execution UUID is 36 lower-case hex digits and dashes (8-4-4-4-12)",
        ));
    }
    match bench.tracker.state(uuid) {
        Some(State::Ended) | None => Err(status::defined(
            &status::error_id(feature, "InvalidCommandExecutionUUID"),
            format!("no execution `{uuid}` is under way here"),
        )),
        Some(s) => Ok((uuid.to_owned(), s)),
    }
}

pub(super) struct Cancel(Arc<Bench>);

#[tonic::async_trait]
impl cancel_pb::cancel_controller_server::CancelController for Cancel {
    async fn cancel_command(
        &self,
        request: Request<cancel_pb::CancelCommandParameters>,
    ) -> Result<Response<cancel_pb::CancelCommandResponses>, Status> {
        let (uuid, state) = execution(
            &self.0,
            CANCEL,
            "CancelCommand",
            &request.get_ref().command_execution_uuid,
        )?;
        let ticket = match state {
            State::Queued(t) | State::Running(t, _) => t,
            State::Ended => 0,
        };
        if !self.0.web.cancel(ticket) {
            return Err(status::defined(
                &status::error_id(CANCEL, "InvalidCommandExecutionUUID"),
                format!("execution `{uuid}` is no longer under way"),
            ));
        }
        Ok(Response::new(cancel_pb::CancelCommandResponses {}))
    }

    async fn cancel_all(
        &self,
        _: Request<cancel_pb::CancelAllParameters>,
    ) -> Result<Response<cancel_pb::CancelAllResponses>, Status> {
        self.0.web.stop_all();
        Ok(Response::new(cancel_pb::CancelAllResponses {}))
    }
}

pub(super) struct Pause(Arc<Bench>);

impl Pause {
    fn hold(
        &self,
        command: &str,
        value: &Option<super::pb::framework::String>,
        pause: bool,
    ) -> Result<(), Status> {
        let (uuid, state) = execution(&self.0, PAUSE, command, value)?;
        let State::Running(_, run) = state else {
            return Err(status::defined(
                &status::error_id(PAUSE, "InvalidCommandState"),
                format!("execution `{uuid}` has not started yet: it is queued behind another run"),
            ));
        };
        self.0.web.hold(&run, pause).map_err(|e| match e {
            crate::web::HoldError::NotRunning => status::defined(
                &status::error_id(PAUSE, "InvalidCommandExecutionUUID"),
                format!("execution `{uuid}` is no longer under way"),
            ),
            crate::web::HoldError::State => status::defined(
                &status::error_id(PAUSE, "InvalidCommandState"),
                if pause {
                    format!("execution `{uuid}` is paused already")
                } else {
                    format!("execution `{uuid}` is not paused")
                },
            ),
        })
    }
}

#[tonic::async_trait]
impl pause_pb::pause_controller_server::PauseController for Pause {
    async fn pause(
        &self,
        request: Request<pause_pb::PauseParameters>,
    ) -> Result<Response<pause_pb::PauseResponses>, Status> {
        let uuid = request.get_ref().command_execution_uuid.as_ref();
        self.hold("Pause", &uuid.and_then(|u| u.uuid.clone()), true)?;
        Ok(Response::new(pause_pb::PauseResponses {}))
    }

    async fn resume(
        &self,
        request: Request<pause_pb::ResumeParameters>,
    ) -> Result<Response<pause_pb::ResumeResponses>, Status> {
        let uuid = request.get_ref().command_execution_uuid.as_ref();
        self.hold("Resume", &uuid.and_then(|u| u.uuid.clone()), false)?;
        Ok(Response::new(pause_pb::ResumeResponses {}))
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn feature_identifiers_are_told_from_anything_else() {
        for ok in FEATURES.iter().map(|f| f.identifier) {
            assert!(is_feature_identifier(ok), "{ok}");
        }
        for bad in [
            "",
            "SiLAService",
            "org.silastandard/core/SiLAService",
            "org.silastandard/core/SiLAService/1",
            "org.silastandard/core/siLAService/v1",
            "Org/core/SiLAService/v1",
            "org.silastandard/core/SiLAService/v1/extra",
            "org.silastandard/core/SiLA-Service/v1",
        ] {
            assert!(!is_feature_identifier(bad), "{bad}");
        }
    }
}
