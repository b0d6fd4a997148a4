//! The front door that does the I/O the stages may not: it reads a protocol file (bounded),
//! finds its machine (built in, or a YAML file next to the protocol), and runs the stages
//! parse → plan → (codegen), collecting every diagnostic with the source it points into.

use std::io::Read as _;
use std::path::{Path, PathBuf};

use miette::Severity;

use crate::codegen::{self, Program};
use crate::diag::{did_you_mean, Code, Diagnostics, Source, StageError};
use crate::machine::{builtin, builtin_names, load_machine, Machine, MachineCode, MachineError};
use crate::plan::{lower, Plan};
use crate::span::Span;
use crate::syntax::{self, ast, Format, MAX_SOURCE_BYTES};

#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub enum InputCode {
    /// A file that cannot be read.
    Read,
}

impl Code for InputCode {
    fn name(self) -> &'static str {
        "labrun::input::read"
    }
    fn severity(self) -> Severity {
        Severity::Error
    }
}

pub type InputError = StageError<InputCode>;

/// A checked protocol, ready for a backend.
#[derive(Debug)]
pub struct Compiled {
    pub source: Source,
    pub plan: Plan,
    pub machine: Machine,
    /// Warnings (there are no errors, or there would be no plan).
    pub warnings: Diagnostics,
}

/// Reads a file, refusing more than `MAX_SOURCE_BYTES` without reading it all.
fn read_bounded(path: &Path) -> std::io::Result<Vec<u8>> {
    let file = std::fs::File::open(path)?;
    if file.metadata()?.is_dir() {
        return Err(std::io::Error::other("it is a directory"));
    }
    let mut bytes = Vec::new();
    file.take(MAX_SOURCE_BYTES as u64 + 1)
        .read_to_end(&mut bytes)?;
    if bytes.len() > MAX_SOURCE_BYTES {
        // Report the real size when the file system knows it.
        let len = std::fs::metadata(path)
            .map(|m| m.len() as usize)
            .unwrap_or(bytes.len());
        bytes.resize(len.max(bytes.len()), 0);
    }
    Ok(bytes)
}

fn read_error(name: &str, e: &std::io::Error) -> Diagnostics {
    let mut d = Diagnostics::new();
    let src = Source::new(name, "");
    let err = InputError::new(
        InputCode::Read,
        Span::new(0, 0),
        format!("cannot read {name}: {e}"),
    )
    .help("check the path and its permissions");
    d.push(&src, err);
    d
}

/// Reads and compiles a protocol file. `machine` overrides the protocol's own `machine`.
pub fn compile_file(path: &Path, machine: Option<&str>) -> Result<Compiled, Diagnostics> {
    let name = path.display().to_string();
    let bytes = read_bounded(path).map_err(|e| read_error(&name, &e))?;
    let base = path.parent().map(Path::to_path_buf).unwrap_or_default();
    compile_bytes(&name, &bytes, Format::from_path(&name), &base, machine)
}

/// Compiles protocol bytes. Machine paths in the protocol are relative to `base`.
pub fn compile_bytes(
    name: &str,
    bytes: &[u8],
    format: Format,
    base: &Path,
    machine: Option<&str>,
) -> Result<Compiled, Diagnostics> {
    let (source, ast) = parse_source(name, bytes, format)?;
    let machine = match machine {
        Some(spec) => resolve_machine(spec, Path::new(""), None, &source),
        None => match protocol_machine(&ast) {
            Some((spec, span)) => resolve_machine(&spec, base, Some(span), &source),
            None => resolve_machine("benchtop", base, None, &source),
        },
    }?;
    plan_for(source, &ast, machine)
}

/// Compiles a protocol's bytes that came from elsewhere (`labrun serve`'s API) for the one
/// bench there is, `bench`, named `bench_name`: with no I/O at all. A protocol that names a
/// machine must name that one; any other name (a file, an expression, another built-in) is
/// refused as an unknown machine, and nothing is read.
pub fn compile_for_bench(
    name: &str,
    bytes: &[u8],
    format: Format,
    bench: &Machine,
    bench_name: &str,
) -> Result<Compiled, Diagnostics> {
    let (source, ast) = parse_source(name, bytes, format)?;
    if let Some((spec, span)) = protocol_machine(&ast) {
        if spec != bench_name && spec != bench.name {
            let mut d = Diagnostics::new();
            d.push(
                &source,
                MachineError::new(
                    MachineCode::Unknown,
                    span,
                    format!(
                        "no machine `{spec}` here: this bench is `{bench_name}`, and a protocol sent to it may name only that machine"
                    ),
                )
                .label("not this bench")
                .help(format!(
                    "name `{bench_name}`, or leave the machine line out to run on this bench"
                )),
            );
            return Err(d);
        }
    }
    plan_for(source, &ast, bench.clone())
}

/// Compiles a protocol's text for `machine`, with no I/O at all: the machine given is the
/// one planned for, whatever the protocol's `machine` line names (as `--machine` does).
/// `name` is what diagnostics call the source.
///
/// ```
/// use labrun::machine::{builtin, load_machine};
/// use labrun::syntax::Format;
///
/// let machine = load_machine(builtin("benchtop").unwrap()).unwrap();
/// let text = r#"
/// protocol "minimal spin" {
///   tube sample  1 mL at rack.A1 color red
///   tube balance 1 mL at rack.A2 color clear
///   step "spin" {
///     load sample into bucket 1
///     load balance into bucket 2
///     spin 10000 rpm for 30 s
///     unload sample
///     unload balance
///   }
/// }
/// "#;
/// let compiled = labrun::compile("spin.proto", text, Format::Proto, &machine).unwrap();
/// assert!(compiled.plan.steps.len() > 5);
///
/// // A problem is a diagnostic with a code and a span, never a panic.
/// let err = labrun::compile("bad.proto", "protocol {", Format::Proto, &machine).unwrap_err();
/// assert!(err.has_errors());
/// ```
pub fn compile(
    name: &str,
    text: &str,
    format: Format,
    machine: &Machine,
) -> Result<Compiled, Diagnostics> {
    let (source, ast) = parse_source(name, text.as_bytes(), format)?;
    plan_for(source, &ast, machine.clone())
}

/// Decodes and parses a protocol's bytes.
fn parse_source(
    name: &str,
    bytes: &[u8],
    format: Format,
) -> Result<(Source, ast::Protocol), Diagnostics> {
    let (text, bad) = syntax::decode(bytes);
    let source = Source::new(name, text);
    let mut diags = Diagnostics::new();
    if let Some(e) = bad {
        diags.push(&source, e);
        return Err(diags);
    }
    match syntax::parse(&source.text, format) {
        Ok(ast) => Ok((source, ast)),
        Err(errs) => {
            diags.extend(&source, errs);
            Err(diags)
        }
    }
}

/// Lowers a parsed protocol for a machine: the plan, or every problem found.
fn plan_for(
    source: Source,
    ast: &ast::Protocol,
    machine: Machine,
) -> Result<Compiled, Diagnostics> {
    let mut diags = Diagnostics::new();
    let lowered = lower(ast, &machine, &source.text);
    diags.extend(&source, lowered.problems);
    match lowered.plan {
        Some(plan) if !diags.has_errors() => Ok(Compiled {
            source,
            plan,
            machine,
            warnings: diags,
        }),
        _ => Err(diags),
    }
}

fn protocol_machine(ast: &ast::Protocol) -> Option<(String, Span)> {
    ast.items.iter().find_map(|i| match i {
        ast::Item::Machine(m) => Some((m.value.clone(), m.span)),
        _ => None,
    })
}

/// Finds a machine: a built-in name, or a YAML file (relative to `base`). Problems in the
/// machine file are reported against that file.
pub fn resolve_machine(
    spec: &str,
    base: &Path,
    at: Option<Span>,
    protocol: &Source,
) -> Result<Machine, Diagnostics> {
    let (name, text) = if let Some(text) = builtin(spec) {
        (format!("<built-in machine {spec}>"), text.to_owned())
    } else {
        let path: PathBuf = if Path::new(spec).is_absolute() {
            PathBuf::from(spec)
        } else {
            base.join(spec)
        };
        match read_bounded(&path) {
            Ok(bytes) => (
                path.display().to_string(),
                String::from_utf8_lossy(&bytes).into_owned(),
            ),
            Err(e) => {
                let mut d = Diagnostics::new();
                let why = match e.kind() {
                    std::io::ErrorKind::NotFound => format!("there is no file {}", path.display()),
                    std::io::ErrorKind::PermissionDenied => {
                        format!("{} cannot be read (permission denied)", path.display())
                    }
                    _ => format!("{} cannot be read: {e}", path.display()),
                };
                let builtins = builtin_names()
                    .iter()
                    .map(|n| format!("`{n}`"))
                    .collect::<Vec<_>>()
                    .join(", ");
                let help = match did_you_mean(spec, builtin_names().iter().copied()) {
                    Some(dym) => format!("{dym} (a built-in machine)"),
                    None => format!("built-in machines: {builtins}; or give the path of a machine YAML file, relative to the protocol"),
                };
                let err = MachineError::new(
                    MachineCode::Unknown,
                    at.unwrap_or_default(),
                    format!("no machine `{spec}`: it is not built in, and {why}"),
                )
                .label("unknown machine")
                .help(help);
                let src = if at.is_some() {
                    protocol.clone()
                } else {
                    Source::new("--machine", "")
                };
                d.push(&src, err);
                return Err(d);
            }
        }
    };
    let source = Source::new(name, text);
    load_machine(&source.text).map_err(|errs| {
        let mut d = Diagnostics::new();
        d.extend(&source, errs);
        d
    })
}

/// Generates the G-code for a compiled protocol.
pub fn gcode(c: &Compiled, opts: codegen::Options) -> Result<Program, Diagnostics> {
    codegen::generate(&c.plan, &c.machine, opts).map_err(|errs| {
        let mut d = Diagnostics::new();
        d.extend(&c.source, errs);
        d
    })
}
