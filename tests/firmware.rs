//! The simulated RepRapFirmware board: framing, replies, limits, homing, timing, noise, and
//! the whole dry-run G-code of a protocol.
#![cfg(feature = "sim-server")] // needs the whole runtime: the default features

mod common;

use labrun::codegen::Options;
use labrun::driver::{compile_file, gcode};
use labrun::machine::{builtin, load_machine, Machine};
use labrun::rrf::with_line_number;
use labrun::sim::{
    checksum, trapezoid_time, Channel, Config, EventKind, Firmware, ReplyKind, MAX_LINE,
    QUEUE_MOVES,
};
use proptest::prelude::*;
use serde_json::Value;

/// The benchtop with the feed rates and accelerations these tests' figures were worked out
/// for (XY 100 mm/s at 1500 mm/s², Z 20 mm/s at 300, A 30°/s at 600), so that they test the
/// firmware model and not the reference machine's tuning.
fn bench() -> Machine {
    let mut m = load_machine(builtin("benchtop").expect("built in")).expect("valid");
    m.gantry.feed.xy = 6000.0;
    m.gantry.feed.z = 1200.0;
    m.gantry.feed.a = 1800.0;
    m.gantry.accel.xy = 1500.0;
    m.gantry.accel.z = 300.0;
    m.gantry.accel.a = 600.0;
    m
}

fn exact() -> Firmware {
    Firmware::with_config(&bench(), Config::exact(1))
}

fn ok(fw: &mut Firmware, line: &str) {
    let r = fw.line(line);
    assert_eq!(r.kind, ReplyKind::Ok, "{line}: {:?}", r.text);
}

/// Header, homing, and the end-effector vertical: a board ready to move, idle.
fn ready() -> Firmware {
    let mut fw = exact();
    for l in ["G21", "G90", "M564 S1 H1", "G28", "M400"] {
        ok(&mut fw, l);
    }
    fw
}

fn json(reply: &labrun::sim::Reply) -> Value {
    serde_json::from_str(reply.message()).unwrap_or_else(|e| panic!("{e}: {:?}", reply.text))
}

const EPS: f64 = 1e-9;

#[test]
fn a_move_beyond_a_soft_limit_is_refused_and_nothing_moves() {
    let mut fw = ready();
    ok(&mut fw, "G1 X100 Y100 Z150 F6000");
    let before = fw.commanded_position();
    let actual = fw.actual_position();
    let queued = fw.queue_len();
    for line in [
        "G1 X300.5",
        "G1 X-1",
        "G1 Y301",
        "G1 Z220.1",
        "G1 A91",
        "G1 X50 Y400",
    ] {
        let r = fw.line(line);
        assert!(r.is_error(), "{line}: {r:?}");
        assert_eq!(fw.commanded_position(), before, "{line}");
        assert_eq!(fw.actual_position(), actual, "{line}");
        assert!(fw.queue_len() <= queued);
    }
    assert_eq!(
        fw.line("G1 X301").text,
        "Error: G1: target position outside machine limits\nok\n"
    );
    // The limits themselves are inside.
    ok(&mut fw, "G1 X300 Y0 Z220 A-90");
    // M564 S0 lifts the limits (RRF allows it; labrun never sends it).
    ok(&mut fw, "M564 S0");
    ok(&mut fw, "G1 X310");
    assert_eq!(fw.commanded_position()[0], 310.0);
}

#[test]
fn moves_before_homing_are_refused_under_m564_h1() {
    let mut fw = exact();
    ok(&mut fw, "M564 S1 H1");
    let before = fw.commanded_position();
    let r = fw.line("G1 X10 F6000");
    assert_eq!(r.text, "Error: G1: insufficient axes homed\nok\n");
    assert_eq!(r.kind, ReplyKind::Error);
    assert_eq!(fw.commanded_position(), before);
    assert_eq!(
        fw.line("G0 Z5").text,
        "Error: G0: insufficient axes homed\nok\n"
    );
    // Homing one axis allows that axis only.
    ok(&mut fw, "G28 X");
    assert_eq!(fw.homed(), [true, false, false, false]);
    ok(&mut fw, "G1 X10");
    assert!(fw.line("G1 X20 Y10").is_error());
    assert_eq!(fw.commanded_position()[0], 10.0);
    // A feed-rate-only G1 moves nothing and needs no homing.
    ok(&mut fw, "G1 F1200");
    // M564 H0 allows moves before homing, and an unhomed axis is not limited (as RRF).
    ok(&mut fw, "M564 H0");
    ok(&mut fw, "G1 Y-5");
    assert_eq!(fw.commanded_position()[1], -5.0);
    ok(&mut fw, "G28");
    assert_eq!(fw.homed(), [true; 4]);
    assert_eq!(fw.commanded_position(), [0.0, 0.0, 220.0, 0.0]);
}

#[test]
fn absolute_and_relative_positioning() {
    let mut fw = ready();
    ok(&mut fw, "G1 X100 Y50 Z100 F6000");
    ok(&mut fw, "G91");
    assert!(fw.is_relative());
    ok(&mut fw, "G1 X10 Y-5");
    assert_eq!(fw.commanded_position(), [110.0, 45.0, 100.0, 0.0]);
    ok(&mut fw, "G1 X10 Z-20");
    assert_eq!(fw.commanded_position(), [120.0, 45.0, 80.0, 0.0]);
    // Relative moves are limited too.
    assert!(fw.line("G1 X200").is_error());
    assert_eq!(fw.commanded_position()[0], 120.0);
    ok(&mut fw, "G90");
    ok(&mut fw, "G1 X10");
    assert_eq!(fw.commanded_position(), [10.0, 45.0, 80.0, 0.0]);
    // G20 takes inches.
    ok(&mut fw, "G20");
    ok(&mut fw, "G1 X2");
    assert!((fw.commanded_position()[0] - 50.8).abs() < EPS);
    ok(&mut fw, "G21");
}

#[test]
fn moves_take_trapezoid_time() {
    // Benchtop: xy 6000 mm/min (100 mm/s) at 1500 mm/s², z 1200 (20 mm/s) at 300, a 1800
    // (30 °/s) at 600. Cruise is reached after v²/a: 6.67 mm, 1.33 mm, 1.5°.
    let cases: [(&str, f64); 7] = [
        // Long X: cruise. 300/100 + 100/1500.
        ("G1 X300 F6000", 3.0 + 100.0 / 1500.0),
        // Short X (2 mm < 6.67 mm): a triangle, 2·√(2/1500).
        ("G1 X2 F6000", 2.0 * (2.0f64 / 1500.0).sqrt()),
        // Diagonal: the XY distance (30, 40) is 50 mm. 50/100 + 100/1500.
        ("G1 X30 Y40 F6000", 0.5 + 100.0 / 1500.0),
        // Z down 60 mm at 20 mm/s: 60/20 + 20/300.
        ("G1 Z160 F1200", 3.0 + 20.0 / 300.0),
        // A slower feed than the axis allows: 300 mm at 3000 mm/min (50 mm/s).
        ("G1 X300 F3000", 6.0 + 50.0 / 1500.0),
        // A faster feed than the axis allows is capped at 100 mm/s.
        ("G1 X100 F60000", 1.0 + 100.0 / 1500.0),
        // A 90° turn of A: 90/30 + 30/600.
        ("G1 A90 F1800", 3.0 + 30.0 / 600.0),
    ];
    for (line, expected) in cases {
        let mut fw = ready();
        let t0 = fw.clock();
        ok(&mut fw, line);
        assert_eq!(fw.clock(), t0, "{line}: G1 is acknowledged when queued");
        let r = fw.line("M400");
        assert!(
            (r.at - t0 - expected).abs() < 1e-9,
            "{line}: {} vs {expected}",
            r.at - t0
        );
        assert!((r.waited - expected).abs() < 1e-9);
    }
    // A combined move takes its slowest axis: X 10 mm (0.167 s) with Z 60 mm (3.067 s).
    let mut fw = ready();
    let t0 = fw.clock();
    ok(&mut fw, "G1 X10 Z160 F6000");
    let r = fw.line("M400");
    let xy = trapezoid_time(10.0, 100.0, 1500.0);
    let z = trapezoid_time(60.0, 100.0f64.min(20.0), 300.0);
    assert!(z > xy);
    assert!((r.at - t0 - z).abs() < 1e-9);
}

#[test]
fn m400_and_g4_wait_for_motion() {
    let mut fw = ready();
    let t0 = fw.clock();
    let moves = ["G1 Z160 F1200", "G1 X150 Y105 F6000", "G1 Z180 F1200"];
    for m in moves {
        let r = fw.line(m);
        assert_eq!(r.at, t0);
        assert_eq!(r.waited, 0.0);
    }
    let t_moves = trapezoid_time(60.0, 20.0, 300.0)
        + trapezoid_time(150f64.hypot(105.0), 100.0, 1500.0)
        + trapezoid_time(20.0, 20.0, 300.0);
    assert!((fw.motion_end() - t0 - t_moves).abs() < 1e-9);
    let status = fw.line("M409 K\"state.status\"");
    assert_eq!(json(&status)["result"], "busy");
    // G4 waits for the moves, then dwells: P is milliseconds, S seconds.
    let r = fw.line("G4 P250");
    assert!((r.at - t0 - (t_moves + 0.25)).abs() < 1e-9);
    let r = fw.line("G4 S1.5");
    assert!((r.at - t0 - (t_moves + 1.75)).abs() < 1e-9);
    // M400 with nothing queued answers at once.
    let r = fw.line("M400");
    assert_eq!(r.waited, 0.0);
    assert_eq!(json(&fw.line("M409 K\"state.status\""))["result"], "idle");
    // G4 with nothing, or a negative dwell, does not wait.
    assert_eq!(fw.line("G4").waited, 0.0);
    assert_eq!(fw.line("G4 S-3").waited, 0.0);
    // Time passing between lines counts.
    ok(&mut fw, "G1 X0 Y0 F6000");
    let end = fw.motion_end();
    fw.advance(10.0);
    assert_eq!(fw.line("M400").waited, 0.0);
    assert!(fw.clock() > end);
}

#[test]
fn a_full_queue_delays_the_ok() {
    let mut fw = ready();
    let t0 = fw.clock();
    let one = trapezoid_time(300.0, 100.0, 1500.0);
    for i in 0..QUEUE_MOVES {
        let r = fw.line(if i % 2 == 0 { "G1 X300 F6000" } else { "G1 X0" });
        assert_eq!(r.waited, 0.0, "move {i}");
    }
    assert_eq!(fw.queue_len(), QUEUE_MOVES);
    // The 41st waits until the first has finished.
    let r = fw.line("G1 X300");
    assert!((r.waited - one).abs() < 1e-9, "{}", r.waited);
    assert!((r.at - t0 - one).abs() < 1e-9);
    let r = fw.line("G1 X0");
    assert!((r.waited - one).abs() < 1e-9);
    let r = fw.line("M400");
    assert!((r.at - t0 - one * (QUEUE_MOVES as f64 + 2.0)).abs() < 1e-6);
}

#[test]
fn m114_reports_user_position_counts_and_machine_position() {
    let mut fw = exact();
    let r = fw.line("M114");
    assert_eq!(
        r.text,
        "X:0.000 Y:0.000 Z:0.000 A:0.000 E:0.000 Count 0 0 0 0 Machine 0.000 0.000 0.000 0.000 Bed comp 0.000\nok\n"
    );
    ok(&mut fw, "G28");
    ok(&mut fw, "G1 X12.5 Y0 Z100 A-45 F6000");
    ok(&mut fw, "M400");
    assert_eq!(
        fw.line("M114").message(),
        "X:12.500 Y:0.000 Z:100.000 A:-45.000 E:0.000 Count 1000 0 40000 -450 Machine 12.500 0.000 100.000 -45.000 Bed comp 0.000"
    );
    // While moving, the user position is the end of the queued move; Count is live.
    ok(&mut fw, "G1 X112.5");
    let m = fw.line("M114").text;
    assert!(
        m.starts_with("X:112.500 Y:0.000 Z:100.000 A:-45.000 E:0.000 Count 1000 "),
        "{m}"
    );
}

#[test]
fn m115_names_rrf_3_5_on_a_duet_2() {
    let mut fw = exact();
    let r = fw.line("M115");
    assert!(r.text.starts_with(
        "FIRMWARE_NAME: RepRapFirmware for Duet 2 WiFi/Ethernet FIRMWARE_VERSION: 3.5."
    ));
    assert!(r.text.contains(" ELECTRONICS: Duet "));
    assert!(r.text.contains(" FIRMWARE_DATE: "));
    assert!(r.text.ends_with("\nok\n"));
    assert_eq!(r.text.lines().count(), 2);
}

#[test]
fn m409_answers_from_the_object_model() {
    let mut fw = exact();
    ok(&mut fw, "G28 X Y");
    let r = fw.line("M409 K\"move.axes\" F\"f\"");
    assert!(
        r.text
            .starts_with("{\"key\":\"move.axes\",\"flags\":\"f\",\"result\":[{"),
        "{:?}",
        r.text
    );
    assert!(r.text.ends_with("}]}\n\nok\n"), "{:?}", r.text);
    let v = json(&r);
    assert_eq!(v["key"], "move.axes");
    assert_eq!(v["flags"], "f");
    let axes = v["result"].as_array().expect("an array of axes");
    assert_eq!(axes.len(), 4);
    let letters: Vec<&str> = axes.iter().map(|a| a["letter"].as_str().unwrap()).collect();
    assert_eq!(letters, ["X", "Y", "Z", "A"]);
    let homed: Vec<bool> = axes.iter().map(|a| a["homed"].as_bool().unwrap()).collect();
    assert_eq!(homed, [true, true, false, false]);
    assert_eq!(axes[2]["max"], 220.0);
    assert_eq!(axes[0]["userPosition"], 0.0);

    let state = json(&fw.line("M409 K\"state\""));
    assert_eq!(state["key"], "state");
    assert_eq!(state["flags"], "");
    assert_eq!(state["result"]["status"], "idle");
    assert!(state["result"]["upTime"].as_u64().is_some());
    assert!(state["result"]["messageBox"].is_null());

    let seqs = json(&fw.line("M409 K\"seqs\""));
    let reply_seq = seqs["result"]["reply"].as_u64().expect("seqs.reply");
    fw.line("M115");
    let seqs = json(&fw.line("M409 K\"seqs.reply\""));
    assert!(
        seqs["result"].as_u64().unwrap() > reply_seq,
        "a reply bumps seqs.reply"
    );

    assert_eq!(json(&fw.line("M409 K\"#move.axes\""))["result"], 4);
    assert_eq!(
        json(&fw.line("M409 K\"move.axes[].homed\""))["result"],
        serde_json::json!([true, true, false, false])
    );
    assert!(json(&fw.line("M409 K\"no.such\""))["result"].is_null());
    let all = json(&fw.line("M409"));
    assert_eq!(all["key"], "");
    for k in ["boards", "move", "seqs", "state"] {
        assert!(all["result"].get(k).is_some(), "{k}");
    }
    assert_eq!(
        all["result"]["boards"][0]["firmwareName"],
        "RepRapFirmware for Duet 2 WiFi/Ethernet"
    );

    // Ports show in state.gpOut, a blocking message in state.messageBox.
    ok(&mut fw, "M950 P1 C\"out2\"");
    ok(&mut fw, "M42 P1 S1");
    fw.set_channel(Channel::Http);
    ok(&mut fw, "M291 P\"Load the rack\" R\"labrun\" S2");
    let st = json(&fw.line("M409 K\"state\""));
    assert_eq!(st["result"]["gpOut"][1]["pwm"], 1.0);
    assert!(st["result"]["gpOut"][0].is_null());
    assert_eq!(st["result"]["messageBox"]["message"], "Load the rack");
    assert_eq!(st["result"]["messageBox"]["mode"], 2);
    assert_eq!(st["result"]["status"], "busy");
    ok(&mut fw, "M292");
    let st = json(&fw.line("M409 K\"state\""));
    assert!(st["result"]["messageBox"].is_null());
    assert_eq!(fw.messages().len(), 1);
    assert!(fw.messages()[0].closed_at.is_some());
}

#[test]
fn m112_halts_until_m999_resets() {
    let mut fw = ready();
    ok(&mut fw, "M950 P0 C\"out1\"");
    ok(&mut fw, "M42 P0 S1");
    ok(&mut fw, "G1 X300 F6000");
    fw.advance(1.0); // a third of the way
    let r = fw.line("M112");
    assert_eq!(
        r.text,
        "Emergency Stop! Reset the controller to continue.\nok\n"
    );
    assert!(fw.is_halted());
    assert_eq!(fw.queue_len(), 0);
    let x = fw.commanded_position()[0];
    assert!(x > 50.0 && x < 150.0, "stopped mid-move at {x}");
    assert_eq!(fw.homed(), [false; 4]);
    for line in ["G1 X10", "G28", "M42 P0 S0", "G4 S1", "M400"] {
        let r = fw.line(line);
        assert!(r.is_error(), "{line}: {r:?}");
        assert!(r.text.contains("M999"));
    }
    // Queries still answer.
    ok(&mut fw, "M114");
    assert_eq!(json(&fw.line("M409 K\"state.status\""))["result"], "halted");
    // M999 resets after a second, and sends nothing.
    let t = fw.clock();
    let r = fw.line("M999");
    assert_eq!(r.kind, ReplyKind::Reset);
    assert_eq!(r.text, "");
    assert!((r.at - t - 1.0).abs() < EPS);
    assert!(!fw.is_halted());
    assert_eq!(fw.resets(), 1);
    assert!(fw.port(0).is_none(), "ports are gone after a reset");
    assert_eq!(
        fw.line("G1 X10").text,
        "Error: G1: insufficient axes homed\nok\n"
    );
    ok(&mut fw, "G28");
    ok(&mut fw, "G1 X10");
    assert!(fw
        .events()
        .iter()
        .any(|e| e.kind == EventKind::EmergencyStop));
    assert!(fw.events().iter().any(|e| e.kind == EventKind::Reset));
}

#[test]
fn ports_and_servos_act_after_the_moves_before_them() {
    let mut fw = Firmware::with_config(&bench(), Config::new(5));
    for l in [
        "G21",
        "G90",
        "M564 S1 H1",
        "M950 P0 C\"out1\"",
        "M950 P1 C\"out2\"",
        "M950 S0 C\"exp.heater3\"",
        "G28",
        "G1 X30 Y30 F6000",
        "M280 P0 S80",
        "G1 Z48 F1200",
        "M280 P0 S20",
    ] {
        ok(&mut fw, l);
    }
    assert_eq!(fw.servo(0).unwrap().degrees, Some(20.0));
    let closes: Vec<_> = fw
        .events()
        .iter()
        .filter(|e| matches!(e.kind, EventKind::Servo { .. }))
        .collect();
    assert_eq!(closes.len(), 2);
    // The gripper closes when the move down has ended, where the arm really is.
    assert!((closes[1].at - fw.motion_end()).abs() < EPS);
    assert_eq!(closes[1].commanded, [30.0, 30.0, 48.0, 0.0]);
    let a = closes[1].actual;
    assert!((a[0] - 30.0).abs() < 0.5 && (a[2] - 48.0).abs() < 0.5);
    assert_ne!(
        a, closes[1].commanded,
        "noise: the arm is not exactly there"
    );
    // Bad uses are refused.
    assert!(fw.line("M42 P5 S1").is_error(), "port 5 was never created");
    assert!(fw.line("M280 P3 S10").is_error());
    assert!(fw.line("M42 P0").is_error());
    assert!(fw.line("M42 P0 S300").is_error());
    assert!(fw.line("M950 P2 C\"out1\"").is_error(), "out1 is taken");
    assert!(fw.line("M950 P2 C\"bad pin\"").is_error());
    ok(&mut fw, "M42 P0 S128");
    assert!((fw.port(0).unwrap().value - 128.0 / 255.0).abs() < EPS);
}

#[test]
fn repeatability_noise_is_gaussian_seeded_and_can_be_off() {
    let run = |cfg: Config| {
        let mut fw = Firmware::with_config(&bench(), cfg);
        ok(&mut fw, "G28");
        let mut errors = Vec::new();
        for i in 0..2000 {
            let (x, y) = if i % 2 == 0 {
                (100.0, 200.0)
            } else {
                (200.0, 100.0)
            };
            ok(&mut fw, &format!("G1 X{x} Y{y} Z150 F6000"));
            let a = fw.actual_position();
            errors.push([a[0] - x, a[1] - y]);
            assert_eq!(fw.commanded_position()[..2], [x, y]);
        }
        errors
    };
    let errors = run(Config::new(42));
    for axis in 0..2 {
        let n = errors.len() as f64;
        let mean = errors.iter().map(|e| e[axis]).sum::<f64>() / n;
        let sd = (errors.iter().map(|e| (e[axis] - mean).powi(2)).sum::<f64>() / (n - 1.0)).sqrt();
        println!("axis {axis}: mean {mean:+.4} mm, sd {sd:.4} mm over {n} moves");
        assert!(mean.abs() < 0.006, "mean {mean}");
        assert!((sd - 0.05).abs() < 0.005, "sd {sd}");
        let beyond = errors.iter().filter(|e| e[axis].abs() > 0.1).count() as f64 / n;
        assert!((beyond - 0.0455).abs() < 0.02, "share beyond 2σ: {beyond}");
    }
    assert_eq!(run(Config::new(42)), errors, "the same seed repeats");
    assert_ne!(run(Config::new(43)), errors);
    assert!(run(Config::exact(42)).iter().all(|e| e == &[0.0, 0.0]));
}

/// A host's view: send each line with a line number and checksum, and resend it when the
/// board says nothing (the line was corrupted on the way).
#[test]
fn a_5000_line_stream_with_corruption_executes_every_line_once_in_order() {
    let mut fw = ready();
    let mut sent = Vec::new();
    let mut corrupted = 0;
    for i in 0..5000u64 {
        let x = (i * 37 % 300) as f64;
        let cmd = match i % 5 {
            0 => format!("G1 X{x} F6000"),
            1 => format!("G1 Y{} F6000", 300.0 - x),
            2 => "M114".to_owned(),
            3 => "G4 P1".to_owned(),
            _ => format!("G1 Z{} F1200", 100 + i % 100),
        };
        let framed = with_line_number(i + 1, &cmd);
        if i % 97 == 3 {
            // Flip one bit of a character the checksum covers.
            let mut bytes = framed.clone().into_bytes();
            bytes[1] ^= 0x01;
            let r = fw.line(&String::from_utf8(bytes).unwrap());
            assert!(r.is_silent(), "a corrupted line gets no answer");
            corrupted += 1;
        }
        let r = fw.line(&framed);
        assert!(r.text.ends_with("ok\n"), "{framed}: {r:?}");
        assert!(!r.is_error(), "{framed}: {r:?}");
        sent.push((i + 1, cmd));
    }
    assert_eq!(fw.dropped(), corrupted);
    let executed: Vec<(u64, String)> = fw
        .executed()
        .iter()
        .filter_map(|e| e.line_number.map(|n| (n, e.command.clone())))
        .collect();
    assert_eq!(executed, sent);
    assert_eq!(fw.count("M114"), 1000);
    assert_eq!(fw.count("G4"), 1000);
    println!(
        "5000 lines, {corrupted} corrupted and resent, machine time {:.1} s",
        fw.motion_end()
    );
}

#[test]
fn the_dna_extraction_dry_run_runs_without_an_error() {
    let path = common::root().join("protocols/dna_extraction.proto");
    let compiled = compile_file(&path, None).expect("the protocol compiles");
    let program = gcode(&compiled, Options::default()).expect("G-code");
    let mut fw = Firmware::new(&compiled.machine, 7);
    let mut lines = 0;
    let mut send = |fw: &mut Firmware, line: &str| {
        assert!(line.len() <= MAX_LINE);
        let r = fw.line(line);
        assert_eq!(r.kind, ReplyKind::Ok, "{line}: {:?}", r.text);
        // Over USB an operator's message is printed, and makes no box (nor a stacked
        // state a long protocol would overflow).
        if line.starts_with("M291") {
            assert!(
                r.text.ends_with("\nok\n") && !r.text.contains("M292"),
                "{:?}",
                r.text
            );
        } else {
            assert_eq!(r.text, "ok\n", "{line}");
        }
        assert!(fw.message_box().is_none());
        lines += 1;
    };
    for l in program.header() {
        if !l.code.is_empty() {
            send(&mut fw, l.code);
        }
    }
    // Machine time per kind of step: from the end of the motion before it to the end of its own.
    let mut per_kind: std::collections::BTreeMap<String, Vec<f64>> = Default::default();
    for step in program.steps() {
        let before = fw.motion_end();
        for l in program.step_lines(step) {
            if !l.code.is_empty() {
                send(&mut fw, l.code);
            }
        }
        let action = compiled.plan.steps[step.step].action.to_string();
        let kind = action
            .split_whitespace()
            .next()
            .unwrap_or("?")
            .trim_end_matches(':')
            .to_owned();
        per_kind
            .entry(kind)
            .or_default()
            .push(fw.motion_end() - before);
    }
    for l in program.footer() {
        if !l.code.is_empty() {
            send(&mut fw, l.code);
        }
    }
    assert_eq!(lines, program.commands().count());
    let t = fw.clock();
    assert_eq!(fw.motion_end(), t, "the program ends with M400");
    assert_eq!(fw.homed(), [true; 4]);
    let dwell: f64 = program
        .commands()
        .filter_map(|l| l.strip_prefix("G4 S"))
        .map(|s| s.parse::<f64>().unwrap())
        .sum();
    let settle: f64 = program
        .commands()
        .filter_map(|l| l.strip_prefix("G4 P"))
        .map(|s| s.parse::<f64>().unwrap() / 1000.0)
        .sum();
    let motion = t - dwell - settle;
    println!(
        "dna_extraction dry run: {lines} lines, {} moves, machine time {t:.1} s \
         ({dwell:.0} s spinning and waiting, {settle:.1} s settling, {motion:.1} s moving and homing), \
         {} operator messages",
        fw.count("G1"),
        fw.messages().len()
    );
    for (kind, times) in &per_kind {
        let max = times.iter().cloned().fold(0.0, f64::max);
        let mean = times.iter().sum::<f64>() / times.len() as f64;
        println!(
            "  {kind:>8}: {:>2} steps, mean {mean:6.2} s, max {max:6.2} s",
            times.len()
        );
    }
    assert!(motion > 60.0 && motion < 1200.0, "motion time {motion}");
    let m = &compiled.machine.ports;
    assert_eq!(
        fw.port(m.centrifuge_power.port).unwrap().value,
        0.0,
        "centrifuge off"
    );
    assert_eq!(fw.port(m.tool_magnet.port).unwrap().value, 1.0, "tool held");
    assert!(fw.messages().iter().all(|b| b.closed_at.is_some()));
}

#[test]
fn the_hosts_framing_is_what_the_firmware_checks() {
    // Two checksums written apart, the host's and the board's, over every byte value.
    let all: String = (1u8..128).map(char::from).collect();
    for text in ["", "N1 G28", "M291 P\"a;b\" S2", all.as_str()] {
        assert_eq!(labrun::rrf::checksum(text), checksum(text), "{text:?}");
    }
    assert_eq!(checksum("N1 G28"), 18, "worked out apart from both");
    let mut fw = exact();
    for n in [0, 1, 99, u64::MAX] {
        let l = with_line_number(n, "M115");
        assert!(fw.line(&l).text.starts_with("FIRMWARE_NAME"), "{l}");
    }
}

#[test]
fn hostile_lines_get_errors_not_panics() {
    let mut fw = ready();
    for line in [
        "G1 X1e400",
        "G1 Xnan",
        "G1 X--1",
        "G1 X",
        "G1 X\"ten\"",
        "G1 X{1+1}",
        "G4 S99999999999",
        "G4 P-5",
        "M42 P99999999999999999999 S1",
        "M42 P-1 S1",
        "M42 P1.5 S1",
        "M950 P0 C\"out1",
        "M950 P0 Cout1",
        "M291 S2",
        "M291 P\"x\" S0",
        "M280 P0 S-1",
        "G99999999999",
        "G1.",
        "M",
        "\u{0}\u{1}\u{7f}",
        "G1 X1\u{0}",
        "ñ",
        "G1 X10 Y10 ü",
        "N",
        "N12",
        "*",
        "N1 *0",
        "T0",
        "T",
        "M409 K\"move.axes[99999999999999999999]\"",
        "M409 K\"move..axes[\"",
        "G1 X0\nG1 X300",
    ] {
        let r = fw.line(line);
        assert!(
            r.text.is_empty() || r.text.ends_with("ok\n"),
            "{line:?}: {r:?}"
        );
        assert!(r.at.is_finite());
    }
    assert!(fw.clock().is_finite() && fw.clock() < 1e6);
}

proptest! {
    #![proptest_config(ProptestConfig::with_cases(2000))]

    #[test]
    fn arbitrary_lines_never_panic(line in ".{0,300}") {
        let mut fw = Firmware::new(&bench(), 3);
        fw.line("G28");
        let r = fw.line(&line);
        prop_assert!(r.text.is_empty() || r.text.ends_with("ok\n"));
        prop_assert!(r.at.is_finite() && r.waited >= 0.0);
    }

    #[test]
    fn arbitrary_commands_never_panic(
        lines in proptest::collection::vec(
            ("[GMTgmN]", 0u32..1000, proptest::collection::vec(("[A-Z]", "-?[0-9]{0,12}(\\.[0-9]{0,4})?|\"[^\"]{0,8}\"|"), 0..5)),
            1..20,
        )
    ) {
        let mut fw = Firmware::new(&bench(), 4);
        for (letter, n, params) in lines {
            let mut l = format!("{letter}{n}");
            for (p, v) in params {
                l.push(' ');
                l.push_str(&p);
                l.push_str(&v);
            }
            let r = fw.line(&l);
            prop_assert!(r.text.is_empty() || r.text.ends_with("ok\n"), "{l}: {r:?}");
            prop_assert!(r.at.is_finite());
            let (c, a) = fw.position_at(fw.clock());
            prop_assert!(c.iter().chain(a.iter()).all(|v| v.is_finite()));
        }
    }
}

/// The board's own spin fallback (`sys/daemon.g` watching `global.labrun_off_at`): a host
/// that goes quiet mid-spin leaves a board that still switches the centrifuge off, at the
/// deadline and not before; and the meta-commands answer as RRF's do over USB.
#[test]
fn the_daemon_switches_the_centrifuge_off_at_the_deadline_when_the_host_is_gone() {
    let m = bench();
    let port = m.ports.centrifuge_power.port;
    let mut fw = ready();
    ok(
        &mut fw,
        &format!("M950 P{port} C\"{}\"", m.ports.centrifuge_power.pin),
    );
    ok(&mut fw, "set global.labrun_off_at = 0");
    let armed_at = fw.clock();
    ok(&mut fw, "set global.labrun_off_at = state.upTime + 10");
    ok(&mut fw, &format!("M42 P{port} S1"));
    ok(&mut fw, "G4 S2");
    assert_eq!(fw.port(port).unwrap().value, 1.0);
    // The host is gone: time passes with no line. Still on just before the deadline …
    fw.advance_to(armed_at + 8.9);
    assert_eq!(fw.port(port).unwrap().value, 1.0, "cut before the deadline");
    // … and off by its next look after it.
    fw.advance_to(armed_at + 12.0);
    assert_eq!(
        fw.port(port).unwrap().value,
        0.0,
        "still on after the deadline"
    );
    let off = fw
        .events()
        .iter()
        .rev()
        .find(|e| matches!(e.kind, EventKind::Port { port: p, value } if p == port && value == 0.0))
        .expect("an off event");
    assert!(
        off.at >= armed_at + 9.0 && off.at <= armed_at + 11.5,
        "off at {} for a deadline set at {armed_at}",
        off.at
    );
    assert_eq!(fw.global("labrun_off_at"), Some(0.0), "disarmed once done");

    // A spin the host ends itself is never touched: off, and the deadline passes quietly.
    ok(&mut fw, "set global.labrun_off_at = state.upTime + 5");
    ok(&mut fw, &format!("M42 P{port} S1"));
    ok(&mut fw, "G4 S2");
    ok(&mut fw, &format!("M42 P{port} S0"));
    let events = fw.events().len();
    fw.advance(20.0);
    assert_eq!(
        fw.events().len(),
        events,
        "the daemon acted on a port already off"
    );

    // RRF's answers to meta-commands on the USB channel.
    let r = fw.line("global labrun_off_at = 0");
    assert!(
        r.text.contains("variable 'labrun_off_at' already exists"),
        "{r:?}"
    );
    let r = fw.line("set global.nothing = 1");
    assert!(r.text.contains("unknown variable 'nothing'"), "{r:?}");
    let r = fw.line("if state.upTime > 0");
    assert!(r.is_error(), "a block command from USB: {r:?}");

    // A board not set up for it refuses the header's line: the run cannot start unsafely.
    let cfg = Config {
        spin_fallback: false,
        ..Config::exact(1)
    };
    let mut bare = Firmware::with_config(&m, cfg);
    let r = bare.line("set global.labrun_off_at = 0");
    assert!(r.text.contains("unknown variable 'labrun_off_at'"), "{r:?}");
}
