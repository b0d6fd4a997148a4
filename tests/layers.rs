//! The layering rules of ARCHITECTURE.md ("Architecture invariants"), checked on the source:
//! which module may name which. A rule a file breaks fails here with the file, the line and
//! the rule, so a shortcut across layers cannot land unnoticed.

use std::fs;
use std::path::{Path, PathBuf};

/// One rule: files under `under` (but not those in `except`) never name `crate::<m>` for a
/// module `m` in `forbidden`.
struct Rule {
    why: &'static str,
    under: &'static [&'static str],
    except: &'static [&'static str],
    forbidden: &'static [&'static str],
}

const RULES: &[Rule] = &[
    Rule {
        why: "the host's firmware vocabulary is a leaf: it names no other labrun module",
        under: &["rrf"],
        except: &[],
        forbidden: &[
            "backend", "cli", "codegen", "diag", "draw", "driver", "exec", "guard", "machine",
            "plan", "server", "sim", "span", "syntax", "trials", "units", "vision", "yamlspan",
        ],
    },
    Rule {
        why: "the host's transports, executor and guard never use the simulator (the test oracle)",
        under: &["backend", "exec", "guard"],
        except: &[],
        forbidden: &["sim", "server", "trials", "cli"],
    },
    Rule {
        why: "the motion guard imports nothing from the I/O layer",
        under: &["guard"],
        except: &[],
        forbidden: &["backend", "exec", "vision", "driver"],
    },
    Rule {
        why: "vision is judged by the simulator's frames, never built from it: it names no \
              simulator, transport or runtime module",
        under: &["vision"],
        except: &[],
        forbidden: &["sim", "server", "trials", "cli", "exec", "backend"],
    },
    Rule {
        why: "the compile stages and their pictures depend on no I/O, runtime or simulator module",
        under: &["syntax", "plan", "codegen", "draw"],
        except: &[],
        forbidden: &[
            "backend", "exec", "sim", "server", "trials", "cli", "vision", "driver",
        ],
    },
    Rule {
        why: "the test oracle (simulated firmware, world and served boards) shares no code with \
              the host it tests; only the adapters that plug it into the host may",
        under: &["sim", "server"],
        except: &["sim/host.rs", "server/client.rs"],
        forbidden: &["rrf", "backend", "exec", "guard"],
    },
];

fn rust_files(dir: &Path, out: &mut Vec<PathBuf>) {
    let Ok(entries) = fs::read_dir(dir) else {
        return;
    };
    for e in entries.flatten() {
        let p = e.path();
        if p.is_dir() {
            rust_files(&p, out);
        } else if p.extension().is_some_and(|x| x == "rs") {
            out.push(p);
        }
    }
}

/// Every `crate::<module>` a line of code names (comments are skipped: a doc link is no
/// dependency), with its line number.
fn named_modules(text: &str) -> Vec<(usize, String)> {
    let mut out = Vec::new();
    for (i, line) in text.lines().enumerate() {
        let code = match line.find("//") {
            Some(c) => &line[..c],
            None => line,
        };
        let mut rest = code;
        while let Some(at) = rest.find("crate::") {
            let before = rest[..at].chars().next_back();
            rest = &rest[at + "crate::".len()..];
            if before.is_some_and(|c| c.is_alphanumeric() || c == '_') {
                continue; // `labcrate::` or the like
            }
            let name: String = rest
                .chars()
                .take_while(|c| c.is_alphanumeric() || *c == '_')
                .collect();
            if !name.is_empty() {
                out.push((i + 1, name));
            }
        }
        // `use crate::{a, b}` names several at once.
        if let Some(at) = code.find("crate::{") {
            let group = &code[at + "crate::{".len()..];
            let group = group.split('}').next().unwrap_or("");
            for part in group.split(',') {
                let name: String = part
                    .trim()
                    .chars()
                    .take_while(|c| c.is_alphanumeric() || *c == '_')
                    .collect();
                if !name.is_empty() {
                    out.push((i + 1, name));
                }
            }
        }
    }
    out
}

#[test]
fn no_module_names_one_its_layer_forbids() {
    let src = Path::new(env!("CARGO_MANIFEST_DIR")).join("src");
    let mut broken = Vec::new();
    let mut checked = 0;
    for rule in RULES {
        for under in rule.under {
            let mut files = Vec::new();
            rust_files(&src.join(under), &mut files);
            assert!(
                !files.is_empty(),
                "src/{under} has no Rust files: is the rule stale?"
            );
            for f in files {
                let rel = f
                    .strip_prefix(&src)
                    .unwrap()
                    .to_string_lossy()
                    .replace('\\', "/");
                if rule.except.contains(&rel.as_str()) {
                    continue;
                }
                checked += 1;
                let text = fs::read_to_string(&f).unwrap();
                for (line, m) in named_modules(&text) {
                    if rule.forbidden.contains(&m.as_str()) {
                        broken.push(format!("src/{rel}:{line} names crate::{m}: {}", rule.why));
                    }
                }
            }
        }
    }
    assert!(checked > 20, "only {checked} files checked");
    assert!(broken.is_empty(), "{}", broken.join("\n"));
}

#[test]
fn the_scanner_sees_every_way_of_naming_a_module() {
    let names = |t: &str| {
        named_modules(t)
            .into_iter()
            .map(|(_, m)| m)
            .collect::<Vec<_>>()
    };
    assert_eq!(names("use crate::sim::Reply;"), ["sim"]);
    assert_eq!(
        names("let x = crate::backend::serial::parse(t);"),
        ["backend"]
    );
    assert_eq!(
        names("use crate::{sim, backend::Gantry};"),
        ["sim", "backend"]
    );
    assert_eq!(names("/// see [`crate::sim::Bench`]"), Vec::<String>::new());
    assert_eq!(
        names("f(); // crate::sim is named in a comment"),
        Vec::<String>::new()
    );
    assert_eq!(names("use labcrate::sim;"), Vec::<String>::new());
}
