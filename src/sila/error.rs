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
    #[error("TLS for the SiLA 2 server is not built yet")]
    #[diagnostic(
        code(labrun::sila::no_tls),
        help("the standard asks for TLS; until labrun has it, --insecure serves plain HTTP/2, for a trusted network or tests only")
    )]
    NoTls,
    #[error("cannot start the SiLA 2 server: {0}")]
    #[diagnostic(code(labrun::sila::runtime))]
    Runtime(String),
}
