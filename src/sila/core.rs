//! The SiLA core features: `SiLAService` (who the server is and what it implements) and
//! `SimulationController` (whether the bench is simulated).

use std::sync::Arc;

use tonic::{Request, Response, Status};

use super::identity::MAX_NAME;
use super::pb::sila_service::{self as svc, si_la_service_server::SiLaServiceServer};
use super::pb::simulation::{
    self as sim, simulation_controller_server::SimulationControllerServer,
};
use super::status::{self, string};
use super::{Bench, FEATURES};

const SILA_SERVICE: &str = "org.silastandard/core/SiLAService/v1";
const SIMULATION: &str = "org.silastandard/core/SimulationController/v1";

/// What `ServerType` reports: the kind of instrument, the same for every labrun bench.
pub const SERVER_TYPE: &str = "LabrunBench";

pub(super) fn sila_service(bench: Arc<Bench>) -> SiLaServiceServer<Service> {
    SiLaServiceServer::new(Service(bench))
}

pub(super) fn simulation(bench: Arc<Bench>) -> SimulationControllerServer<Simulation> {
    SimulationControllerServer::new(Simulation(bench))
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
        let kind = if b.simulated {
            "the built-in simulator of the whole bench"
        } else {
            "a real bench"
        };
        Ok(Response::new(svc::GetServerDescriptionResponses {
            server_description: string(format!(
                "A labrun bench: a 3-axis gantry that tends a bench-top centrifuge with {} buckets, \
                 checking and running labrun protocols; this one is {kind}. Its web page is {}",
                b.machine.centrifuge.buckets, b.page_url
            )),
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
