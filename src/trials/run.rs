//! Running trials on the real stack: the executor on a simulated bench, timed and watched
//! through adapters on the gantry and camera.

use super::*;

/// The trials for one machine, preset and seed.
pub struct Trials {
    pub(super) machine: Machine,
    pub(super) seed: u64,
    pub(super) plant: Plant,
    /// Header, homing and the move to hover over the centrifuge, before a detect trial.
    pub(super) start_lines: Vec<String>,
    /// The detect step, as codegen emits it.
    pub(super) detect_lines: Vec<String>,
    /// Hole radius in pixels at the nominal capture pose, for matching buckets.
    pub(super) hole_px: f64,
    /// The renderer that draws the simulated camera's frames.
    pub(super) family: Family,
    /// Every tube red ([`setup_with`]).
    pub(super) identical: bool,
}

impl Trials {
    /// `preset` overrides the machine's vision preset.
    pub fn new(machine: &Machine, preset: Option<Preset>, seed: u64) -> Result<Self, TrialsError> {
        let mut m = machine.clone();
        if let Some(p) = preset {
            m.vision.preset = p;
        }
        // The detect step comes from a one-step protocol, compiled like any other.
        let text =
            "protocol \"labrun trials: detect\" {\n  step \"detect\" {\n    detect\n  }\n}\n";
        let plan = compile(&m, text, Kind::Detect, 0)?;
        let protocol_err = |why: String| TrialsError::Protocol {
            kind: Kind::Detect,
            index: 0,
            why,
        };
        let codegen_err = |e: Vec<codegen::CodegenError>| {
            protocol_err(e.first().map_or_else(String::new, |e| e.message.clone()))
        };
        let at = |want: fn(&StepAction) -> bool| plan.steps.iter().position(|s| want(&s.action));
        let (Some(home), Some(detect)) = (
            at(|a| matches!(a, StepAction::Home)),
            at(|a| matches!(a, StepAction::Detect { .. })),
        ) else {
            return Err(protocol_err(
                "the plan has no home or no detect step".into(),
            ));
        };
        let opts = Options::default();
        let mut start_lines = codegen::header_commands(&plan, &m).map_err(codegen_err)?;
        start_lines.extend(codegen::step_commands(&plan, &m, opts, home).map_err(codegen_err)?);
        // The paper's trials start with the gantry hovering over the centrifuge.
        let g = &m.gantry;
        let c = m.centrifuge.center;
        start_lines.push(format!("G1 Z{} F{}", g.safe_z, g.feed.z));
        start_lines.push(format!("G1 X{} Y{} F{}", c[0], c[1], g.feed.xy));
        start_lines.push("M400".to_owned());
        let detect_lines = codegen::step_commands(&plan, &m, opts, detect).map_err(codegen_err)?;
        let hole_px = m.centrifuge.hole_radius * m.camera.fx / m.camera.capture_height;
        Ok(Trials {
            machine: m,
            seed,
            plant: Plant::default(),
            start_lines,
            detect_lines,
            hole_px,
            family: Family::default(),
            identical: false,
        })
    }

    /// Draws the simulated camera's frames with this scene family's renderer.
    pub fn with_family(mut self, family: Family) -> Self {
        self.family = family;
        self
    }

    /// Every tube of every trial red, so that only the rotor's fiducial, where the machine
    /// has one, tells them apart; without one, `check` refuses the trials with two or more
    /// tubes in the rotor ([`Outcome::Refused`]).
    pub fn with_identical_tubes(mut self, identical: bool) -> Self {
        self.identical = identical;
        self
    }

    /// Plants these faults in every trial.
    pub fn with_plant(mut self, plant: Plant) -> Self {
        self.plant = plant;
        self
    }

    /// The machine, with the preset the trials use.
    pub fn machine(&self) -> &Machine {
        &self.machine
    }

    pub fn seed(&self) -> u64 {
        self.seed
    }

    pub fn setup(&self, kind: Kind, index: usize) -> Result<Setup, TrialsError> {
        setup_with(&self.machine, self.seed, kind, index, self.identical)
    }

    /// Runs `counts` trials of each kind; `progress` sees (kind, done, total) after each.
    pub fn run(
        &self,
        counts: Counts,
        mut progress: impl FnMut(Kind, usize, usize),
    ) -> Result<Results, TrialsError> {
        let n = self.machine.centrifuge.buckets as usize;
        let mut detect = report::DetectTally::new(n);
        for i in 0..counts.detect.min(MAX_TRIALS) {
            detect.add(&self.detect(i)?);
            progress(Kind::Detect, i + 1, counts.detect);
        }
        let mut insert = report::MoveTally::new(Kind::Insert, n);
        for i in 0..counts.insert.min(MAX_TRIALS) {
            insert.add(&self.insert(i)?);
            progress(Kind::Insert, i + 1, counts.insert);
        }
        let mut remove = report::MoveTally::new(Kind::Remove, n);
        for i in 0..counts.remove.min(MAX_TRIALS) {
            remove.add(&self.remove(i)?);
            progress(Kind::Remove, i + 1, counts.remove);
        }
        Ok(Results {
            machine: self.machine.name.clone(),
            preset: self.machine.vision.preset,
            family: self.family,
            identical_tubes: self.identical,
            seed: self.seed,
            buckets: n,
            detect: detect.finish(),
            insert: insert.finish(),
            remove: remove.finish(),
            paper: Paper::figures(),
        })
    }

    pub(super) fn firmware(&self, s: &Setup) -> Firmware {
        let mut cfg = Config::new(s.firmware_seed);
        if let Some(sigma) = self.plant.noise_sigma {
            cfg.noise_sigma = sigma;
        }
        Firmware::with_config(&self.machine, cfg)
    }

    pub(super) fn world(&self, s: &Setup) -> Result<World, TrialsError> {
        let mut cfg = WorldConfig::new(s.world_seed).rotor_at(s.rotor_deg);
        if let Some(t) = self.plant.tolerances {
            cfg.tolerances = t;
        }
        let mut w = World::new(&self.machine, cfg);
        for t in &s.tubes {
            let at = match (t.bucket, &t.slot) {
                (Some(b), _) => Location::Bucket(b),
                (None, Some(slot)) => Location::Slot(slot.clone()),
                (None, None) => Location::OffBench,
            };
            w.add_tube(&t.name, TUBE_UL, t.color.clone(), at)
                .map_err(|e| TrialsError::Machine {
                    machine: self.machine.name.clone(),
                    why: e.to_string(),
                })?;
        }
        if self.plant.fail_next_grip {
            w.fail_next_grip();
        }
        w.set_spurious_bucket(self.plant.spurious_bucket);
        Ok(w)
    }

    pub(super) fn bench(&self, s: &Setup) -> Result<SimBench, TrialsError> {
        let bench = SimBench::from(Bench::new(
            self.machine.clone(),
            self.firmware(s),
            self.world(s)?,
            Conditions::Hard,
            s.camera_seed,
        ));
        bench.0.borrow_mut().family = self.family;
        Ok(bench)
    }

    /// Detection trial `index` (Experiment 1).
    pub fn detect(&self, index: usize) -> Result<DetectResult, TrialsError> {
        let m = &self.machine;
        let kind = Kind::Detect;
        let s = self.setup(kind, index)?;
        let mut bench = self.bench(&s)?;
        let send = |bench: &mut SimBench, line: &str| {
            bench
                .send(line)
                .map(|_| ())
                .map_err(|e| TrialsError::Bench {
                    kind,
                    index,
                    line: line.to_owned(),
                    why: e.to_string(),
                })
        };
        for l in &self.start_lines {
            send(&mut bench, l)?;
        }
        let start = bench.clock();
        for l in &self.detect_lines {
            send(&mut bench, l)?;
        }
        let vision_err = |why: String| TrialsError::Vision { kind, index, why };
        let (img, truth) = bench
            .capture_with_truth()
            .map_err(|e| vision_err(e.to_string()))?;
        // The step's machine time: its motion, settle and the capture itself.
        let done = {
            let b = bench.0.borrow();
            b.firmware.motion_end().max(b.firmware.clock())
        };
        let img = check_frame(img, m).map_err(|e| vision_err(e.to_string()))?;
        let d = Detector::new(m, m.vision.preset)
            .detect(&img, "capture")
            .map_err(|e| vision_err(e.to_string()))?;
        Ok(DetectResult {
            index,
            tubes: s.tubes_present(),
            buckets: m.centrifuge.buckets as usize,
            reading: Reading::new(&d, &truth, self.hole_px),
            machine_s: done - start,
            vision_ms: d.elapsed_ms,
        })
    }

    /// Insertion trial `index` (Experiment 2).
    pub fn insert(&self, index: usize) -> Result<MoveResult, TrialsError> {
        self.movement(Kind::Insert, index)
    }

    /// Removal trial `index` (Experiment 2).
    pub fn remove(&self, index: usize) -> Result<MoveResult, TrialsError> {
        self.movement(Kind::Remove, index)
    }

    /// The plan the executor runs for an insertion or removal: the trial's protocol,
    /// compiled, without the steps of `set up by hand` (the world starts as they leave it)
    /// other than homing and attaching the tool.
    pub fn plan(&self, s: &Setup) -> Result<Plan, TrialsError> {
        let mut plan = compile(&self.machine, &s.protocol(), s.kind, s.index)?;
        if let Some(b) = plan.blocks.iter().position(|b| b.name == SET_UP_BY_HAND) {
            plan.steps.retain(|st| {
                st.block != Some(b)
                    || matches!(st.action, StepAction::Home | StepAction::AttachTool)
            });
        }
        Ok(plan)
    }

    pub(super) fn movement(&self, kind: Kind, index: usize) -> Result<MoveResult, TrialsError> {
        let m = &self.machine;
        let n = m.centrifuge.buckets as usize;
        let s = self.setup(kind, index)?;
        let plan = match self.plan(&s) {
            Ok(plan) => plan,
            Err(TrialsError::Protocol { why, .. }) if self.identical => {
                return Ok(MoveResult {
                    kind,
                    index,
                    tubes: s.tubes_present(),
                    outcome: Outcome::Refused,
                    cause: None,
                    frames: 0,
                    detects: 0,
                    first: None,
                    attempted: false,
                    localized: false,
                    machine_s: None,
                    vision_ms: 0.0,
                    detail: why,
                })
            }
            Err(e) => return Err(e),
        };
        let bad_plan = |why: &str| TrialsError::Protocol {
            kind,
            index,
            why: why.to_owned(),
        };
        let detect_at = plan
            .steps
            .iter()
            .position(|st| matches!(st.action, StepAction::Detect { .. }))
            .ok_or_else(|| bad_plan("the plan has no detect step"))?;
        // The detect must expect what the world holds, or the trial measures nothing.
        let in_world: Vec<Option<String>> = (0..n)
            .map(|b| {
                s.tubes
                    .iter()
                    .find(|t| t.bucket == Some(b))
                    .map(|t| t.name.clone())
            })
            .collect();
        match &plan.steps[detect_at].action {
            StepAction::Detect { expect } if *expect == in_world => {}
            _ => {
                return Err(bad_plan(
                    "the plan's ledger at the detect differs from the bench",
                ))
            }
        }
        // The load or unload; with an empty rotor the tool is attached in between.
        let op_at = plan
            .steps
            .iter()
            .enumerate()
            .skip(detect_at + 1)
            .find(|(_, st)| !matches!(st.action, StepAction::AttachTool))
            .filter(|(_, st)| {
                matches!(
                    st.action,
                    StepAction::Load { .. } | StepAction::Unload { .. }
                )
            })
            .map(|(i, _)| i)
            .ok_or_else(|| bad_plan("the detect is not followed by the load or unload"))?;

        let bench = self.bench(&s)?;
        let log = Rc::new(RefCell::new(Vec::new()));
        let readings = Rc::new(RefCell::new(Vec::new()));
        let gantry = Timed {
            bench: bench.clone(),
            log: log.clone(),
        };
        let camera = Tap {
            bench: bench.clone(),
            detector: Detector::new(m, m.vision.preset),
            hole_px: self.hole_px,
            buckets: n,
            readings: readings.clone(),
        };
        let result = {
            let operator = bench.operator(|_| {});
            Executor::new(&plan, m, gantry, camera, operator).run()
        };

        let b = bench.0.borrow();
        let faults = b.world.faults();
        let placed = placed_as_planned(&plan, &b.world, n, m.centrifuge.fiducial.is_some());
        let readings = readings.borrow();
        let (outcome, cause, attempted) =
            classify(&result, faults, placed, &readings, detect_at + 1);
        let localized = attempted
            && !faults
                .iter()
                .any(|f| matches!(f.kind, FaultKind::MissedGrip | FaultKind::DroppedTube));
        let (machine_s, vision_ms) = match &result {
            Ok(report) => (
                op_time(&plan, m, report, &log.borrow(), detect_at, op_at),
                report.vision_ms.iter().sum(),
            ),
            Err(_) => (None, 0.0),
        };
        let mut detail: Vec<String> = Vec::new();
        if outcome != Outcome::Success {
            if let Err(e) = &result {
                detail.push(e.to_string());
            }
            detail.extend(faults.iter().map(|f| f.to_string()));
            let frames: Vec<String> = readings
                .iter()
                .enumerate()
                .map(|(k, r)| {
                    let causes = r.causes();
                    let read = if causes.is_empty() {
                        "read right".to_owned()
                    } else {
                        causes.join(", ")
                    };
                    format!("frame {}: {read}", k + 1)
                })
                .collect();
            if !frames.is_empty() {
                detail.push(frames.join(", "));
            }
            if faults.is_empty() && result.is_ok() {
                let ledger: Vec<String> = b
                    .world
                    .ledger()
                    .iter()
                    .map(|(name, at)| format!("{name} {at}"))
                    .collect();
                detail.push(format!("tubes left at: {}", ledger.join(", ")));
            }
        }
        let reached = match &result {
            Ok(_) => plan.steps.len(),
            Err(e) => failed_step(e).min(plan.steps.len()),
        };
        let detects = plan.steps[..reached]
            .iter()
            .filter(|st| matches!(st.action, StepAction::Detect { .. }))
            .count();
        Ok(MoveResult {
            kind,
            index,
            tubes: s.tubes_present(),
            outcome,
            cause,
            frames: readings.len(),
            detects,
            first: readings.first().cloned(),
            attempted,
            localized,
            machine_s,
            vision_ms,
            detail: detail.join("; "),
        })
    }
}

/// Parses and plans a protocol for the machine, as `labrun check` does.
pub(super) fn compile(
    m: &Machine,
    text: &str,
    kind: Kind,
    index: usize,
) -> Result<Plan, TrialsError> {
    crate::driver::compile(&format!("<{kind} trial {index}>"), text, Format::Proto, m)
        .map(|c| c.plan)
        .map_err(|d| TrialsError::Protocol {
            kind,
            index,
            why: d.render(Style::Plain { width: 100 }),
        })
}

/// Machine time of the detect step and of the load or unload step, from the timed log of
/// every line sent: each step from when the motion before it has ended (and its first line
/// is sent) to when its own motion has ended. `None` if the log does not line up with the
/// plan's G-code.
pub(super) fn op_time(
    plan: &Plan,
    m: &Machine,
    report: &RunReport,
    log: &[Sent],
    detect_at: usize,
    op_at: usize,
) -> Option<f64> {
    let seen = report.rotor_angles_deg.last().copied().unwrap_or(0.0);
    // Walk the log as the executor sent it: the header, then each step's lines in order. A
    // detect that looked again sent more lines after its own (the camera to another
    // viewpoint): they are its time too, up to the next step's first line (a fixed line,
    // such as the rise to safe Z, in every step that follows a detect).
    let mut at = codegen::header_commands(plan, m).ok()?.len();
    let mut ranges: Vec<std::ops::Range<usize>> = Vec::with_capacity(plan.steps.len());
    let mut steps = Vec::with_capacity(plan.steps.len());
    for i in 0..plan.steps.len() {
        // The executor generates each step with the angle vision last measured.
        let rotor_deg = if i <= detect_at { 0.0 } else { seen };
        steps.push(codegen::step_commands(plan, m, Options { rotor_deg }, i).ok()?);
    }
    let footer = codegen::footer_commands(m).ok()?;
    for (i, lines) in steps.iter().enumerate() {
        // The same commands (a move's coordinates are where vision found each bucket, not
        // where the dry run puts it).
        let own = log.get(at..at + lines.len())?;
        let word = |l: &str| l.split_whitespace().next().map(str::to_owned);
        if own.iter().zip(lines).any(|(s, l)| word(&s.line) != word(l)) {
            return None;
        }
        let mut end = at + lines.len();
        if matches!(plan.steps[i].action, StepAction::Detect { .. }) {
            let next = steps.get(i + 1).unwrap_or(&footer).first();
            while end < log.len() && next.is_some_and(|n| log[end].line != *n) {
                end += 1;
            }
        }
        ranges.push(at..end);
        at = end;
    }
    if at + footer.len() != log.len() {
        return None;
    }
    let own = |i: usize| -> Option<f64> {
        let r = ranges.get(i)?;
        let before = r
            .start
            .checked_sub(1)
            .and_then(|k| log.get(k))
            .map_or(0.0, |l| l.done);
        let begin = log.get(r.start)?.before.max(before);
        let done = log.get(r.end.checked_sub(1)?)?.done;
        Some(done - begin)
    };
    Some(own(detect_at)? + own(op_at)?)
}

/// The bench as the gantry, logging for every line the clock before it and when the
/// motion queued so far ends after it.
pub(super) struct Timed {
    pub(super) bench: SimBench,
    pub(super) log: Rc<RefCell<Vec<Sent>>>,
}

/// A line the gantry sent: the line, the clock before it, and when the motion queued so far
/// ends after it.
pub(super) struct Sent {
    pub(super) line: String,
    pub(super) before: f64,
    pub(super) done: f64,
}

impl Gantry for Timed {
    fn send(&mut self, line: &str) -> Result<String, BackendError> {
        let before = self.bench.clock();
        let reply = self.bench.send(line);
        let done = {
            let b = self.bench.0.borrow();
            b.firmware.motion_end().max(b.firmware.clock())
        };
        self.log.borrow_mut().push(Sent {
            line: line.to_owned(),
            before,
            done,
        });
        reply
    }

    fn clock(&self) -> f64 {
        self.bench.clock()
    }

    fn message_box(&mut self) -> Result<Option<u64>, BackendError> {
        self.bench.message_box()
    }

    fn output(&mut self, port: u32) -> Result<Option<f64>, BackendError> {
        self.bench.output(port)
    }
}

/// The bench as the camera, scoring every frame it gives against the frame's truth (with
/// the executor's own detector and preset, so the reading is the executor's).
pub(super) struct Tap<'m> {
    pub(super) bench: SimBench,
    pub(super) detector: Detector<'m>,
    pub(super) hole_px: f64,
    pub(super) buckets: usize,
    pub(super) readings: Rc<RefCell<Vec<Reading>>>,
}

impl Camera for Tap<'_> {
    fn capture(&mut self) -> Result<Mat, BackendError> {
        let (img, truth) = self.bench.capture_with_truth()?;
        // Read from where the executor put the camera (it looks again from either side).
        let offset = {
            let b = self.bench.0.borrow();
            let (at, pose) = (b.firmware.commanded_position(), b.machine.capture_pose());
            [at[0] - pose[0], at[1] - pose[1]]
        };
        let reading = match self.detector.from_viewpoint(offset).detect(&img, "capture") {
            Ok(d) => Reading::new(&d, &truth, self.hole_px),
            Err(_) => Reading::unreadable(self.buckets),
        };
        self.readings.borrow_mut().push(reading);
        Ok(img)
    }
}
