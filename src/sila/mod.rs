//! `labrun serve --sila ADDR`: the bench as a SiLA 2 server, so that a lab's orchestrator
//! drives it beside its other instruments (`../shared/DESIGN.md`, "The bench server").
//!
//! A face of the one `labrun serve` process, like the web page: it reads the same machine
//! and bench ([`crate::web::WebServer`]), and keeps no state of its own but the server's
//! identity (its UUID and name, [`Identity`]).
//!
//! Each feature is a Feature Definition in `features/` (validated against the standard's
//! schema in `tests/sila.rs`); its `.proto` in `proto/` is made from that by the standard's
//! own stylesheet (`scripts/fdl2proto.py`), and `build.rs` compiles the protobuf with
//! tonic-build. Implemented: `SiLAService`, `SimulationController`, `CancelController`,
//! `PauseController`, and labrun's `ProtocolRunner`.

// tonic's services answer `Result<_, tonic::Status>`, a large error by clippy's measure; the
// helpers that make those errors return it as the services must.
#![allow(clippy::result_large_err)]

mod core;
mod discovery;
mod error;
mod identity;
mod protocol;
mod run;
mod status;
mod tls;

use std::net::SocketAddr;
use std::path::PathBuf;
use std::sync::Arc;

pub use error::SilaError;
pub use identity::Identity;
pub use tls::UUID_OID;

/// The protobuf, in modules nested as its packages are (the generated code names the
/// framework's types by relative paths).
#[allow(clippy::all, dead_code, missing_docs, non_camel_case_types)]
pub(crate) mod pb {
    pub mod sila2 {
        pub mod org {
            pub mod silastandard {
                tonic::include_proto!("sila2.org.silastandard");
                pub mod core {
                    pub mod silaservice {
                        pub mod v1 {
                            tonic::include_proto!("sila2.org.silastandard.core.silaservice.v1");
                        }
                    }
                    pub mod commands {
                        pub mod cancelcontroller {
                            pub mod v1 {
                                tonic::include_proto!(
                                    "sila2.org.silastandard.core.commands.cancelcontroller.v1"
                                );
                            }
                        }
                        pub mod pausecontroller {
                            pub mod v1 {
                                tonic::include_proto!(
                                    "sila2.org.silastandard.core.commands.pausecontroller.v1"
                                );
                            }
                        }
                    }
                    pub mod simulationcontroller {
                        pub mod v1 {
                            tonic::include_proto!(
                                "sila2.org.silastandard.core.simulationcontroller.v1"
                            );
                        }
                    }
                }
            }
            pub mod labrun {
                pub mod protocol {
                    pub mod protocolrunner {
                        pub mod v1 {
                            tonic::include_proto!("sila2.org.labrun.protocol.protocolrunner.v1");
                        }
                    }
                }
            }
        }
    }
    pub use sila2::org::labrun::protocol::protocolrunner::v1 as protocol_runner;
    pub use sila2::org::silastandard as framework;
    pub use sila2::org::silastandard::core::commands::cancelcontroller::v1 as cancel;
    pub use sila2::org::silastandard::core::commands::pausecontroller::v1 as pause;
    pub use sila2::org::silastandard::core::silaservice::v1 as sila_service;
    pub use sila2::org::silastandard::core::simulationcontroller::v1 as simulation;
}

/// One feature this server implements: its fully qualified identifier and its definition.
pub struct Feature {
    pub identifier: &'static str,
    pub definition: &'static str,
}

/// Every feature this server implements, as `SiLAService` reports them.
pub const FEATURES: &[Feature] = &[
    Feature {
        identifier: "org.silastandard/core/SiLAService/v1",
        definition: include_str!("features/SiLAService.sila.xml"),
    },
    Feature {
        identifier: "org.silastandard/core/SimulationController/v1",
        definition: include_str!("features/SimulationController.sila.xml"),
    },
    Feature {
        identifier: "org.silastandard/core.commands/CancelController/v1",
        definition: include_str!("features/CancelController.sila.xml"),
    },
    Feature {
        identifier: "org.silastandard/core.commands/PauseController/v1",
        definition: include_str!("features/PauseController.sila.xml"),
    },
    Feature {
        identifier: "org.labrun/protocol/ProtocolRunner/v1",
        definition: include_str!("features/ProtocolRunner.sila.xml"),
    },
];

/// How the SiLA 2 face of `labrun serve` runs.
#[derive(Debug, Clone)]
pub struct SilaOptions {
    /// HOST:PORT to listen on.
    pub listen: String,
    /// Where the server's UUID and name are kept across restarts.
    pub identity: PathBuf,
    /// The bench's own web page, reported as the server's vendor URL.
    pub page_url: String,
    /// Plain HTTP/2, for tests on a trusted network only.
    pub insecure: bool,
    /// Announce the server over DNS-SD.
    pub discovery: bool,
}

/// The certificate a TLS server presents, for the person who must make clients trust it.
#[derive(Debug, Clone)]
pub struct Certificate {
    /// The PEM file a client takes as its root certificate.
    pub path: PathBuf,
    /// The SHA-256 of its DER, `AB:CD:…`.
    pub fingerprint: String,
    /// Whether it was made at this start.
    pub made: bool,
}

/// What the features share: the bench, and the server's identity.
pub(crate) struct Bench {
    pub web: crate::web::BenchHandle,
    pub simulated: bool,
    pub identity: tokio::sync::Mutex<Identity>,
    pub tracker: Arc<run::Tracker>,
    pub page_url: String,
}

/// A running SiLA 2 server.
pub struct SilaServer {
    addr: SocketAddr,
    uuid: String,
    certificate: Option<Certificate>,
    announcer: Option<discovery::Announcer>,
    stop: Option<tokio::sync::oneshot::Sender<()>>,
    thread: Option<std::thread::JoinHandle<()>>,
}

impl SilaServer {
    /// Starts serving `web`'s bench: listens, then answers on a thread of its own.
    pub fn start(opts: SilaOptions, web: &crate::web::WebServer) -> Result<SilaServer, SilaError> {
        let identity = Identity::load_or_create(&opts.identity)?;
        let uuid = identity.uuid.clone();
        let listener =
            std::net::TcpListener::bind(&opts.listen).map_err(|e| SilaError::Listen {
                addr: opts.listen.clone(),
                why: e.to_string(),
            })?;
        let addr = listener.local_addr().map_err(|e| SilaError::Listen {
            addr: opts.listen.clone(),
            why: e.to_string(),
        })?;
        listener
            .set_nonblocking(true)
            .map_err(|e| SilaError::Listen {
                addr: opts.listen.clone(),
                why: e.to_string(),
            })?;
        let mut builder = tonic::transport::Server::builder();
        let mut certificate = None;
        if !opts.insecure {
            let stem = opts.identity.with_extension("");
            let t = tls::load_or_create(&stem, &uuid, &tls::names(addr.ip()))?;
            let bad = |why: String| SilaError::Tls {
                path: t.cert_path.display().to_string(),
                why,
            };
            let config = tonic::transport::ServerTlsConfig::new().identity(
                tonic::transport::Identity::from_pem(&t.cert_pem, &t.key_pem),
            );
            builder = builder.tls_config(config).map_err(|e| bad(e.to_string()))?;
            certificate = Some(Certificate {
                path: t.cert_path.clone(),
                fingerprint: t.fingerprint(),
                made: t.made,
            });
        }
        let handle = web.handle();
        let announcer = if opts.discovery {
            let cert = (!opts.insecure)
                .then(|| std::fs::read_to_string(opts.identity.with_extension("crt")).ok())
                .flatten();
            let txt = discovery::records(
                env!("CARGO_PKG_VERSION"),
                &identity.name,
                &core::description(handle.machine(), handle.simulated(), &opts.page_url),
                cert.as_deref(),
            );
            Some(discovery::announce(&uuid, addr, &txt)?)
        } else {
            None
        };
        let tracker = run::Tracker::new();
        {
            let tracker = tracker.clone();
            handle.listen(move |kind, data| tracker.on_event(kind, data));
        }
        let bench = Arc::new(Bench {
            tracker,
            simulated: handle.simulated(),
            web: handle,
            identity: tokio::sync::Mutex::new(identity),
            page_url: opts.page_url,
        });
        let runtime = tokio::runtime::Builder::new_multi_thread()
            .worker_threads(2)
            .thread_name("labrun-sila")
            .enable_all()
            .build()
            .map_err(|e| SilaError::Runtime(e.to_string()))?;
        let (stop, stopped) = tokio::sync::oneshot::channel::<()>();
        let thread = std::thread::Builder::new()
            .name("labrun-sila".into())
            .spawn(move || {
                runtime.block_on(async move {
                    let listener = match tokio::net::TcpListener::from_std(listener) {
                        Ok(l) => l,
                        Err(e) => {
                            eprintln!("labrun serve: the SiLA 2 server cannot listen: {e}");
                            return;
                        }
                    };
                    let incoming = tokio_stream::wrappers::TcpListenerStream::new(listener);
                    let served = builder
                        .add_service(core::sila_service(bench.clone()))
                        .add_service(core::simulation(bench.clone()))
                        .add_service(core::cancel(bench.clone()))
                        .add_service(core::pause(bench.clone()))
                        .add_service(protocol::runner(bench))
                        .serve_with_incoming_shutdown(incoming, async {
                            let _ = stopped.await;
                        })
                        .await;
                    if let Err(e) = served {
                        eprintln!("labrun serve: the SiLA 2 server stopped: {e}");
                    }
                });
            })
            .map_err(|e| SilaError::Runtime(e.to_string()))?;
        Ok(SilaServer {
            addr,
            uuid,
            certificate,
            announcer,
            stop: Some(stop),
            thread: Some(thread),
        })
    }

    /// The address it listens on.
    pub fn addr(&self) -> SocketAddr {
        self.addr
    }

    /// The server's UUID, the same on every start.
    pub fn uuid(&self) -> &str {
        &self.uuid
    }

    /// The certificate it presents; none with `insecure`.
    pub fn certificate(&self) -> Option<&Certificate> {
        self.certificate.as_ref()
    }

    /// Stops answering, and waits for the calls under way to end.
    pub fn shutdown(mut self) {
        self.stop_now();
    }

    fn stop_now(&mut self) {
        self.announcer.take();
        if let Some(s) = self.stop.take() {
            let _ = s.send(());
        }
        if let Some(t) = self.thread.take() {
            let _ = t.join();
        }
    }
}

impl Drop for SilaServer {
    fn drop(&mut self) {
        self.stop_now();
    }
}
