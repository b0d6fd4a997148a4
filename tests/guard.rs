//! The motion guard: every protocol's G-code passes it at 24 rotor angles; hand-written
//! hostile G-code is refused with the right code (a move over a spinning or coasting rotor,
//! a path that crosses the keep-out, a target beyond each soft limit, relative moves, a
//! check that needs a position nobody knows); codegen refuses a machine whose park is inside
//! the keep-out; and `labrun send` refuses a hostile file before it sends the line.

mod common;

use labrun::codegen::{self, Options};
use labrun::driver::{compile_file, gcode};
use labrun::guard::{Guard, GuardCode, Rotor};
use labrun::machine::{builtin, load_machine, Machine, MachineCode};
use labrun::rrf::with_line_number;

fn benchtop() -> Machine {
    load_machine(builtin("benchtop").unwrap()).unwrap()
}

/// What labrun's header and its first steps do: set up, home, rise, park.
const PREAMBLE: &str = "G21\nG90\nM564 S1 H1\nM950 P0 C\"fan2\"\nM42 P0 S0\nG28\nG1 Z160 F3000\nG1 X280 Y20 F9000\nM400\n";

/// Runs every line of `text` through a fresh guard: the first refused line (1-based) and its
/// code, or the guard at the end.
/// The centrifuge on as labrun switches it on: the board's own off armed first, 60 s out.
const ON: &str = "set global.labrun_off_at = state.upTime + 60\nM42 P0 S1";

fn run(m: &Machine, text: &str) -> Result<Guard, (usize, GuardCode)> {
    let mut g = Guard::new(m);
    for (i, line) in text.lines().enumerate() {
        g.check(line).map_err(|e| (i + 1, e.code))?;
    }
    Ok(g)
}

/// The line number and code at which `body`, after the preamble, is refused.
fn refused(body: &str) -> (usize, GuardCode) {
    let text = format!("{PREAMBLE}{body}");
    match run(&benchtop(), &text) {
        Ok(_) => panic!("the guard passed:\n{body}"),
        Err((n, code)) => (n - PREAMBLE.lines().count(), code),
    }
}

fn passes(body: &str) -> Guard {
    let text = format!("{PREAMBLE}{body}");
    run(&benchtop(), &text).unwrap_or_else(|(n, c)| panic!("line {n} refused ({c:?}):\n{text}"))
}

#[test]
fn every_protocol_passes_the_guard_at_every_rotor_angle() {
    std::env::set_current_dir(common::root()).unwrap();
    for path in common::protocols() {
        let rel = common::rel(&path);
        let c = compile_file(&rel, None).expect("compiles");
        for deg in (0..360).step_by(15) {
            let at = format!("{} at {deg}°", rel.display());
            let program = gcode(
                &c,
                Options {
                    rotor_deg: deg as f64,
                },
            )
            .unwrap_or_else(|d| panic!("{at}:\n{}", d.render(common::SNAPSHOT_STYLE)));
            // As written (with comments), and as the serial link frames each command.
            let mut plain = Guard::new(&c.machine);
            let mut framed = Guard::new(&c.machine);
            for (n, line) in program.lines().enumerate() {
                plain
                    .check(line.text)
                    .unwrap_or_else(|e| panic!("{at}:{}: {:?}: {e}", n + 1, line.text));
                if !line.code.is_empty() {
                    framed
                        .check(&with_line_number(n as u64 + 1, line.code))
                        .unwrap_or_else(|e| panic!("{at}:{}: framed: {e}", n + 1));
                }
            }
            assert_eq!(
                plain.rotor(),
                Rotor::Still,
                "{at}: ends with the rotor still"
            );
            assert_eq!(framed.rotor(), Rotor::Still);
        }
    }
}

#[test]
fn a_move_over_the_rotor_while_it_spins_is_refused() {
    let (n, code) = refused(&format!(
        "{ON}\nG4 S2\nG1 X150 Y150 F9000\nM42 P0 S0\nG4 S12\n"
    ));
    assert_eq!((n, code), (4, GuardCode::KeepOut));
    // Down into a bucket, or anywhere over the rotor at any height.
    for target in ["X190 Y150", "X150 Y110 Z220", "X110 Y150 Z95", "X200 Y200"] {
        let (n, code) = refused(&format!("{ON}\nG1 {target}\n"));
        assert_eq!((n, code), (3, GuardCode::KeepOut), "{target}");
    }
}

#[test]
fn a_move_over_the_rotor_before_the_spin_down_is_dwelt_is_refused() {
    let spin = format!("{ON}\n{}M42 P0 S0\n", "G4 S2\n".repeat(17));
    // Straight after the off, 1 s after it, and 11.9 s after it.
    for wait in ["", "G4 S1\n", "G4 S6\nG4 P5900\n"] {
        let (_, code) = refused(&format!("{spin}{wait}G1 X150 Y150 F9000\n"));
        assert_eq!(code, GuardCode::KeepOut, "after {wait:?}");
    }
    // Time spent moving elsewhere is not counted: only G4 is.
    let (_, code) = refused(&format!(
        "{spin}G1 X280 Y280\nG1 X20 Y280\nG1 X20 Y20\nM400\nG1 X150 Y150\n"
    ));
    assert_eq!(code, GuardCode::KeepOut);
    // The same move once the spin-down is dwelt, at once or in parts.
    for wait in [
        "G4 S12\n",
        "G4 S6\nG4 P6000\n",
        "G4 S1\nG4 S11.5\nG4 P500\n",
    ] {
        let g = passes(&format!("{spin}{wait}G1 X150 Y150 F9000\n"));
        assert_eq!(g.rotor(), Rotor::Still);
        assert_eq!(g.position()[..2], [Some(150.0), Some(150.0)]);
    }
}

#[test]
fn a_path_across_the_keep_out_is_refused_though_both_ends_are_clear() {
    let m = benchtop();
    // (280, 20) and (20, 280) both lie 184 mm from the axis; the diagonal passes over it.
    assert_eq!(m.in_keep_out(280.0, 20.0), None);
    assert_eq!(m.in_keep_out(20.0, 280.0), None);
    let (n, code) = refused(&format!("{ON}\nG1 X20 Y280 F9000\n"));
    assert_eq!((n, code), (3, GuardCode::KeepOut));
    // A chord that cuts the edge of the cylinder: y = 80 passes 70 mm from the axis, 15.5 mm
    // inside the 85.5 mm keep-out. Along y = 64 the tool point passes 86 mm from it, just
    // outside, but the camera, 45 mm towards +Y, passes 41 mm from it. Along y = 19 the
    // camera passes 86 mm from it; and along y = 236 the tool point does, with the camera
    // further off.
    for y in [80, 64] {
        let (_, code) = refused(&format!("G1 X20 Y{y}\n{ON}\nG1 X280 Y{y}\n"));
        assert_eq!(code, GuardCode::KeepOut, "y = {y}");
    }
    for y in [19, 236] {
        passes(&format!("G1 X20 Y{y}\n{ON}\nG1 X280 Y{y}\n"));
    }
    // Round the outside, along two edges, is fine.
    passes(&format!(
        "{ON}\nG1 X280 Y280\nG1 X20 Y280\nM42 P0 S0\nG4 S12\n"
    ));
    // The same diagonal with the rotor still is fine.
    passes("G1 X20 Y280 F9000\n");
}

#[test]
fn switching_the_centrifuge_on_over_the_rotor_is_refused() {
    let (n, code) = refused(&format!("G1 X150 Y105\n{ON}\n"));
    assert_eq!((n, code), (3, GuardCode::KeepOut));
    // With a duty cycle (a PWM port), or written 0..255.
    let arm = ON.lines().next().unwrap();
    for on in ["M42 P0 S0.3", "M42 P0 S255"] {
        let body = format!("G1 X150 Y105\n{arm}\n{on}\n");
        assert_eq!(refused(&body).1, GuardCode::KeepOut, "{on}");
    }
}

#[test]
fn a_target_beyond_each_soft_limit_is_refused() {
    let m = benchtop();
    let a = &m.gantry.axes;
    for (axis, r) in [("X", a.x), ("Y", a.y), ("Z", a.z), ("A", a.a)] {
        for v in [r.min - 0.5, r.max + 0.5] {
            let (n, code) = refused(&format!("G1 {axis}{v}\n"));
            assert_eq!((n, code), (1, GuardCode::SoftLimit), "{axis}{v}");
        }
        // The limits themselves are inside.
        passes(&format!("G1 {axis}{}\nG1 {axis}{}\n", r.min, r.max));
    }
    let e = Guard::new(&m).check("G1 X-0.5").unwrap_err();
    assert!(
        e.message.contains("below its minimum of 0"),
        "{}",
        e.message
    );
}

#[test]
fn relative_moves_and_redefined_positions_are_refused() {
    for (line, code) in [
        ("G91", GuardCode::Relative),
        ("G91 ; then relative", GuardCode::Relative),
        ("M83", GuardCode::Relative),
        ("G92 X0 Y0", GuardCode::Relative),
        ("G20", GuardCode::Unsupported),
        ("G1 X10 G91", GuardCode::Unsupported),
        ("M98 P\"spin.g\"", GuardCode::Unsupported),
        ("G1 X{0+400}", GuardCode::Unsupported),
        ("G1 X10*1", GuardCode::Unreadable),
    ] {
        assert_eq!(refused(&format!("{line}\n")), (1, code), "{line}");
    }
}

#[test]
fn a_check_that_needs_an_unknown_position_is_refused() {
    let m = benchtop();
    // Nothing has homed or moved yet: the centrifuge cannot go on.
    assert_eq!(
        run(&m, &format!("G21\nG90\n{ON}\n")).unwrap_err(),
        (4, GuardCode::UnknownPosition)
    );
    // A move with the rotor still needs no position; X and Y are known after it.
    let mut g = run(&m, "G21\nG90\nG1 X280 Y20\n").unwrap();
    for l in ON.lines() {
        g.check(l).unwrap();
    }
    // After a restart the rotor may still be coasting and the arm is lost.
    let mut g = run(&m, PREAMBLE).unwrap();
    g.assume_spinning_down();
    assert_eq!(
        g.check("G1 Z160").unwrap_err().code,
        GuardCode::UnknownPosition
    );
    assert_eq!(
        g.check("G1 X280 Y20 Z160").unwrap_err().code,
        GuardCode::UnknownPosition
    );
    g.check("M42 P0 S0").unwrap();
    g.set_position([280.0, 20.0, 160.0]);
    g.check("G1 Z170").unwrap();
    assert_eq!(
        g.check("G1 X150 Y150").unwrap_err().code,
        GuardCode::KeepOut
    );
    g.check("G4 S12").unwrap();
    g.check("G1 X150 Y150").unwrap();
}

#[test]
fn codegen_refuses_a_machine_whose_park_is_inside_the_keep_out() {
    std::env::set_current_dir(common::root()).unwrap();
    let c = compile_file(std::path::Path::new("protocols/minimal.proto"), None).unwrap();
    // Past the loader (which refuses it too), straight into codegen.
    let mut m = c.machine.clone();
    m.gantry.park = [200.0, 150.0];
    let errs = codegen::generate(&c.plan, &m, Options::default()).unwrap_err();
    assert_eq!(errs.len(), 1);
    let e = &errs[0];
    assert_eq!(e.code, codegen::CodegenCode::Guard);
    assert!(
        e.message.contains("labrun::guard::keep_out") && e.message.contains("M42 P0 S1"),
        "{}",
        e.message
    );
    // It points at the spin.
    let spin = c
        .plan
        .steps
        .iter()
        .find(|s| matches!(s.action, labrun::plan::StepAction::Spin { .. }))
        .unwrap();
    assert_eq!(e.span, spin.span);
    // A keep-out wider than the park's distance does the same.
    let mut m = c.machine.clone();
    m.centrifuge.keep_out_radius = Some(190.0);
    assert!(codegen::generate(&c.plan, &m, Options::default()).is_err());
}

#[test]
fn the_loader_checks_the_keep_out() {
    let text = builtin("benchtop").unwrap();
    let with = |from: &str, to: &str| {
        assert!(text.contains(from), "{from}");
        load_machine(&text.replace(from, to))
    };
    for bad in ["-1", "0", ".nan", ".inf", "60"] {
        let errs = with("keep_out_radius: 85.5", &format!("keep_out_radius: {bad}")).unwrap_err();
        assert_eq!(errs.len(), 1, "{bad}: {errs:?}");
        assert_eq!(errs[0].code, MachineCode::Value, "{bad}");
    }
    let errs = with("park: [280, 20]", "park: [200, 150]").unwrap_err();
    assert_eq!(errs.len(), 1);
    assert_eq!(errs[0].code, MachineCode::KeepOut);
    // Left out, the keep-out is the default, which benchtop spells out.
    let m = with("  keep_out_radius: 85.5\n", "").unwrap();
    assert_eq!(m.centrifuge.keep_out_radius, None);
    assert_eq!(m.keep_out_radius(), benchtop().keep_out_radius());
    // A park just outside the default is fine; just inside is not.
    assert!(with("park: [280, 20]", "park: [235.5, 150]").is_ok());
    assert!(with("park: [280, 20]", "park: [235.4, 150]").is_err());
}

#[test]
#[cfg(feature = "sim-server")]
fn send_refuses_a_hostile_file_before_it_sends_the_line() {
    use labrun::server::pty::{self, PtyOptions};
    use labrun::sim::link::LinkFaults;
    use labrun::sim::render::Conditions;
    use labrun::sim::Bench;
    use std::sync::{Arc, Mutex};
    use std::time::Duration;

    std::env::set_current_dir(common::root()).unwrap();
    let c = compile_file(std::path::Path::new("protocols/minimal.proto"), None).unwrap();
    let bench = Arc::new(Mutex::new(Bench::for_plan(
        &c.machine,
        &c.plan,
        Conditions::Clean,
        3,
    )));
    let link = std::env::temp_dir().join(format!("labrun-pty-{}-guard", std::process::id()));
    let server = pty::serve(
        bench.clone(),
        PtyOptions {
            link,
            faults: LinkFaults::default(),
            realtime: false,
            seed: 1,
            plan: None,
            marlin: false,
        },
    )
    .unwrap();
    // The dry-run preview, with one move over the rotor slipped in 1 s after the off.
    let preview = gcode(&c, Options::default()).unwrap().render();
    let on = preview
        .lines()
        .position(|l| l.starts_with("M42 P0 S1"))
        .unwrap();
    let spin_off = preview
        .lines()
        .enumerate()
        .skip(on + 1)
        .find(|(_, l)| l.starts_with("M42 P0 S0"))
        .map(|(i, _)| i)
        .unwrap();
    let mut lines: Vec<&str> = preview.lines().collect();
    lines.insert(spin_off + 1, "G4 S1");
    lines.insert(spin_off + 2, "G1 X150 Y110 F9000 ; over the coasting rotor");
    let hostile = lines.join("\n") + "\n";
    let file = std::env::temp_dir().join(format!("labrun-guard-{}.gcode", std::process::id()));
    std::fs::write(&file, &hostile).unwrap();
    let out = common::labrun(&[
        "send",
        &file.to_string_lossy(),
        "--port",
        &server.link().to_string_lossy(),
    ]);
    let err = String::from_utf8_lossy(&out.stderr);
    assert_eq!(out.status.code(), Some(1), "{err}");
    assert!(err.contains("labrun::guard::keep_out"), "{err}");
    assert!(
        err.contains(&format!(":{}:", spin_off + 3)),
        "points at line {}: {err}",
        spin_off + 3
    );
    assert!(err.contains("G1 X150 Y110 F9000"), "{err}");
    assert!(err.contains("nothing sent"), "{err}");
    // The board saw none of the file, least of all the move.
    std::thread::sleep(Duration::from_millis(100));
    {
        let b = bench.lock().unwrap();
        let executed: Vec<&str> = b
            .firmware
            .executed()
            .iter()
            .map(|e| e.command.as_str())
            .collect();
        assert!(
            !executed.iter().any(|l| l.starts_with("G1 X150 Y110")),
            "{executed:?}"
        );
        assert_eq!(b.firmware.count("G1"), 0, "{executed:?}");
        assert_eq!(b.firmware.count("G28"), 0, "{executed:?}");
    }
    // Without the hostile move the same file streams.
    let fine = hostile.replace("G1 X150 Y110 F9000 ; over the coasting rotor\n", "");
    std::fs::write(&file, fine).unwrap();
    let out = common::labrun(&[
        "send",
        &file.to_string_lossy(),
        "--port",
        &server.link().to_string_lossy(),
    ]);
    assert_eq!(
        out.status.code(),
        Some(0),
        "{}",
        String::from_utf8_lossy(&out.stderr)
    );
    assert!(bench.lock().unwrap().firmware.count("G28") == 1);
    drop(server);
    let _ = std::fs::remove_file(file);
}
