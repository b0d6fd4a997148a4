//! labrun: run lab protocols on a bench-top gantry that tends an unmodified centrifuge.
//!
//! The pipeline is one module per stage: [`syntax`] (text → syntax tree), [`plan`] (syntax
//! tree → typed, checked plan), [`codegen`] (plan → RepRapFirmware G-code), checked line by
//! line by the motion [`guard`]. [`machine`] describes the bench; [`compile`] runs the
//! stages on a protocol's text with no I/O, and [`driver`] reads files around them. See
//! ARCHITECTURE.md.
//!
//! The compile core builds on its own (`--no-default-features`). The features add the
//! runtime: `vision` (OpenCV: vision, the simulator, the executor and the backend traits),
//! `hardware` (the USB serial and HTTP transports to a Duet) and `sim-server` (the
//! simulator served as a board, and the command line).

pub mod codegen;
pub mod diag;
pub mod draw;
pub mod driver;
pub mod guard;
pub mod machine;
pub mod plan;
pub mod rrf;
pub mod span;
pub mod syntax;
pub mod units;
mod yamlspan;

#[cfg(feature = "vision")]
pub mod backend;
#[cfg(feature = "vision")]
pub mod exec;
#[cfg(feature = "vision")]
pub mod runfolder;
#[cfg(feature = "vision")]
pub mod sim;
#[cfg(feature = "vision")]
pub mod trials;
#[cfg(feature = "vision")]
pub mod vision;

/// The command line; `main.rs` only calls [`cli::main`]. Not an API.
#[cfg(feature = "sim-server")]
#[doc(hidden)]
pub mod cli;
#[cfg(feature = "sim-server")]
pub mod server;
#[cfg(feature = "sila")]
pub mod sila;
#[cfg(feature = "sim-server")]
pub mod web;

pub use driver::{compile, Compiled};
