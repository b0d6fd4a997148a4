//! `labrun serve`: starts [`crate::web::WebServer`] and waits for Ctrl-C.

use std::path::PathBuf;
use std::sync::atomic::Ordering;

use clap::Args;

use super::{BenchArg, BoardArgs, EXIT_INPUT, EXIT_OK, EXIT_USAGE};
use crate::web::{WebBench, WebOptions, WebServer};

#[derive(Args, Debug)]
pub(crate) struct ServeArgs {
    /// The bench: the built-in simulator (the default), or a board with --port or --duet.
    #[arg(long)]
    sim: bool,
    #[command(flatten)]
    board: BoardArgs,
    #[command(flatten)]
    machine: BenchArg,
    /// HOST:PORT to listen on. Any address but loopback needs a token.
    #[arg(long, value_name = "ADDR", default_value = "127.0.0.1:8080")]
    listen: String,
    /// The token every change must carry (Authorization: Bearer TOKEN); off loopback one
    /// is generated and printed when not given.
    #[arg(long, value_name = "TOKEN")]
    token: Option<String>,
    /// Where run folders are written (as `labrun FILE --runs`).
    #[arg(long, value_name = "DIR", default_value = "runs")]
    runs: PathBuf,
    /// The protocols a client may start by name.
    #[arg(long, value_name = "DIR", default_value = "protocols")]
    protocols: PathBuf,
    /// Seed of the simulated bench for the first run; each run after it adds one.
    #[arg(long, default_value_t = 1)]
    seed: u64,
    /// Run on the wall clock (spins take as long as they say) instead of fast-forward.
    #[arg(long)]
    realtime: bool,
    /// Also serve the bench as a SiLA 2 server on HOST:PORT, for a lab's orchestrator, over
    /// TLS with a self-signed certificate made at the first start. Its UUID and name are kept
    /// in RUNS/sila-server.json, its certificate and key beside it (.crt, .key).
    #[arg(long, value_name = "ADDR")]
    sila: Option<String>,
    /// With --sila: plain HTTP/2, without TLS. For tests and trusted networks only.
    #[arg(long, requires = "sila")]
    insecure: bool,
    /// With --sila: do not announce the server over DNS-SD (`_sila._tcp`); clients must be
    /// given its address.
    #[arg(long, requires = "sila")]
    no_discovery: bool,
}

pub(crate) fn run(a: ServeArgs) -> u8 {
    let bench = match (&a.board.port, &a.board.duet) {
        (Some(p), _) => WebBench::Port(p.clone()),
        (None, Some(u)) => WebBench::Duet(u.clone()),
        (None, None) => WebBench::Sim,
    };
    if bench != WebBench::Sim && a.sim {
        eprintln!("labrun serve: --sim is the built-in simulator; give it or a board (--port, --duet), not both");
        return EXIT_USAGE;
    }
    if bench == WebBench::Sim && a.board.camera.is_some() {
        eprintln!("labrun serve: --camera is a board's camera; the built-in simulator has its own (give --port or --duet)");
        return EXIT_USAGE;
    }
    if bench != WebBench::Sim && a.realtime {
        eprintln!("labrun serve: --realtime paces the built-in simulator; a board runs on the wall clock anyway");
        return EXIT_USAGE;
    }
    if a.token
        .as_deref()
        .is_some_and(|t| t.len() < 16 || t.chars().any(|c| !c.is_ascii_graphic()))
    {
        eprintln!("labrun serve: a token is at least 16 printable characters, with no spaces");
        return EXIT_USAGE;
    }
    let _ = a.sim;
    let sila = a.sila.clone().map(|listen| crate::sila::SilaOptions {
        listen,
        identity: a.runs.join("sila-server.json"),
        page_url: String::new(),
        insecure: a.insecure,
        discovery: !a.no_discovery,
    });
    let opts = WebOptions {
        bench,
        camera: a.board.camera.unwrap_or_else(|| "sim".into()),
        listen: a.listen,
        token: a.token,
        runs: a.runs,
        protocols: a.protocols,
        machine: a.machine.machine.unwrap_or_else(|| "benchtop".into()),
        seed: a.seed,
        realtime: a.realtime,
    };
    let stop = super::stop_flag();
    let server = match WebServer::start(opts) {
        Ok(s) => s,
        Err(e) => {
            eprintln!("{:?}", miette::Report::new(e));
            return EXIT_INPUT;
        }
    };
    let sila = match sila {
        None => None,
        Some(mut o) => {
            o.page_url = format!("{}/", server.url());
            match crate::sila::SilaServer::start(o.clone(), &server) {
                Ok(s) => Some(s),
                Err(e) => {
                    eprintln!("{:?}", miette::Report::new(e));
                    server.shutdown();
                    return EXIT_INPUT;
                }
            }
        }
    };
    match server.token() {
        Some(t) => println!("labrun serve: {}/#token={t}", server.url()),
        None => println!("labrun serve: {}/", server.url()),
    }
    if let Some(s) = &sila {
        match s.certificate() {
            None => println!(
                "labrun serve: SiLA 2 server on {} (server UUID {}); insecure: plain HTTP/2 without TLS, for tests and trusted networks only",
                s.addr(),
                s.uuid()
            ),
            Some(c) => {
                println!(
                    "labrun serve: SiLA 2 server on {} (server UUID {}), over TLS",
                    s.addr(),
                    s.uuid()
                );
                println!(
                    "labrun serve: its self-signed certificate{} is {} (SHA-256 {}); a client trusts the server by taking that file as its root certificate, e.g. sila2's SilaClient(host, port, root_certs=open(FILE, \"rb\").read())",
                    if c.made { ", made now," } else { "" },
                    c.path.display(),
                    c.fingerprint
                );
            }
        }
    }
    // A run this bench was doing when its server (or the power) went, among others.
    for id in server.interrupted() {
        println!("labrun serve: run {id} ended before its last step; the page offers to resume it");
    }
    while !stop.load(Ordering::SeqCst) {
        std::thread::sleep(std::time::Duration::from_millis(100));
    }
    eprintln!("labrun serve: stopping the run under way safely, then the server");
    if let Some(s) = sila {
        s.shutdown();
    }
    server.shutdown();
    EXIT_OK
}
