//! labrun: run lab protocols on a bench-top gantry that tends an unmodified centrifuge.
//!
//! The pipeline is one module per stage: [`syntax`] (text → syntax tree), [`plan`] (syntax
//! tree → typed, checked plan), [`codegen`] (plan → RepRapFirmware G-code), checked line by
//! line by the motion [`guard`]. [`machine`] describes the bench; [`driver`] does the file
//! I/O around the stages, and [`cli`] is the command line. See ARCHITECTURE.md.

pub mod backend;
pub mod cli;
pub mod codegen;
pub mod diag;
pub mod driver;
pub mod exec;
pub mod guard;
pub mod machine;
pub mod plan;
pub mod rrf;
pub mod server;
pub mod sim;
pub mod span;
pub mod syntax;
pub mod trials;
pub mod units;
pub mod vision;
pub mod yamlspan;
