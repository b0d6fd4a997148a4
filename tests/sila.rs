//! `labrun serve --sila` against two independent SiLA 2 implementations from PyPI, the
//! `sila2` reference client and `unitelabs-sila`, installed by `scripts/setup.sh` into
//! `target/sila-venv` (or the Python named by `LABRUN_SILA_PYTHON`). The feature definitions
//! are checked against the standard's schema with Debian's xmllint, and their protobuf
//! against the standard's own FDL-to-proto stylesheet. No test uses a client of labrun's.
#![cfg(feature = "sila")]

mod common;

use std::io::BufRead;
use std::path::{Path, PathBuf};
use std::process::{Child, Command, Stdio};

use serde_json::Value;

fn python() -> PathBuf {
    let p = std::env::var_os("LABRUN_SILA_PYTHON")
        .map(PathBuf::from)
        .unwrap_or_else(|| common::root().join("target/sila-venv/bin/python"));
    assert!(
        p.exists(),
        "the SiLA 2 test clients are not installed ({}): run scripts/setup.sh",
        common::rel(&p).display()
    );
    p
}

fn py(args: &[&str], stdin: Option<&[u8]>) -> String {
    let mut child = Command::new(python())
        .args(args)
        .current_dir(common::root())
        .stdin(Stdio::piped())
        .stdout(Stdio::piped())
        .stderr(Stdio::piped())
        .spawn()
        .unwrap();
    {
        use std::io::Write;
        let mut i = child.stdin.take().unwrap();
        if let Some(b) = stdin {
            i.write_all(b).unwrap();
        }
    }
    let out = child.wait_with_output().unwrap();
    assert!(
        out.status.success(),
        "python {args:?} failed:\n{}",
        String::from_utf8_lossy(&out.stderr)
    );
    String::from_utf8(out.stdout).unwrap()
}

/// The directory of the schema the `sila2` package ships (sila_base's).
fn xsd_dir() -> PathBuf {
    PathBuf::from(
        py(
            &[
                "-c",
                "import pathlib, sila2.resources.xsd as x; print(pathlib.Path(x.__file__).parent)",
            ],
            None,
        )
        .trim(),
    )
}

/// `labrun serve --sila` as a process, on free ports.
struct Served {
    child: Child,
    port: u16,
    uuid: String,
}

impl Served {
    fn start(runs: &Path, extra: &[&str]) -> Served {
        Served::start_on("127.0.0.1:0", runs, extra)
    }

    fn start_on(sila: &str, runs: &Path, extra: &[&str]) -> Served {
        let child = Command::new(env!("CARGO_BIN_EXE_labrun"))
            .current_dir(common::root())
            .args(["serve", "--listen", "127.0.0.1:0", "--sila", sila])
            .args(extra)
            .arg("--runs")
            .arg(runs)
            .stdin(Stdio::null())
            .stdout(Stdio::piped())
            .stderr(Stdio::null())
            .spawn()
            .unwrap();
        // Owned at once, so that a failed assertion below still kills and reaps it.
        let mut served = Served {
            child,
            port: 0,
            uuid: String::new(),
        };
        let mut out = std::io::BufReader::new(served.child.stdout.take().unwrap());
        let mut said = String::new();
        loop {
            let mut line = String::new();
            assert!(
                out.read_line(&mut line).unwrap_or(0) > 0,
                "labrun serve ended before it served SiLA 2:\n{said}"
            );
            said.push_str(&line);
            if let Some(rest) = line.trim().strip_prefix("labrun serve: SiLA 2 server on ") {
                let (addr, rest) = rest.split_once(' ').unwrap();
                served.port = addr.rsplit_once(':').unwrap().1.parse().unwrap();
                served.uuid = rest
                    .strip_prefix("(server UUID ")
                    .unwrap()
                    .split(')')
                    .next()
                    .unwrap()
                    .to_owned();
                // The rest of what it prints is not read; keep the pipe drained.
                std::thread::spawn(move || for _ in out.lines() {});
                return served;
            }
        }
    }

    /// SIGINT, as Ctrl-C: the server stops cleanly.
    fn stop(mut self) {
        let pid = nix::unistd::Pid::from_raw(self.child.id() as i32);
        nix::sys::signal::kill(pid, nix::sys::signal::Signal::SIGINT).unwrap();
        let status = self.child.wait().unwrap();
        assert!(status.success(), "{status:?}");
    }
}

impl Drop for Served {
    fn drop(&mut self) {
        let _ = self.child.kill();
        let _ = self.child.wait();
    }
}

#[test]
fn every_feature_definition_is_valid_against_the_sila_schema_and_its_proto_is_the_standards() {
    let dir = common::root().join("src/sila/features");
    let mut on_disk: Vec<String> = std::fs::read_dir(&dir)
        .unwrap()
        .map(|e| e.unwrap().file_name().to_string_lossy().into_owned())
        .collect();
    on_disk.sort();
    let mut served: Vec<String> = labrun::sila::FEATURES
        .iter()
        .map(|f| format!("{}.sila.xml", f.identifier.split('/').nth(2).unwrap()))
        .collect();
    served.sort();
    assert_eq!(
        on_disk, served,
        "every definition in features/ is served, and only those"
    );
    let xsd = xsd_dir().join("FeatureDefinition.xsd");
    for f in &on_disk {
        let out = Command::new("xmllint")
            .args(["--noout", "--schema"])
            .arg(&xsd)
            .arg(dir.join(f))
            .output()
            .expect("xmllint (Debian's libxml2-utils) is installed by scripts/setup.sh");
        assert!(
            out.status.success(),
            "{f} is not a valid feature definition:\n{}",
            String::from_utf8_lossy(&out.stderr)
        );
    }
    // A definition that breaks the schema is refused: the check can fail.
    let bad = tempfile::NamedTempFile::new().unwrap();
    let text = std::fs::read_to_string(dir.join("SimulationController.sila.xml")).unwrap();
    std::fs::write(bad.path(), text.replace("<Observable>No</Observable>", "")).unwrap();
    let out = Command::new("xmllint")
        .args(["--noout", "--schema"])
        .arg(&xsd)
        .arg(bad.path())
        .output()
        .unwrap();
    assert!(!out.status.success());
    // The committed protobuf is what the standard's stylesheet makes of each definition.
    py(&["scripts/fdl2proto.py", "--check"], None);
}

/// What `labrun check` would say of the protocol at `path`: its step count and its problems'
/// codes.
fn checked(path: &str) -> (usize, Vec<String>) {
    let bytes = std::fs::read(common::root().join(path)).unwrap();
    let machine = labrun::driver::resolve_machine(
        "benchtop",
        Path::new(""),
        None,
        &labrun::diag::Source::new("--machine", ""),
    )
    .unwrap();
    match labrun::driver::compile_for_bench(
        "protocol.proto",
        &bytes,
        labrun::syntax::Format::Proto,
        &machine,
        "benchtop",
    ) {
        Ok(c) => (c.plan.steps.len(), c.warnings.codes()),
        Err(d) => (0, d.codes()),
    }
}

fn assert_client_saw_the_bench(out: &Value, served: &Served) {
    let client = out["client"].as_str().unwrap();
    let ids: Vec<&str> = labrun::sila::FEATURES
        .iter()
        .map(|f| f.identifier)
        .collect();
    let features = out["features"].as_object().unwrap();
    assert_eq!(
        features
            .keys()
            .map(String::as_str)
            .collect::<Vec<_>>()
            .len(),
        ids.len()
    );
    for id in &ids {
        let f = &features[*id];
        assert_eq!(
            f["schema_valid"], true,
            "{client}: {id}: {}",
            f["schema_errors"]
        );
        assert_eq!(f["identifier"], id.split('/').nth(2).unwrap());
        // Every property was read.
        let props = f["properties"].as_array().unwrap();
        assert_eq!(
            f["values"].as_object().unwrap().len(),
            props.len(),
            "{client}: {id}"
        );
    }
    let service = &features["org.silastandard/core/SiLAService/v1"]["values"];
    assert_eq!(service["ServerUUID"], served.uuid.as_str(), "{client}");
    assert_eq!(service["ServerType"], "LabrunBench");
    assert_eq!(service["ServerVersion"], env!("CARGO_PKG_VERSION"));
    assert_eq!(service["ImplementedFeatures"], serde_json::json!(ids));
    assert!(service["ServerVendorURL"]
        .as_str()
        .unwrap()
        .starts_with("http://127.0.0.1:"));
    assert_eq!(
        features["org.silastandard/core/SimulationController/v1"]["values"]["SimulationMode"],
        true
    );

    let calls = &out["calls"];
    let (steps, codes) = checked("protocols/minimal.proto");
    assert_eq!(calls["check_valid"]["Valid"], true, "{client}");
    assert_eq!(calls["check_valid"]["StepCount"], steps as u64, "{client}");
    let got: Vec<&str> = calls["check_valid"]["Diagnostics"]
        .as_array()
        .unwrap()
        .iter()
        .map(|d| d["Code"].as_str().unwrap())
        .collect();
    assert_eq!(got, codes, "{client}: the warnings `labrun check` gives");

    let (_, codes) = checked("protocols/invalid/missing_into.proto");
    let bad = &calls["check_invalid"];
    assert_eq!(bad["Valid"], false, "{client}");
    assert_eq!(bad["StepCount"], 0);
    let diags = bad["Diagnostics"].as_array().unwrap();
    let got: Vec<&str> = diags.iter().map(|d| d["Code"].as_str().unwrap()).collect();
    assert_eq!(got, codes, "{client}: the problems `labrun check` finds");
    for d in diags {
        // The line and column are where the drawn report says the problem is.
        let rendered = d["Rendered"].as_str().unwrap();
        let at = format!("[protocol.proto:{}:{}]", d["Line"], d["Column"]);
        assert!(rendered.contains(&at), "{client}: {at} not in\n{rendered}");
        assert!(d["Line"].as_u64().unwrap() >= 1);
        assert!(!d["Message"].as_str().unwrap().is_empty());
        assert_eq!(d["Severity"], "error");
    }

    assert_eq!(
        calls["unimplemented"]["identifier"], "UnimplementedFeature",
        "{client}"
    );
    assert_eq!(
        calls["real_mode"]["identifier"], "StartRealModeFailed",
        "{client}"
    );
}

const CERTIFICATE: &str = r#"
import sys
from cryptography import x509
cert = x509.load_pem_x509_certificate(open(sys.argv[1], "rb").read())
ext = cert.extensions.get_extension_for_oid(x509.ObjectIdentifier("1.3.6.1.4.1.58583"))
sans = cert.extensions.get_extension_for_class(x509.SubjectAlternativeName).value
print(ext.value.value.decode("ascii"))
print(" ".join(sorted(str(n.value) for n in sans)))
"#;

#[test]
fn both_sila_clients_read_every_property_and_definition_and_check_protocols_with_tls_and_without() {
    for tls in [true, false] {
        let runs = tempfile::tempdir().unwrap();
        let served = Served::start(runs.path(), if tls { &[] } else { &["--insecure"] });
        let port = served.port.to_string();
        let cert = runs.path().join("sila-server.crt");
        assert_eq!(cert.exists(), tls);
        if tls {
            // The certificate carries the server's UUID where the standard puts it, and the
            // names a local client reaches it by, as a third party reads them.
            let said = py(&["-c", CERTIFICATE, cert.to_str().unwrap()], None);
            let (uuid, names) = said.trim().split_once('\n').unwrap();
            assert_eq!(uuid, served.uuid);
            for n in ["127.0.0.1", "::1", "localhost"] {
                assert!(names.split(' ').any(|x| x == n), "{n} not in {names}");
            }
        }
        for client in ["sila2", "unitelabs"] {
            let mut args = vec![
                "tests/sila/clients.py",
                client,
                "127.0.0.1",
                &port,
                "protocols/minimal.proto",
                "protocols/invalid/missing_into.proto",
            ];
            if tls {
                args.push(cert.to_str().unwrap());
            }
            let out: Value = serde_json::from_str(&py(&args, None)).unwrap();
            assert_eq!(out["client"], client);
            assert_client_saw_the_bench(&out, &served);
        }
        served.stop();
        if tls {
            // Made once: the next start presents the same certificate.
            let before = std::fs::read(&cert).unwrap();
            let again = Served::start(runs.path(), &[]);
            assert_eq!(std::fs::read(&cert).unwrap(), before);
            again.stop();
        }
    }
}

#[test]
fn hostile_requests_get_sila_errors_and_the_server_answers_after_them() {
    let runs = tempfile::tempdir().unwrap();
    let served = Served::start(runs.path(), &["--insecure"]);
    let minimal = std::fs::read(common::root().join("protocols/minimal.proto")).unwrap();
    let out = py(
        &["tests/sila/raw.py", "127.0.0.1", &served.port.to_string()],
        Some(&minimal),
    );
    let out: Value = serde_json::from_str(&out).unwrap();
    let runner = "org.labrun/protocol/ProtocolRunner/v1/Command/CheckProtocol/Parameter/";
    let service = "org.silastandard/core/SiLAService/v1/Command/";
    for (case, parameter) in [
        ("check_missing_parameters", format!("{runner}ProtocolText")),
        ("check_missing_format", format!("{runner}Format")),
        ("check_unknown_format", format!("{runner}Format")),
        ("check_too_long", format!("{runner}ProtocolText")),
        (
            "name_too_long",
            format!("{service}SetServerName/Parameter/ServerName"),
        ),
        (
            "name_missing",
            format!("{service}SetServerName/Parameter/ServerName"),
        ),
        (
            "definition_not_an_identifier",
            format!("{service}GetFeatureDefinition/Parameter/FeatureIdentifier"),
        ),
    ] {
        let r = &out[case];
        assert_eq!(r["code"], "ABORTED", "{case}: {r}");
        assert_eq!(r["sila"], "validationError", "{case}: {r}");
        assert_eq!(r["parameter"], parameter.as_str(), "{case}");
    }
    assert_eq!(
        out["definition_unimplemented"]["sila"],
        "definedExecutionError"
    );
    assert_eq!(
        out["definition_unimplemented"]["errorIdentifier"],
        "org.silastandard/core/SiLAService/v1/DefinedExecutionError/UnimplementedFeature"
    );
    // What is no SiLA request at all gets gRPC's own errors, not a hang or a crash.
    assert_eq!(out["check_far_too_long"]["code"], "OUT_OF_RANGE");
    assert_eq!(out["check_malformed_protobuf"]["code"], "INTERNAL");
    assert_eq!(out["check_not_utf8"]["code"], "INTERNAL");
    assert_eq!(out["unknown_method"]["code"], "UNIMPLEMENTED");
    assert_eq!(out["check_after_all_that"]["code"], "OK");
    served.stop();
}

const RENAME: &str = r#"
import sys
from sila2.client import SilaClient
c = SilaClient("127.0.0.1", int(sys.argv[1]), insecure=True)
if len(sys.argv) > 2:
    c.SiLAService.SetServerName(sys.argv[2])
print(c.SiLAService.ServerUUID.get())
print(c.SiLAService.ServerName.get())
"#;

#[test]
fn the_servers_uuid_and_name_are_kept_across_restarts_and_a_broken_identity_is_refused() {
    let runs = tempfile::tempdir().unwrap();
    let served = Served::start(runs.path(), &["--insecure"]);
    let name = "Bench 7 — cold room";
    let said = py(&["-c", RENAME, &served.port.to_string(), name], None);
    assert_eq!(said, format!("{}\n{name}\n", served.uuid));
    let uuid = served.uuid.clone();
    served.stop();

    let again = Served::start(runs.path(), &["--insecure"]);
    assert_eq!(again.uuid, uuid);
    let said = py(&["-c", RENAME, &again.port.to_string()], None);
    assert_eq!(said, format!("{uuid}\n{name}\n"));
    again.stop();

    // An identity file that is not one stops the server, and is left as it was.
    let file = runs.path().join("sila-server.json");
    std::fs::write(&file, "{\"uuid\": 7}").unwrap();
    let out = Command::new(env!("CARGO_BIN_EXE_labrun"))
        .current_dir(common::root())
        .args([
            "serve",
            "--listen",
            "127.0.0.1:0",
            "--sila",
            "127.0.0.1:0",
            "--insecure",
            "--runs",
        ])
        .arg(runs.path())
        .stdin(Stdio::null())
        .output()
        .unwrap();
    assert_eq!(out.status.code(), Some(1));
    let err = String::from_utf8_lossy(&out.stderr);
    assert!(err.contains("labrun::sila::identity"), "{err}");
    assert_eq!(std::fs::read_to_string(&file).unwrap(), "{\"uuid\": 7}");
}

/// `labrun status RUN --json`'s tubes, as (tube, place): what the run's journal says, read
/// by the command line, not by the server.
fn journal_ledger(runs: &Path, run: &str) -> Vec<(String, String)> {
    let out = Command::new(env!("CARGO_BIN_EXE_labrun"))
        .args(["status", "--json"])
        .arg(runs.join(run))
        .output()
        .unwrap();
    assert!(
        out.status.success(),
        "{}",
        String::from_utf8_lossy(&out.stderr)
    );
    let v: Value = serde_json::from_slice(&out.stdout).unwrap();
    v["tubes"]
        .as_array()
        .unwrap()
        .iter()
        .map(|t| {
            (
                t["tube"].as_str().unwrap().to_owned(),
                t["at"].as_str().unwrap().to_owned(),
            )
        })
        .collect()
}

fn ledger_of(v: &Value) -> Vec<(String, String)> {
    v.as_array()
        .unwrap()
        .iter()
        .map(|t| {
            (
                t["Tube"].as_str().unwrap().to_owned(),
                t["Location"].as_str().unwrap().to_owned(),
            )
        })
        .collect()
}

fn finished_successfully(status: &Value) -> bool {
    // sila2 names the status, unitelabs gives its number.
    let s = status.as_str().unwrap();
    s.ends_with("finishedSuccessfully") || s == "2"
}

#[test]
fn both_sila_clients_run_protocols_answer_the_operator_cancel_and_pause() {
    let runs = tempfile::tempdir().unwrap();
    let served = Served::start(runs.path(), &["--insecure"]);
    let (steps, _) = checked("protocols/minimal.proto");
    for client in ["sila2", "unitelabs"] {
        let root = common::root().to_str().unwrap();
        let out = py(
            &[
                "tests/sila/runs.py",
                client,
                "127.0.0.1",
                &served.port.to_string(),
                root,
            ],
            None,
        );
        let out: Value = serde_json::from_str(&out).unwrap();

        // minimal.proto: every step as it finished, in order, then the final ledger, the
        // one its journal holds.
        let m = &out["minimal"];
        let progress = m["progress"].as_array().unwrap();
        assert_eq!(progress.len(), steps, "{client}");
        for (i, p) in progress.iter().enumerate() {
            assert_eq!(p["Kind"], "step", "{client}");
            assert_eq!(p["StepNumber"], i as u64 + 1, "{client}");
            assert_eq!(p["StepCount"], steps as u64, "{client}");
        }
        let t: Vec<f64> = progress
            .iter()
            .map(|p| p["MachineSeconds"].as_f64().unwrap())
            .collect();
        assert!(t.windows(2).all(|w| w[0] <= w[1]), "{client}: {t:?}");
        let run = m["RunId"].as_str().unwrap();
        assert_eq!(
            ledger_of(&m["Ledger"]),
            journal_ledger(runs.path(), run),
            "{client}"
        );
        assert!(ledger_of(&m["Ledger"])
            .iter()
            .any(|(t, at)| t == "sample" && at == "rack.A1"));

        // balance_demo.proto by name: each prompt answered, as BenchState showed it.
        let o = &out["operator"];
        let answered = o["answered"].as_array().unwrap();
        assert!(
            answered[0]
                .as_str()
                .unwrap()
                .starts_with("Fill an empty tube with 450 uL water"),
            "{client}: {answered:?}"
        );
        for (a, s) in answered.iter().zip(o["states"].as_array().unwrap()) {
            assert_eq!(&s["Prompt"], a, "{client}");
        }
        let run = o["RunId"].as_str().unwrap();
        assert!(run.ends_with("balance_demo"), "{run}");
        assert_eq!(ledger_of(&o["Ledger"]), journal_ledger(runs.path(), run));

        // Cancelled: the safe stop, journalled; the execution and its controllers say so.
        let c = &out["cancel"];
        // Named by the code the run stopped with, as its journal records it.
        assert_eq!(
            c["result"]["identifier"], "ExecInterrupted",
            "{client}: {c}"
        );
        assert!(c["result"]["text"]
            .as_str()
            .unwrap()
            .contains("stopped safely"));
        assert_eq!(
            c["cancel_again"]["identifier"],
            "InvalidCommandExecutionUUID"
        );
        assert_eq!(
            c["pause_cancelled"]["identifier"],
            "InvalidCommandExecutionUUID"
        );
        assert_eq!(c["answer_nobody"]["identifier"], "NoPromptWaiting");
        assert_eq!(c["bench"]["RunId"], "", "{client}: the bench is idle again");
        let run = c["result"]["text"]
            .as_str()
            .unwrap()
            .split_whitespace()
            .find(|w| w.starts_with("20"))
            .unwrap()
            .to_owned();
        let journal =
            std::fs::read_to_string(runs.path().join(&run).join("journal.jsonl")).unwrap();
        let last: Value = serde_json::from_str(journal.lines().last().unwrap()).unwrap();
        assert_eq!(last["ev"], "stop", "{client}");
        assert_eq!(last["code"], "labrun::exec::interrupted");
        assert_eq!(
            ledger_of(&c["bench"]["Ledger"]),
            journal_ledger(runs.path(), &run)
        );

        // Paused: no step goes by while it is held; resumed, it runs to its end.
        let p = &out["pause"];
        let held = p["held"].as_array().unwrap();
        assert_eq!(held[0], held[1], "{client}: a step went by while paused");
        assert!(held[0].as_u64().unwrap() < steps as u64);
        assert_eq!(p["pause_again"]["identifier"], "InvalidCommandState");
        assert!(finished_successfully(&p["status"]), "{client}: {p}");

        let inv = &out["invalid"];
        assert_eq!(inv["identifier"], "PlanUnknownTube", "{client}");
        assert!(inv["text"]
            .as_str()
            .unwrap()
            .contains("labrun::plan::unknown_tube at 3:19"));
    }
    served.stop();
}

#[test]
fn both_sila_clients_find_the_server_by_discovery_and_trust_the_certificate_it_announces() {
    let runs = tempfile::tempdir().unwrap();
    // On every interface, as a bench on a lab's network is.
    let served = Served::start_on("0.0.0.0:0", runs.path(), &[]);
    for client in ["sila2", "unitelabs"] {
        let out = py(&["tests/sila/discover.py", client, &served.uuid], None);
        let out: Value = serde_json::from_str(&out).unwrap();
        assert_eq!(out["uuid"], served.uuid.as_str(), "{client}: {out}");
        assert_eq!(out["port"], served.port, "{client}");
        assert_eq!(out["name"], "labrun bench", "{client}");
        let address: std::net::IpAddr = out["address"].as_str().unwrap().parse().unwrap();
        assert!(!address.is_unspecified(), "{client}: {address}");
    }
    served.stop();

    // Without discovery, nothing is announced: the client's search times out.
    let quiet = Served::start_on("0.0.0.0:0", runs.path(), &["--no-discovery"]);
    let out = Command::new(python())
        .args(["tests/sila/discover.py", "unitelabs", &quiet.uuid])
        .env("DISCOVERY_TIMEOUT_S", "3")
        .current_dir(common::root())
        .output()
        .unwrap();
    assert!(!out.status.success());
    assert!(String::from_utf8_lossy(&out.stderr).contains("TimeoutError"));
    quiet.stop();
}

#[test]
fn the_orchestrator_example_finds_two_benches_and_runs_a_protocol_on_both_at_once() {
    let (a, b) = (tempfile::tempdir().unwrap(), tempfile::tempdir().unwrap());
    let one = Served::start_on("0.0.0.0:0", a.path(), &[]);
    let two = Served::start_on("0.0.0.0:0", b.path(), &[]);
    let out = py(
        &[
            "examples/orchestrate/orchestrate.py",
            "balance_demo.proto",
            "--uuid",
            &one.uuid,
            "--uuid",
            &two.uuid,
        ],
        None,
    );
    let out: Value = serde_json::from_str(&out).unwrap();
    for (served, runs) in [(&one, a.path()), (&two, b.path())] {
        let bench = &out["benches"][&served.uuid];
        let run = bench["run"].as_str().unwrap();
        assert!(run.ends_with("balance_demo"), "{out}");
        // Each bench's ledger is the one its own journal holds.
        let ledger: Vec<(String, String)> = bench["ledger"]
            .as_object()
            .unwrap()
            .iter()
            .map(|(t, at)| (t.clone(), at.as_str().unwrap().to_owned()))
            .collect();
        let mut journal = journal_ledger(runs, run);
        journal.sort();
        let mut ledger = ledger;
        ledger.sort();
        assert_eq!(ledger, journal);
    }
    one.stop();
    two.stop();
}

#[test]
fn fifty_subscribers_and_a_thousand_hostile_requests_leave_the_run_under_way_untouched() {
    let runs = tempfile::tempdir().unwrap();
    let served = Served::start(runs.path(), &["--insecure"]);
    let root = common::root().to_str().unwrap();
    let out = py(
        &[
            "tests/sila/load.py",
            "127.0.0.1",
            &served.port.to_string(),
            root,
        ],
        None,
    );
    let out: Value = serde_json::from_str(&out).unwrap();
    let results = out["results"].as_array().unwrap();
    assert_eq!(results.len(), 1000);
    for r in results {
        let case = r["case"].as_str().unwrap();
        match r["code"].as_str().unwrap() {
            // A SiLA error, well formed: the standard's answer to a bad request.
            "ABORTED" => assert!(r["sila"].is_string(), "{r}"),
            // What is no protobuf at all: tonic's own clean refusal.
            "INTERNAL" => assert!(matches!(case, "malformed" | "truncated"), "{r}"),
            "OK" => assert_eq!(case, "corpus_run", "{r}"),
            other => panic!("{case}: {other}: {r}"),
        }
    }
    let of = |case: &'static str| results.iter().filter(move |r| r["case"] == case);
    // Every hostile protocol is refused with a defined error, that of its first problem's
    // code, and never queued.
    let defined = run_protocol_errors();
    assert!(of("corpus_result").count() >= 100);
    for r in of("corpus_result") {
        assert_eq!(r["sila"], "definedExecutionError", "{r}");
        let id = r["id"].as_str().unwrap().rsplit('/').next().unwrap();
        assert!(defined.iter().any(|d| d == id), "{id} is not defined: {r}");
    }
    for r in of("cancelled_result") {
        assert!(
            r["id"].as_str().unwrap().ends_with("/ExecInterrupted"),
            "{r}"
        );
    }
    for case in ["unknown_info", "unknown_intermediate", "unknown_result"] {
        assert!(of(case).all(|r| r["sila"] == "frameworkError"), "{case}");
    }
    assert!(of("oversized").all(|r| r["sila"] == "validationError"));

    // The run went on through all of it, to its end, its ledger the one its journal holds.
    let main = &out["main"];
    assert!(finished_successfully(&main["status"]), "{main}");
    assert!(
        main["ended_s"].as_f64().unwrap() > out["hostile_s"].as_f64().unwrap(),
        "the run ended before the hostile requests did: {out}"
    );
    let (steps, _) = checked("protocols/dna_extraction.proto");
    assert_eq!(main["steps"], steps as u64);
    assert!(main["prompts"].as_u64().unwrap() > 0);
    let mut ledger: Vec<(String, String)> = main["ledger"]
        .as_object()
        .unwrap()
        .iter()
        .map(|(t, at)| (t.clone(), at.as_str().unwrap().to_owned()))
        .collect();
    ledger.sort();
    let mut journal = journal_ledger(runs.path(), main["run"].as_str().unwrap());
    journal.sort();
    assert_eq!(ledger, journal);
    // Every subscriber followed the bench throughout.
    for (i, n) in out["subscribers"].as_array().unwrap().iter().enumerate() {
        assert!(n.as_u64().unwrap() >= 10, "subscriber {i} saw {n} states");
    }
    served.stop();
}

/// The defined execution errors `RunProtocol` names, each checked to be defined in the
/// feature (the schema does not check that a command's error is defined).
fn run_protocol_errors() -> Vec<String> {
    let text =
        std::fs::read_to_string(common::root().join("src/sila/features/ProtocolRunner.sila.xml"))
            .unwrap();
    let doc = roxmltree::Document::parse(&text).unwrap();
    let id = |n: roxmltree::Node| {
        n.children()
            .find(|c| c.has_tag_name("Identifier"))
            .and_then(|c| c.text())
            .unwrap_or_default()
            .to_owned()
    };
    let defined: Vec<String> = doc
        .root_element()
        .children()
        .filter(|n| n.has_tag_name("DefinedExecutionError"))
        .map(id)
        .collect();
    let run = doc
        .root_element()
        .children()
        .find(|n| n.has_tag_name("Command") && id(*n) == "RunProtocol")
        .unwrap();
    let named: Vec<String> = run
        .children()
        .filter(|n| n.has_tag_name("DefinedExecutionErrors"))
        .flat_map(|n| n.children().filter(|c| c.has_tag_name("Identifier")))
        .filter_map(|c| c.text().map(str::to_owned))
        .collect();
    for n in &named {
        assert!(
            defined.contains(n),
            "RunProtocol names {n}, which is not defined"
        );
    }
    named
}

#[test]
fn every_labrun_code_is_a_defined_error_of_run_protocol() {
    // The definition holds what scripts/sila_codes.py makes of the codes in src/.
    let out = Command::new("python3")
        .args(["scripts/sila_codes.py", "--check"])
        .current_dir(common::root())
        .output()
        .unwrap();
    assert!(
        out.status.success(),
        "{}",
        String::from_utf8_lossy(&out.stderr)
    );
    // And, searched here apart from that script, every code a stage names is one of them.
    let named = run_protocol_errors();
    let mut codes = std::collections::BTreeSet::new();
    let mut stack = vec![common::root().join("src")];
    while let Some(dir) = stack.pop() {
        for e in std::fs::read_dir(dir).unwrap() {
            let p = e.unwrap().path();
            if p.is_dir() {
                stack.push(p);
            } else if p.extension().is_some_and(|x| x == "rs") {
                let text = std::fs::read_to_string(&p).unwrap();
                for (i, _) in text.match_indices("labrun::") {
                    let rest = &text[i + "labrun::".len()..];
                    let end = rest
                        .find(|c: char| {
                            !(c.is_ascii_lowercase() || c.is_ascii_digit() || c == '_' || c == ':')
                        })
                        .unwrap_or(rest.len());
                    let parts: Vec<&str> = rest[..end].split("::").collect();
                    if let [stage, name] = parts.as_slice() {
                        if !stage.is_empty() && !name.is_empty() && !stage.contains(':') {
                            codes.insert(format!("labrun::{stage}::{name}"));
                        }
                    }
                }
            }
        }
    }
    assert!(codes.len() > 100, "{}", codes.len());
    for c in &codes {
        let id: String = c
            .split("::")
            .skip(1)
            .flat_map(|p| p.split('_'))
            .map(|w| w[..1].to_ascii_uppercase() + &w[1..])
            .collect();
        assert!(
            named.contains(&id),
            "{c} ({id}) is not a defined error of RunProtocol"
        );
    }
}

/// The G-code lines a run sent, in order, from its journal.
fn sent_gcode(run_dir: &Path) -> Vec<String> {
    std::fs::read_to_string(run_dir.join("journal.jsonl"))
        .unwrap()
        .lines()
        .filter_map(|l| serde_json::from_str::<Value>(l).ok())
        .filter(|r| r["ev"] == "sent")
        .map(|r| r["gcode"].as_str().unwrap().to_owned())
        .collect()
}

const RUN_BY_NAME: &str = r#"
import os, sys, time
from sila2.client import SilaClient
c = SilaClient("127.0.0.1", int(sys.argv[1]), insecure=True)
ex = c.ProtocolRunner.RunProtocol(ProtocolText="", ProtocolName=sys.argv[2], Format="proto")
if len(sys.argv) > 3:
    # Gone mid-run, without a word: the connection just drops.
    for n, _ in enumerate(ex.subscribe_to_intermediate_responses()):
        if n == int(sys.argv[3]):
            print(c.ProtocolRunner.BenchState.get().RunId, flush=True)
            os._exit(0)
while not ex.done:
    time.sleep(0.05)
print(ex.get_responses().RunId)
"#;

#[test]
fn a_run_through_sila_sends_the_same_gcode_and_ends_as_labrun_file_with_the_same_seed() {
    let runs = tempfile::tempdir().unwrap();
    let served = Served::start(runs.path(), &["--insecure", "--seed", "9"]);
    let said = py(
        &["-c", RUN_BY_NAME, &served.port.to_string(), "minimal.proto"],
        None,
    );
    let run = said.trim().to_owned();
    served.stop();
    assert_same_as_labrun_file(runs.path(), &run, "9");
}

/// Run `run` under `runs` sent the G-code `labrun protocols/minimal.proto --seed SEED`
/// sends, and ended with its ledger.
fn assert_same_as_labrun_file(runs: &Path, run: &str, seed: &str) {
    let cli = tempfile::tempdir().unwrap();
    let out = Command::new(env!("CARGO_BIN_EXE_labrun"))
        .current_dir(common::root())
        .args(["protocols/minimal.proto", "--seed", seed, "--runs"])
        .arg(cli.path())
        .stdin(Stdio::null())
        .output()
        .unwrap();
    assert!(
        out.status.success(),
        "{}",
        String::from_utf8_lossy(&out.stderr)
    );
    let cli_run = std::fs::read_dir(cli.path())
        .unwrap()
        .map(|e| e.unwrap().path())
        .find(|p| p.join("journal.jsonl").is_file())
        .unwrap();
    let (a, b) = (sent_gcode(&runs.join(run)), sent_gcode(&cli_run));
    assert!(a.len() > 50, "{}", a.len());
    assert_eq!(a, b, "the G-code run {run} sent differs from labrun FILE's");
    assert_eq!(
        journal_ledger(runs, run),
        journal_ledger(cli.path(), cli_run.file_name().unwrap().to_str().unwrap())
    );
}

#[test]
fn a_client_that_disconnects_mid_run_changes_nothing() {
    let runs = tempfile::tempdir().unwrap();
    let served = Served::start(runs.path(), &["--insecure"]);
    // The client starts minimal.proto and vanishes after its third step.
    let said = py(
        &[
            "-c",
            RUN_BY_NAME,
            &served.port.to_string(),
            "minimal.proto",
            "2",
        ],
        None,
    );
    let run = said.trim().to_owned();
    let journal = runs.path().join(&run).join("journal.jsonl");
    let deadline = std::time::Instant::now() + std::time::Duration::from_secs(60);
    let last = loop {
        let text = std::fs::read_to_string(&journal).unwrap_or_default();
        let last: Option<Value> = text
            .lines()
            .last()
            .and_then(|l| serde_json::from_str(l).ok());
        if let Some(l) = last.filter(|l| l["ev"] == "end" || l["ev"] == "stop") {
            break l;
        }
        assert!(std::time::Instant::now() < deadline, "the run did not end");
        std::thread::sleep(std::time::Duration::from_millis(100));
    };
    assert_eq!(last["ev"], "end", "the run did not finish: {last}");
    // It went as a run nobody watched: the server's first run has its seed, 1.
    assert_same_as_labrun_file(runs.path(), &run, "1");
    // And the server goes on answering: its next run finishes too.
    let said = py(
        &["-c", RUN_BY_NAME, &served.port.to_string(), "minimal.proto"],
        None,
    );
    assert!(runs
        .path()
        .join(said.trim())
        .join("journal.jsonl")
        .is_file());
    served.stop();
}
