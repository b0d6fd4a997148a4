//! How long a plan will take: its dry-run G-code timed on the firmware model, without noise.
//! The operator's time at a pause is not counted; the rotor is taken at its nominal angle.
//! Each kind of step is broken down by what its time goes on (Z travel, XY travel, dwells,
//! the camera's capture), line by line: the model runs moves one after another, each a
//! trapezoid from rest to rest, so waiting for each line alone gives the same total.

use super::{Config, Firmware, ReplyKind, CAPTURE_S};
use crate::codegen::{self, Options};
use crate::draw::StepTime;
use crate::machine::Machine;
use crate::plan::Plan;

/// Machine time, in all and by kind of step.
#[derive(Debug, Clone, PartialEq)]
pub struct Estimate {
    pub total_s: f64,
    /// (kind, steps, seconds), in plan order of first appearance.
    pub by_kind: Vec<(&'static str, usize, f64)>,
    /// For each kind, in the same order: seconds by [`Part`], summed over its steps.
    pub parts: Vec<Vec<(Part, f64)>>,
    /// For each kind, in the same order: its longest step, seconds.
    pub max_s: Vec<f64>,
    /// Every step's start and duration, in plan order: the timeline (`labrun plan --svg`).
    pub steps: Vec<StepTime>,
}

/// What a step's time goes on.
#[derive(Debug, Clone, Copy, PartialEq, Eq, PartialOrd, Ord)]
pub enum Part {
    /// Moves in Z only: lifting, lowering.
    Z,
    /// Moves in X and Y (at safe Z).
    Xy,
    /// Turning the end-effector.
    A,
    /// Homing.
    Home,
    /// G4: grips, releases, the magnet, settling before a capture, spins.
    Dwell,
    /// The camera's capture (simulated; analysis is the host's and not counted).
    Capture,
    /// Everything else (M400 with nothing queued, an M291 the operator answers, …).
    Other,
}

impl Part {
    pub fn name(self) -> &'static str {
        match self {
            Part::Z => "Z travel",
            Part::Xy => "XY travel",
            Part::A => "A turn",
            Part::Home => "homing",
            Part::Dwell => "dwell",
            Part::Capture => "capture",
            Part::Other => "other",
        }
    }

    fn of(line: &str) -> Part {
        let mut words = line.split_ascii_whitespace();
        match words.next() {
            Some("G28") => Part::Home,
            Some("G4") => Part::Dwell,
            Some("G0" | "G1") => {
                let axes: String = words
                    .filter_map(|w| w.chars().next())
                    .filter(|c| matches!(c, 'X' | 'Y' | 'Z' | 'A'))
                    .collect();
                if axes.contains('X') || axes.contains('Y') {
                    Part::Xy
                } else if axes.contains('Z') {
                    Part::Z
                } else if axes.contains('A') {
                    Part::A
                } else {
                    Part::Other
                }
            }
            _ => Part::Other,
        }
    }
}

/// Times a plan. Each step ends with its motion finished (an M400), so each step's time is
/// its own. `None` if the G-code cannot be generated or the firmware refuses a line.
pub fn estimate(plan: &Plan, m: &Machine) -> Option<Estimate> {
    let program = codegen::generate(plan, m, Options::default()).ok()?;
    let mut fw = Firmware::with_config(m, Config::exact(0));
    let send = |fw: &mut Firmware, line: &str| {
        matches!(fw.line(line).kind, ReplyKind::Ok | ReplyKind::Warning)
    };
    for l in program.header() {
        if !l.code.is_empty() && !send(&mut fw, l.code) {
            return None;
        }
    }
    let mut by_kind: Vec<(&'static str, usize, f64)> = Vec::new();
    let mut parts: Vec<Vec<(Part, f64)>> = Vec::new();
    let mut max_s: Vec<f64> = Vec::new();
    let mut steps: Vec<StepTime> = Vec::new();
    for s in program.steps() {
        let start = fw.clock();
        let mut step_parts: Vec<(Part, f64)> = Vec::new();
        let mut add = |part: Part, dt: f64| match step_parts.iter_mut().find(|p| p.0 == part) {
            Some(p) => p.1 += dt,
            None => step_parts.push((part, dt)),
        };
        for l in program.step_lines(s) {
            if l.code.is_empty() {
                continue;
            }
            let t0 = fw.clock();
            if !send(&mut fw, l.code) {
                return None;
            }
            if fw.message_box().is_some() {
                fw.acknowledge();
            }
            if !send(&mut fw, "M400") {
                return None;
            }
            add(Part::of(l.code), fw.clock() - t0);
        }
        let action = &plan.steps[s.step].action;
        if matches!(action, crate::plan::StepAction::Detect { .. }) {
            fw.advance(CAPTURE_S);
            add(Part::Capture, CAPTURE_S);
        }
        let k = action.kind();
        let dt = fw.clock() - start;
        steps.push(StepTime {
            step: s.step,
            start_s: start,
            dur_s: dt,
        });
        match by_kind.iter().position(|(name, _, _)| *name == k) {
            Some(i) => {
                by_kind[i].1 += 1;
                by_kind[i].2 += dt;
                max_s[i] = max_s[i].max(dt);
                for (p, t) in step_parts {
                    match parts[i].iter_mut().find(|q| q.0 == p) {
                        Some(q) => q.1 += t,
                        None => parts[i].push((p, t)),
                    }
                }
            }
            None => {
                by_kind.push((k, 1, dt));
                parts.push(step_parts);
                max_s.push(dt);
            }
        }
    }
    for p in &mut parts {
        p.sort_by(|a, b| b.1.total_cmp(&a.1));
        p.retain(|q| q.1 > 0.0005);
    }
    for l in program.footer() {
        if !l.code.is_empty() && !send(&mut fw, l.code) {
            return None;
        }
    }
    Some(Estimate {
        total_s: fw.clock(),
        by_kind,
        parts,
        max_s,
        steps,
    })
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::driver::compile_file;

    #[test]
    fn the_dna_extraction_takes_about_20_minutes_of_machine_time() {
        let root = std::path::Path::new(env!("CARGO_MANIFEST_DIR"));
        let c = compile_file(&root.join("protocols/dna_extraction.proto"), None).unwrap();
        let e = estimate(&c.plan, &c.machine).unwrap();
        // Spins alone: 7 spins of 1-3 min plus spin-up and spin-down.
        let spins = e.by_kind.iter().find(|k| k.0 == "spin").unwrap();
        assert_eq!(spins.1, 7);
        assert!(spins.2 > 11.0 * 60.0 && spins.2 < 14.0 * 60.0, "{spins:?}");
        let sum: f64 = e.by_kind.iter().map(|k| k.2).sum();
        assert!((e.total_s - sum).abs() < 60.0, "{} vs {sum}", e.total_s);
        // The parts of each kind add up to its time.
        for ((kind, _, t), parts) in e.by_kind.iter().zip(&e.parts) {
            let s: f64 = parts.iter().map(|p| p.1).sum();
            assert!((s - t).abs() < 0.01 * t.max(1.0), "{kind}: {s} vs {t}");
        }
        // Every step is timed once, in order, end to end.
        assert_eq!(e.steps.len(), c.plan.steps.len());
        for (i, w) in e.steps.windows(2).enumerate() {
            assert_eq!(w[0].step, i);
            assert!(
                (w[0].start_s + w[0].dur_s - w[1].start_s).abs() < 1e-9,
                "{w:?}"
            );
        }
        let timed: f64 = e.steps.iter().map(|s| s.dur_s).sum();
        assert!((timed - sum).abs() < 1e-6, "{timed} vs {sum}");
        // A load goes mostly on Z travel, and has exactly two grip dwells.
        let i = e.by_kind.iter().position(|k| k.0 == "load").unwrap();
        let loads = e.by_kind[i].1 as f64;
        let dwell = e.parts[i].iter().find(|p| p.0 == Part::Dwell).unwrap().1;
        assert!((dwell / loads - 0.6).abs() < 1e-6, "{dwell}");
        assert_eq!(e.parts[i][0].0, Part::Z, "{:?}", e.parts[i]);
        assert!(
            e.total_s > 15.0 * 60.0 && e.total_s < 30.0 * 60.0,
            "{}",
            e.total_s
        );
    }
}
