//! Running a plan on a gantry and a camera. Each step's G-code is generated just before it
//! is sent, with the rotor angle vision last measured; a detect captures a frame, finds the
//! buckets and works out which bucket is which from the tubes the ledger says they hold. If a
//! frame disagrees with the ledger, or vision is unsure, the executor captures again; if that
//! fails too it stops with a clear message. It never guesses.

use miette::Diagnostic;
use nalgebra::Point2;
use thiserror::Error;

use crate::backend::{BackendError, Camera, Gantry};
use crate::codegen::{self, Options};
use crate::machine::Machine;
use crate::plan::{Plan, StepAction};
use crate::vision::detect::{check_frame, Detector, LOW_CONFIDENCE};
use crate::vision::Detection;

/// How many frames a detect may take before it gives up.
pub const MAX_CAPTURES: usize = 3;

#[derive(Debug, Error, Diagnostic)]
pub enum ExecError {
    #[error("step {step} (line {line}): {source}")]
    #[diagnostic(
        code(labrun::exec::backend),
        help("the run stopped safely; see where every tube is before going on")
    )]
    Backend {
        step: usize,
        line: usize,
        source: BackendError,
    },

    #[error("step {step} (line {line}): vision could not read the rotor after {MAX_CAPTURES} frames: {why}")]
    #[diagnostic(
        code(labrun::exec::vision),
        help("check the lighting and the camera, then resume")
    )]
    Vision {
        step: usize,
        line: usize,
        why: String,
    },

    #[error("step {step} (line {line}): {why}")]
    #[diagnostic(
        code(labrun::exec::codegen),
        help("this is a bug in labrun; please report it")
    )]
    Codegen {
        step: usize,
        line: usize,
        why: String,
    },

    #[error("step {step} (line {line}): the operator step failed: {why}")]
    #[diagnostic(code(labrun::exec::operator), help("check the bench, then resume"))]
    Operator {
        step: usize,
        line: usize,
        why: String,
    },
}

/// What a finished run measured.
#[derive(Debug, Clone, Default)]
pub struct RunReport {
    pub steps: usize,
    /// Machine time of each step, seconds.
    pub step_times_s: Vec<f64>,
    pub machine_time_s: f64,
    pub captures: usize,
    /// Analysis time of every frame, ms.
    pub vision_ms: Vec<f64>,
    /// The rotor angle each detect settled on.
    pub rotor_angles_deg: Vec<f64>,
}

/// Carries out a step only a person can do; `Err` with why it could not be done.
pub type Operator<'a> = Box<dyn FnMut(&StepAction) -> Result<(), String> + 'a>;

/// Runs plans. `operator` carries out what the machine cannot: `pause`, `fill` and `place`
/// steps (a person on a real bench; the simulated world in a simulation).
pub struct Executor<'a, G: Gantry, C: Camera> {
    plan: &'a Plan,
    m: &'a Machine,
    gantry: G,
    camera: C,
    detector: Detector<'a>,
    operator: Operator<'a>,
    rotor_deg: f64,
}

impl<'a, G: Gantry, C: Camera> Executor<'a, G, C> {
    pub fn new(
        plan: &'a Plan,
        m: &'a Machine,
        gantry: G,
        camera: C,
        operator: impl FnMut(&StepAction) -> Result<(), String> + 'a,
    ) -> Self {
        Executor {
            plan,
            m,
            gantry,
            camera,
            detector: Detector::new(m, m.vision.preset),
            operator: Box::new(operator),
            rotor_deg: 0.0,
        }
    }

    fn send_all(&mut self, lines: &[String], step: usize) -> Result<(), ExecError> {
        let line = self.plan.steps.get(step).map_or(0, |s| s.line);
        for l in lines {
            self.gantry.send(l).map_err(|source| ExecError::Backend {
                step: step + 1,
                line,
                source,
            })?;
        }
        Ok(())
    }

    /// Runs the whole plan: header, every step, footer.
    pub fn run(&mut self) -> Result<RunReport, ExecError> {
        let mut report = RunReport::default();
        let codegen_error = |e: Vec<codegen::CodegenError>| ExecError::Codegen {
            step: 0,
            line: 0,
            why: e.first().map_or_else(String::new, |e| e.message.clone()),
        };
        let header = codegen::header_commands(self.plan, self.m).map_err(codegen_error)?;
        self.send_all(&header, 0)?;
        for i in 0..self.plan.steps.len() {
            let start = self.gantry.clock();
            self.step(i, &mut report)?;
            report.step_times_s.push(self.gantry.clock() - start);
            report.steps += 1;
        }
        let footer = codegen::footer_commands(self.m).map_err(codegen_error)?;
        self.send_all(&footer, self.plan.steps.len().saturating_sub(1))?;
        report.machine_time_s = self.gantry.clock();
        Ok(report)
    }

    fn step(&mut self, i: usize, report: &mut RunReport) -> Result<(), ExecError> {
        let step = &self.plan.steps[i];
        let (n, line) = (i + 1, step.line);
        let lines = codegen::step_commands(
            self.plan,
            self.m,
            Options {
                rotor_deg: self.rotor_deg,
            },
            i,
        )
        .map_err(|e| ExecError::Codegen {
            step: n,
            line,
            why: e.first().map_or_else(String::new, |e| e.message.clone()),
        })?;
        self.send_all(&lines, i)?;
        match &step.action {
            StepAction::Detect { expect } => {
                let expect = expect.clone();
                self.detect(&expect, n, line, report)?;
            }
            action @ (StepAction::Pause { .. }
            | StepAction::Fill { .. }
            | StepAction::Place { .. }) => {
                (self.operator)(action).map_err(|why| ExecError::Operator {
                    step: n,
                    line,
                    why,
                })?;
            }
            _ => {}
        }
        Ok(())
    }

    /// Captures until a frame agrees with the ledger, and takes the rotor angle from it.
    fn detect(
        &mut self,
        expect: &[Option<String>],
        step: usize,
        line: usize,
        report: &mut RunReport,
    ) -> Result<(), ExecError> {
        let mut why = String::new();
        for _ in 0..MAX_CAPTURES {
            report.captures += 1;
            let frame = self.camera.capture().map_err(|source| ExecError::Backend {
                step,
                line,
                source,
            })?;
            let frame = match check_frame(frame, self.m) {
                Ok(f) => f,
                Err(e) => {
                    why = e.to_string();
                    continue;
                }
            };
            let d = self
                .detector
                .detect(&frame, "capture")
                .map_err(|e| ExecError::Vision {
                    step,
                    line,
                    why: e.to_string(),
                })?;
            report.vision_ms.push(d.elapsed_ms);
            match self.rotor_angle(&d, expect) {
                Ok(angle) => {
                    self.rotor_deg = angle;
                    report.rotor_angles_deg.push(angle);
                    return Ok(());
                }
                Err(w) => why = w,
            }
        }
        Err(ExecError::Vision { step, line, why })
    }

    /// The rotor angle that makes the detected buckets agree with the ledger, if exactly one
    /// does (up to the rotor's symmetry, which only the tubes' looks can break).
    fn rotor_angle(&self, d: &Detection, expect: &[Option<String>]) -> Result<f64, String> {
        let n = self.m.centrifuge.buckets as usize;
        if d.rotor_center_px.is_none() {
            return Err("no rotor found".into());
        }
        if d.buckets.len() != n {
            return Err(format!(
                "{} buckets found, the rotor has {n}",
                d.buckets.len()
            ));
        }
        if let Some(b) = d.buckets.iter().find(|b| b.confidence < LOW_CONFIDENCE) {
            return Err(format!(
                "a bucket read with low confidence ({:.2})",
                b.confidence
            ));
        }
        let c = self.m.centrifuge.center;
        let yaw = self.m.centrifuge.yaw_deg;
        let angle_of = |g: [f64; 2]| (g[1] - c[1]).atan2(g[0] - c[0]).to_degrees() - yaw;
        let phi0 = angle_of(d.buckets[0].gantry_mm);
        let colour_of = |tube: &str| {
            self.plan
                .tubes
                .iter()
                .find(|t| t.name == tube)
                .and_then(|t| t.color.clone())
        };
        let mut fits = Vec::new();
        for r in 0..n {
            let theta = phi0 - 360.0 * r as f64 / n as f64;
            // Which detection is bucket i, for this labelling?
            let mut assignment = Vec::with_capacity(n);
            for i in 0..n {
                let want = self.m.bucket_xy(i, theta);
                let j = (0..n)
                    .min_by(|&a, &b| {
                        dist(d.buckets[a].gantry_mm, want)
                            .total_cmp(&dist(d.buckets[b].gantry_mm, want))
                    })
                    .unwrap_or(0);
                assignment.push(j);
            }
            let agrees = expect.iter().enumerate().all(|(i, tube)| {
                let b = &d.buckets[assignment[i]];
                match tube {
                    None => !b.occupied,
                    Some(t) => {
                        b.occupied
                            && colour_of(t).is_none_or(|c| b.color.as_deref() == Some(c.as_str()))
                    }
                }
            });
            if agrees {
                // The mean angle over all buckets, each less its place on the rotor.
                let (s, co) = (0..n).fold((0.0, 0.0), |(s, co), i| {
                    let a = (angle_of(d.buckets[assignment[i]].gantry_mm)
                        - 360.0 * i as f64 / n as f64)
                        .to_radians();
                    (s + a.sin(), co + a.cos())
                });
                fits.push((s.atan2(co).to_degrees().rem_euclid(360.0), assignment));
            }
        }
        match fits.as_slice() {
            [] => Err("the frame disagrees with where the ledger says the tubes are".into()),
            [(angle, _)] => Ok(*angle),
            [(angle, first), rest @ ..] => {
                // Several labellings fit: harmless only if they put every tube in the same place.
                let same = rest.iter().all(|(_, a)| {
                    expect
                        .iter()
                        .enumerate()
                        .all(|(i, t)| t.is_none() || a[i] == first[i])
                });
                if same || expect.iter().all(Option::is_none) {
                    Ok(*angle)
                } else {
                    Err(
                        "the tubes look alike, so the frame cannot tell which bucket holds which"
                            .into(),
                    )
                }
            }
        }
    }
}

fn dist(a: [f64; 2], b: Point2<f64>) -> f64 {
    ((a[0] - b.x).powi(2) + (a[1] - b.y).powi(2)).sqrt()
}
