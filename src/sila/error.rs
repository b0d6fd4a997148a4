//! What stops the SiLA 2 server from starting.

use miette::Diagnostic;
use thiserror::Error;

#[derive(Debug, Error, Diagnostic)]
pub enum SilaError {
    #[error("cannot listen for SiLA 2 clients on {addr}: {why}")]
    #[diagnostic(
        code(labrun::sila::listen),
        help("is another server on that port? pick one with --sila HOST:PORT")
    )]
    Listen { addr: String, why: String },
    #[error("the SiLA 2 server's identity file {path} cannot be used: {why}")]
    #[diagnostic(
        code(labrun::sila::identity),
        help("it keeps the server's UUID, which a lab's orchestrator knows the bench by: mend the file, or move it away to make the server a new one")
    )]
    Identity { path: String, why: String },
    #[error("the SiLA 2 server's TLS file {path} cannot be used: {why}")]
    #[diagnostic(
        code(labrun::sila::tls),
        help("the server keeps its self-signed certificate and key beside its identity, as NAME.crt and NAME.key; clients trust that certificate, so mend the pair, or move both away to make a new one (and give the clients the new certificate)")
    )]
    Tls { path: String, why: String },
    #[error("cannot announce the SiLA 2 server over DNS-SD: {0}")]
    #[diagnostic(
        code(labrun::sila::discovery),
        help("discovery needs multicast (UDP 5353) on the network; --no-discovery serves without it, and clients are then given the address")
    )]
    Discovery(String),
    #[error("cannot start the SiLA 2 server: {0}")]
    #[diagnostic(code(labrun::sila::runtime))]
    Runtime(String),
}
