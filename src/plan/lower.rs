//! Lowering: resolve, type, check and expand the syntax tree into a [`Plan`], following the
//! bench's state (where each tube is, what the rotor holds, whether its angle is known)
//! through every step.

use std::collections::{HashMap, HashSet};

use super::balance::{imbalance, suggest_balance, BalanceFix, Load};
use super::bench::{BenchState, TubeState};
use super::error::{PlanCode, PlanError};
use super::{AddedReason, Block, BucketNo, Place, Plan, PlanStep, SlotRef, StepAction, TubeInfo};
use crate::codegen::{sanitize_text, MAX_MESSAGE};
use crate::diag::did_you_mean;
use crate::machine::{Machine, Speed};
use crate::span::{LineIndex, Span};
use crate::syntax::ast::{self, ActionKind, Arg, BucketKind, Count, Item, Literal};
use crate::units::{Dimension, Duration, Length, Rcf, Rpm, Unit, Volume};

/// The most steps a plan may expand to (after `repeat`s).
pub const MAX_PLAN_STEPS: usize = 200_000;
/// The longest spin accepted.
const MAX_SPIN_S: f64 = 24.0 * 3600.0;
/// The longest wait accepted.
const MAX_WAIT_S: f64 = 7.0 * 24.0 * 3600.0;
/// The shortest spin or wait accepted: the firmware's dwells count milliseconds.
const MIN_DURATION_S: f64 = 0.001;
/// Relative speed error accepted on a fixed-speed centrifuge (rounding in written RCFs).
const FIXED_SPEED_TOLERANCE: f64 = 0.01;

/// The tube colours the vision pipeline tells apart.
pub const COLORS: &[&str] = &[
    "red", "orange", "yellow", "green", "pink", "purple", "blue", "clear",
];

/// The result of lowering: a plan when there were no errors, and every problem found.
#[derive(Debug)]
pub struct Lowered {
    pub plan: Option<Plan>,
    pub problems: Vec<PlanError>,
}

/// Lowers a syntax tree for a machine. `source` is the text the spans point into (for line
/// numbers only).
pub fn lower(protocol: &ast::Protocol, machine: &Machine, source: &str) -> Lowered {
    let mut l = Lowerer::new(machine, source);
    l.declare(&protocol.items);
    l.items(&protocol.items);
    l.finish(protocol)
}

struct LetDef {
    value: Literal,
    span: Span,
    used: bool,
}

struct Lowerer<'a> {
    m: &'a Machine,
    lines: LineIndex,
    problems: Vec<PlanError>,
    reported: HashSet<(PlanCode, Span)>,
    lets: HashMap<String, LetDef>,
    /// Tube names to their index in `bench.tubes`.
    by_name: HashMap<String, usize>,
    /// Slots two tubes were declared in: reported once, not again at every later use.
    double_booked: HashSet<SlotRef>,
    /// The bench as the protocol leaves it so far.
    bench: BenchState,
    /// The last protocol action in this block was a pause (or a fill/place after one).
    after_pause: bool,
    blocks: Vec<Block>,
    block: Option<usize>,
    steps: Vec<PlanStep>,
    overflow: bool,
    /// How many enclosing repeats run their body once because their count is too large.
    cut_short: usize,
}

impl<'a> Lowerer<'a> {
    fn new(m: &'a Machine, source: &str) -> Self {
        Lowerer {
            m,
            lines: LineIndex::new(source),
            problems: Vec::new(),
            reported: HashSet::new(),
            lets: HashMap::new(),
            by_name: HashMap::new(),
            double_booked: HashSet::new(),
            bench: BenchState::new(m.centrifuge.buckets as usize),
            after_pause: false,
            blocks: Vec::new(),
            block: None,
            steps: Vec::new(),
            overflow: false,
            cut_short: 0,
        }
    }

    /// Records a problem once per place (a body inside `repeat` is checked on every pass).
    fn report(&mut self, e: PlanError) {
        if self.reported.insert((e.code, e.span)) {
            self.problems.push(e);
        }
    }

    fn err(
        &mut self,
        code: PlanCode,
        span: Span,
        msg: impl Into<String>,
        label: impl Into<String>,
        help: impl Into<String>,
    ) {
        self.report(PlanError::new(code, span, msg).label(label).help(help));
    }

    // ---- declarations ----------------------------------------------------------------

    fn declare(&mut self, items: &[Item]) {
        let mut machine_seen: Option<Span> = None;
        for item in items {
            match item {
                Item::Machine(m) => {
                    if let Some(first) = machine_seen {
                        self.report(
                            PlanError::new(
                                PlanCode::Duplicate,
                                m.span,
                                "the machine is named twice",
                            )
                            .label("second machine")
                            .related(first, "first named here")
                            .help("a protocol runs on one machine; keep one `machine` line"),
                        );
                    }
                    machine_seen = Some(m.span);
                }
                Item::Let(def) => self.declare_let(def),
                Item::Tube(t) => self.declare_tube(t),
                Item::Step(_) | Item::Repeat(_) => {}
            }
        }
    }

    fn name_taken(&self, name: &str) -> Option<Span> {
        self.lets
            .get(name)
            .map(|d| d.span)
            .or_else(|| self.by_name.get(name).map(|&i| self.bench.tubes[i].span))
    }

    fn duplicate(&mut self, name: &str, span: Span, first: Span) {
        self.report(
            PlanError::new(
                PlanCode::Duplicate,
                span,
                format!("`{name}` is declared twice"),
            )
            .label("declared again")
            .related(first, "first declared here")
            .help("tube and constant names share one namespace; rename one"),
        );
    }

    fn declare_let(&mut self, def: &ast::Let) {
        if let Some(first) = self.name_taken(&def.name.name) {
            return self.duplicate(&def.name.name, def.name.span, first);
        }
        self.lets.insert(
            def.name.name.clone(),
            LetDef {
                value: def.value.clone(),
                span: def.name.span,
                used: false,
            },
        );
    }

    fn declare_tube(&mut self, t: &ast::Tube) {
        if let Some(first) = self.name_taken(&t.name.name) {
            return self.duplicate(&t.name.name, t.name.span, first);
        }
        let volume = self.volume(&t.volume);
        let volume_known = volume.is_some();
        let volume = volume.unwrap_or_default();
        let color = t.color.as_ref().and_then(|c| {
            let name = c.name.to_ascii_lowercase();
            if COLORS.contains(&name.as_str()) {
                Some(name)
            } else {
                let help = did_you_mean(&c.name, COLORS.iter().copied())
                    .unwrap_or_else(|| format!("colours are {}", COLORS.join(", ")));
                self.err(
                    PlanCode::UnknownColor,
                    c.span,
                    format!("`{}` is not a tube colour labrun can see", c.name),
                    "unknown colour",
                    help,
                );
                None
            }
        });
        let index = self.bench.tubes.len();
        let start = t.at.as_ref().and_then(|loc| self.slot(loc));
        if let Some(slot) = &start {
            if let Some(&other) = self.bench.slots.get(slot) {
                let other_span = self.bench.tubes[other].span;
                let other_name = self.bench.tubes[other].name.clone();
                self.report(
                    PlanError::new(
                        PlanCode::SlotOccupied,
                        t.at.as_ref().map_or(t.span, |l| l.span),
                        format!("{slot} already holds `{other_name}`"),
                    )
                    .label("taken")
                    .related(other_span, "placed here")
                    .help("give each tube its own slot"),
                );
                self.double_booked.insert(slot.clone());
            } else {
                self.bench.slots.insert(slot.clone(), index);
            }
        }
        let place = start.clone().map_or(Place::OffBench, Place::Slot);
        self.by_name.insert(t.name.name.clone(), index);
        self.bench.tubes.push(TubeState {
            name: t.name.name.clone(),
            span: t.name.span,
            declared: volume,
            volume,
            volume_known,
            doubt: false,
            color_refused: t.color.is_some() && color.is_none(),
            color,
            home: start.clone(),
            start,
            place,
            load_span: None,
            used: false,
        });
    }

    // ---- values ----------------------------------------------------------------------

    /// A quantity of the wanted dimension, in its base unit, with the unit it was written in.
    fn quantity(&mut self, arg: &Arg, want: Dimension) -> Option<(f64, Unit)> {
        let (q, via) = match arg {
            Arg::Quantity(q) => (*q, None),
            Arg::Ref(name) => {
                let (value, def_span) = self.constant(name, &format!("{want}"), "…")?;
                match value {
                    Literal::Quantity(q) => (q, Some(def_span)),
                    Literal::Number(n) => {
                        self.report(
                            PlanError::new(
                                PlanCode::UnitKind,
                                name.span,
                                format!(
                                    "`{}` is the bare number {}; {want} is needed here",
                                    name.name, n.value
                                ),
                            )
                            .label("no unit")
                            .related(n.span, "defined here")
                            .help(format!(
                                "give it a unit, e.g. `let {} = {} {}`",
                                name.name,
                                n.value,
                                example_unit(want)
                            )),
                        );
                        return None;
                    }
                }
            }
        };
        if q.unit.dimension() != want {
            let mut e = PlanError::new(
                PlanCode::UnitKind,
                arg.span(),
                format!(
                    "expected {want}, found {} {}",
                    crate::units::trim(q.value),
                    q.unit.symbol()
                ),
            )
            .label(format!("this is {}", q.unit.dimension()))
            .help(format!("write {want}, e.g. `1 {}`", example_unit(want)));
            if let Some(def) = via {
                e = e.related(def, "defined here");
            }
            self.report(e);
            return None;
        }
        Some((q.value * q.unit.to_base(), q.unit))
    }

    /// Looks up a `let` constant and marks it used, or reports that there is none.
    fn constant(
        &mut self,
        name: &ast::Ident,
        want: &str,
        example: &str,
    ) -> Option<(Literal, Span)> {
        if let Some(def) = self.lets.get_mut(&name.name) {
            def.used = true;
            return Some((def.value.clone(), def.span));
        }
        let nonfinite = matches!(
            name.name.to_ascii_lowercase().as_str(),
            "nan" | "inf" | "infinity"
        );
        let help = if self.by_name.contains_key(&name.name) {
            format!("`{}` is a tube; {want} is needed here", name.name)
        } else if nonfinite {
            format!(
                "`{}` is read as the name of a constant: labrun has no infinite or not-a-number values; write a finite quantity",
                name.name
            )
        } else {
            let names: Vec<&str> = self.lets.keys().map(String::as_str).collect();
            did_you_mean(&name.name, names)
                .unwrap_or_else(|| format!("declare it first: `let {} = {example}`", name.name))
        };
        self.err(
            PlanCode::UnknownName,
            name.span,
            format!("no constant named `{}`", name.name),
            "unknown name",
            help,
        );
        None
    }

    fn volume(&mut self, arg: &Arg) -> Option<Volume> {
        let (ul, _) = self.quantity(arg, Dimension::Volume)?;
        let cap = self.m.bucket_capacity();
        if ul < 0.0 {
            self.err(
                PlanCode::Volume,
                arg.span(),
                format!("a negative volume ({})", show_q(ul, "µL")),
                "negative",
                "volumes are zero (an empty tube) or more",
            );
            return None;
        }
        if ul > cap.0 {
            self.err(
                PlanCode::Volume,
                arg.span(),
                format!(
                    "{} does not fit: the buckets hold tubes of at most {cap}",
                    show_q(ul, "µL")
                ),
                "too much",
                format!("the {} holds {cap} tubes", self.m.centrifuge.model),
            );
            return None;
        }
        Some(Volume(ul))
    }

    fn duration(&mut self, arg: &Arg, max_s: f64, what: &str) -> Option<Duration> {
        let (s, unit) = self.quantity(arg, Dimension::Duration)?;
        let written = show_q(s / unit.to_base(), unit.symbol());
        if s <= 0.0 {
            self.err(
                PlanCode::Duration,
                arg.span(),
                format!("a {what} of {written} is not a positive duration"),
                "not positive",
                format!("a {what} lasts more than 0 s; remove it if it is not needed"),
            );
            return None;
        }
        if s < MIN_DURATION_S {
            self.err(
                PlanCode::Duration,
                arg.span(),
                format!("a {what} of {written} is shorter than 1 ms"),
                "too short",
                "the firmware times dwells in whole milliseconds; check the unit",
            );
            return None;
        }
        if s > max_s {
            self.err(
                PlanCode::Duration,
                arg.span(),
                format!(
                    "a {what} of {} is longer than labrun allows ({})",
                    human(s),
                    human(max_s)
                ),
                "too long",
                "check the unit: `min` and `h` are easy to mix up",
            );
            return None;
        }
        Some(Duration(s))
    }

    fn count(&mut self, count: &Count, quiet: bool) -> Option<u64> {
        match count {
            Count::Literal(n) => Some(n.value),
            Count::Ref(name) => {
                let (value, def_span) = if quiet {
                    let def = self.lets.get(&name.name)?;
                    (def.value.clone(), def.span)
                } else {
                    self.constant(name, "a repeat count", "3")?
                };
                match value {
                    Literal::Number(ref n)
                        if n.value >= 0.0
                            && n.value.fract() == 0.0
                            && n.value <= u64::MAX as f64 =>
                    {
                        Some(n.value as u64)
                    }
                    Literal::Number(ref n) if n.value.fract() == 0.0 && n.value > 0.0 => {
                        if !quiet {
                            self.report(
                                PlanError::new(
                                    PlanCode::TooLarge,
                                    name.span,
                                    format!(
                                        "`{}` is {}, more times than any plan can repeat",
                                        name.name,
                                        show(n.value)
                                    ),
                                )
                                .label("too many")
                                .related(def_span, "defined here")
                                .help(format!("a plan has at most {MAX_PLAN_STEPS} steps")),
                            );
                        }
                        None
                    }
                    _ => {
                        if !quiet {
                            let is = match &value {
                                Literal::Number(n) => format!("{}, not", show(n.value)),
                                Literal::Quantity(_) => "a quantity, not".to_owned(),
                            };
                            self.report(
                                PlanError::new(
                                    PlanCode::UnitKind,
                                    name.span,
                                    format!("`{}` is {is} a whole number of times", name.name),
                                )
                                .label("not a count")
                                .related(def_span, "defined here")
                                .help(
                                    "a repeat count is a whole number of 0 or more, without a unit",
                                ),
                            );
                        }
                        None
                    }
                }
            }
        }
    }

    fn slot(&mut self, loc: &ast::Location) -> Option<SlotRef> {
        let Some(rack) = self.m.rack(&loc.rack.name) else {
            let names: Vec<&str> = self.m.racks.iter().map(|r| r.name.as_str()).collect();
            let help = did_you_mean(&loc.rack.name, names.iter().copied()).unwrap_or_else(|| {
                let quoted: Vec<String> = names.iter().map(|n| format!("`{n}`")).collect();
                match quoted.as_slice() {
                    [one] => format!("machine `{}` has one rack: {one}", self.m.name),
                    _ => format!(
                        "machine `{}` has the racks {}",
                        self.m.name,
                        quoted.join(", ")
                    ),
                }
            });
            self.err(
                PlanCode::UnknownLocation,
                loc.rack.span,
                format!(
                    "machine `{}` has no rack named `{}`",
                    self.m.name, loc.rack.name
                ),
                "unknown rack",
                help,
            );
            return None;
        };
        let Some((row, col)) = rack.slot(&loc.slot.value) else {
            self.err(
                PlanCode::UnknownLocation,
                loc.slot.span,
                format!("rack `{}` has no slot {}", rack.name, loc.slot.value),
                "no such slot",
                format!("rack `{}` has {}", rack.name, rack.extent_text()),
            );
            return None;
        };
        let p = rack.slot_xy(row, col);
        let axes = &self.m.gantry.axes;
        if !axes.x.contains(p.x) || !axes.y.contains(p.y) {
            self.err(
                PlanCode::OutOfReach,
                loc.span,
                format!(
                    "{}.{} is at ({:.1}, {:.1}) mm, outside the gantry's reach",
                    rack.name, loc.slot.value, p.x, p.y
                ),
                "out of reach",
                format!(
                    "the gantry reaches x {}..{} and y {}..{} mm; use another slot",
                    axes.x.min, axes.x.max, axes.y.min, axes.y.max
                ),
            );
            return None;
        }
        Some(SlotRef {
            rack: rack.name.clone(),
            row,
            col,
        })
    }

    fn tube(&mut self, id: &ast::Ident) -> Option<usize> {
        if let Some(&i) = self.by_name.get(&id.name) {
            self.bench.tubes[i].used = true;
            return Some(i);
        }
        let help = if self.lets.contains_key(&id.name) {
            format!("`{}` is a constant, not a tube", id.name)
        } else {
            let names: Vec<&str> = self.bench.tubes.iter().map(|t| t.name.as_str()).collect();
            did_you_mean(&id.name, names)
                .unwrap_or_else(|| format!("declare it: `tube {} 1.5 mL at rack.A1`", id.name))
        };
        self.err(
            PlanCode::UnknownTube,
            id.span,
            format!("no tube named `{}`", id.name),
            "unknown tube",
            help,
        );
        None
    }

    // ---- steps -----------------------------------------------------------------------

    fn push(&mut self, action: StepAction, span: Span, added: Option<AddedReason>) {
        if self.steps.len() >= MAX_PLAN_STEPS {
            if !self.overflow {
                self.overflow = true;
                self.err(
                    PlanCode::TooLarge,
                    span,
                    format!("the plan grows past {MAX_PLAN_STEPS} steps here"),
                    "limit reached",
                    "use fewer repeats, or split the protocol into runs",
                );
            }
            return;
        }
        let line = self.lines.line(span.start);
        self.steps.push(PlanStep {
            block: self.block,
            action,
            span,
            line,
            added,
        });
    }

    fn add(&mut self, action: StepAction, span: Span, reason: AddedReason) {
        self.push(action, span, Some(reason));
    }

    fn ensure_homed(&mut self, span: Span) {
        if !self.bench.homed {
            self.bench.homed = true;
            self.add(StepAction::Home, span, AddedReason::HomeAtStart);
        }
    }

    /// Before touching the rotor: the tool must be on and the rotor's angle known.
    fn ensure_ready_for_rotor(&mut self, span: Span) {
        if !self.bench.tool {
            self.bench.tool = true;
            self.bench.parked = false;
            self.add(StepAction::AttachTool, span, AddedReason::AttachTool);
        }
        if let Some(reason) = self.bench.rotor.take() {
            self.bench.parked = false;
            let expect = self.bench.expectation();
            self.check_identities(span);
            self.bench.rotor_touched = false;
            self.add(StepAction::Detect { expect }, span, reason);
        }
    }

    /// Before a spin and at the end: if a tube went into or out of a bucket since the camera
    /// last looked, look again, so that a grip that missed stops the run before it matters.
    fn verify_rotor(&mut self, span: Span, reason: AddedReason) {
        if self.bench.rotor_touched && self.bench.rotor.is_none() {
            self.bench.rotor_touched = false;
            self.bench.parked = false;
            let expect = self.bench.expectation();
            self.check_identities(span);
            self.add(StepAction::Detect { expect }, span, reason);
        }
    }

    /// Whether the camera can tell which bucket holds which tube at a detect here. The
    /// rotor's angle is unknown at every detect (it may have turned since it was last seen:
    /// a spin, or a hand on it), and a rotor of n buckets looks the same turned by any
    /// multiple of 360/n degrees. So if turning the buckets' expected looks by one of those
    /// steps gives the same looks, two tubes could have swapped places unseen. A tube's look
    /// is its colour; a tube declared without one looks clear, as the executor expects it.
    fn check_identities(&mut self, at: Span) {
        // A rotor with a mark shows which bucket is which, whatever the tubes look like.
        if self.m.centrifuge.fiducial.is_some() {
            return;
        }
        let n = self.bench.buckets.len();
        if self
            .bench
            .buckets
            .iter()
            .flatten()
            .any(|&t| self.bench.tubes[t].color_refused)
        {
            return;
        }
        let look = |b: usize| {
            self.bench.buckets[b].map(|t| self.bench.tubes[t].color.as_deref().unwrap_or("clear"))
        };
        for k in 1..n {
            if !(0..n).all(|i| look(i) == look((i + k) % n)) {
                continue;
            }
            let Some(i) = (0..n).find(|&i| self.bench.buckets[i].is_some()) else {
                return;
            };
            let j = (i + k) % n;
            let (Some(a), Some(b)) = (self.bench.buckets[i], self.bench.buckets[j]) else {
                return;
            };
            let (ta, tb) = (&self.bench.tubes[a], &self.bench.tubes[b]);
            let describe = |t: &TubeState| {
                t.color
                    .as_deref()
                    .map_or("has no colour, so looks clear".to_owned(), |c| {
                        format!("is {c}")
                    })
            };
            let e = PlanError::new(
                PlanCode::LookAlike,
                ta.span,
                format!(
                    "`{}` (bucket {}) and `{}` (bucket {}) look alike to the camera: on a rotor turned by {} degrees they could swap places unseen",
                    ta.name,
                    i + 1,
                    tb.name,
                    j + 1,
                    show(360.0 * k as f64 / n as f64)
                ),
            )
            .label(format!("`{}` {}", ta.name, describe(ta)))
            .related(tb.span, format!("`{}` {}", tb.name, describe(tb)))
            .related(at, "the camera must tell them apart here")
            .help(
                "give the tubes different colours (`color red`, `color blue`, ...), load them so that no turn of the rotor maps one's colour pattern onto the other's, or mark the rotor (`centrifuge.fiducial` in the machine file)",
            );
            self.report(e);
            return;
        }
    }

    fn items(&mut self, items: &[Item]) {
        for item in items {
            if self.overflow {
                return;
            }
            match item {
                Item::Step(step) => self.step(step),
                Item::Repeat(r) => {
                    let size = self.size_items(&r.body);
                    self.repeat(&r.count, size, |l| l.items(&r.body));
                }
                Item::Machine(_) | Item::Let(_) | Item::Tube(_) => {}
            }
        }
    }

    /// Runs a repeat's body as many times as its count says, or once (to check it) when the
    /// count is unusable or would make the plan too large.
    fn repeat(&mut self, count: &Count, body_size: u64, mut body: impl FnMut(&mut Self)) {
        let Some((n, cut)) = self.repeat_count(count, body_size) else {
            return;
        };
        self.cut_short += usize::from(cut);
        for _ in 0..n {
            if self.overflow {
                break;
            }
            body(self);
        }
        self.cut_short -= usize::from(cut);
    }

    /// How many times to run a repeat's body, and whether that is once in place of a count
    /// that would make the plan too large. Inside a body run once for that reason, a repeat
    /// that is too large is not reported again: the outer one's total counts it.
    fn repeat_count(&mut self, count: &Count, body_size: u64) -> Option<(u64, bool)> {
        let Some(n) = self.count(count, false) else {
            return Some((1, false));
        };
        if n == 0 {
            self.err(
                PlanCode::NeverRuns,
                count.span(),
                "`repeat 0` never runs its body",
                "zero",
                "remove the block, or give a count of 1 or more",
            );
            return None;
        }
        let total = n
            .saturating_mul(body_size.max(1))
            .saturating_add(self.steps.len() as u64);
        if total > MAX_PLAN_STEPS as u64 {
            if self.cut_short == 0 {
                self.err(
                    PlanCode::TooLarge,
                    count.span(),
                    format!("`repeat {n}` would make the plan about {} steps long; the limit is {MAX_PLAN_STEPS}", fmt_big(total)),
                    "too many",
                    "use fewer repeats, or split the protocol into runs",
                );
            }
            return Some((1, true));
        }
        Some((n, false))
    }

    /// How much work a body is to lay out: at least one unit for every step, action and
    /// pass of a repeat, whether or not it adds a plan step, so that nested repeats of
    /// nothing (`repeat 100000 { repeat 100000 { } }`) are bounded like any other.
    fn size_items(&mut self, items: &[Item]) -> u64 {
        items
            .iter()
            .map(|i| match i {
                Item::Step(s) => self.size_actions(&s.actions).max(1),
                Item::Repeat(r) => self.size_repeat(&r.count, |l| l.size_items(&r.body)),
                _ => 0,
            })
            .fold(0u64, u64::saturating_add)
    }

    fn size_actions(&mut self, actions: &[ast::Action]) -> u64 {
        actions
            .iter()
            .map(|a| match &a.kind {
                ActionKind::Repeat(r) => self.size_repeat(&r.count, |l| l.size_actions(&r.body)),
                _ => 1,
            })
            .fold(0u64, u64::saturating_add)
    }

    /// A repeat's work: its passes times its body's (a body that is never run costs one).
    fn size_repeat(&mut self, count: &Count, body: impl FnOnce(&mut Self) -> u64) -> u64 {
        match self.count(count, true).unwrap_or(1) {
            0 => 1,
            n => n.saturating_mul(body(self).max(1)),
        }
    }

    fn step(&mut self, step: &ast::Step) {
        if step.actions.is_empty() {
            self.err(
                PlanCode::EmptyStep,
                step.name.span,
                format!("step \"{}\" has no actions", step.name.value.escape_debug()),
                "empty",
                "remove it, or add what it should do",
            );
        }
        self.blocks.push(Block {
            name: step.name.value.clone(),
            span: step.span,
        });
        self.block = Some(self.blocks.len() - 1);
        self.after_pause = false;
        self.actions(&step.actions);
        self.block = None;
        self.after_pause = false;
    }

    fn actions(&mut self, actions: &[ast::Action]) {
        for a in actions {
            if self.overflow {
                return;
            }
            self.action(a);
        }
    }

    fn action(&mut self, a: &ast::Action) {
        let span = a.span;
        if !matches!(a.kind, ActionKind::Home | ActionKind::Repeat(_)) {
            self.ensure_homed(span);
        }
        let follows_pause = std::mem::replace(&mut self.after_pause, false);
        match &a.kind {
            ActionKind::Home => {
                self.bench.homed = true;
                self.bench.parked = false;
                self.push(StepAction::Home, span, None);
            }
            ActionKind::Detect => {
                self.bench.rotor = None;
                self.bench.rotor_touched = false;
                self.bench.parked = false;
                let expect = self.bench.expectation();
                self.check_identities(span);
                self.push(StepAction::Detect { expect }, span, None);
            }
            ActionKind::Load { tube, bucket } => self.load(tube, bucket, span),
            ActionKind::Unload { tube, to } => self.unload(tube, to.as_ref(), span),
            ActionKind::Spin { speed, duration } => self.spin(speed, duration, span),
            ActionKind::Wait { duration } => {
                if let Some(d) = self.duration(duration, MAX_WAIT_S, "wait") {
                    self.push(StepAction::Wait { duration_s: d }, span, None);
                }
            }
            ActionKind::Pause { message } => {
                self.after_pause = true;
                self.bench
                    .rotor
                    .get_or_insert(AddedReason::RotorMovedByOperator);
                let text = &message.value;
                if text.trim().is_empty() {
                    self.err(
                        PlanCode::Message,
                        message.span,
                        "an empty pause message",
                        "empty",
                        "tell the operator what to do before they continue",
                    );
                } else if sanitize_text(text, usize::MAX) != collapse_ws(text) {
                    self.err(
                        PlanCode::Message,
                        message.span,
                        "the message holds characters the firmware cannot show",
                        "will be altered",
                        format!(
                            "it will be shown as \"{}\"",
                            sanitize_text(text, MAX_MESSAGE)
                        ),
                    );
                } else if text.chars().count() > MAX_MESSAGE {
                    self.err(
                        PlanCode::Message,
                        message.span,
                        format!("the message is {} characters; the firmware's prompt shows {MAX_MESSAGE}", text.chars().count()),
                        "will be cut",
                        format!("it will be shown as \"{}\"", sanitize_text(text, MAX_MESSAGE)),
                    );
                }
                self.push(
                    StepAction::Pause {
                        message: text.clone(),
                    },
                    span,
                    None,
                );
            }
            ActionKind::Fill { tube, volume } => {
                self.after_pause = follows_pause;
                self.needs_pause(follows_pause, "fill", span);
                let t = self.tube(tube);
                let v = self.volume(volume);
                let (Some(t), Some(v)) = (t, v) else {
                    if let Some(t) = t {
                        self.bench.tubes[t].volume_known = false;
                    }
                    return;
                };
                self.bench.tubes[t].volume = v;
                self.bench.tubes[t].volume_known = true;
                let name = self.bench.tubes[t].name.clone();
                self.push(
                    StepAction::Fill {
                        tube: name,
                        volume_ul: v,
                    },
                    span,
                    None,
                );
            }
            ActionKind::Place { tube, at } => {
                self.after_pause = follows_pause;
                self.needs_pause(follows_pause, "place", span);
                let (Some(t), Some(slot)) = (self.tube(tube), self.slot(at)) else {
                    return;
                };
                if let Place::Bucket(b) = self.bench.tubes[t].place {
                    let name = self.bench.tubes[t].name.clone();
                    self.err(
                        PlanCode::NotInCentrifuge,
                        tube.span,
                        format!(
                            "`{name}` is in bucket {}; the operator cannot `place` it",
                            b + 1
                        ),
                        "in the centrifuge",
                        format!("`unload {name}` first; labrun keeps track of tubes in the rotor"),
                    );
                    return;
                }
                if !self.free_slot(&slot, t, at.span) {
                    return;
                }
                self.bench.move_to_slot(t, slot.clone());
                let name = self.bench.tubes[t].name.clone();
                self.push(
                    StepAction::Place {
                        tube: name,
                        at: slot,
                    },
                    span,
                    None,
                );
            }
            ActionKind::Repeat(r) => {
                let size = self.size_actions(&r.body);
                self.repeat(&r.count, size, |l| l.actions(&r.body));
            }
        }
    }

    fn needs_pause(&mut self, ok: bool, what: &str, span: Span) {
        if !ok {
            self.err(
                PlanCode::NeedsPause,
                span,
                format!("`{what}` records what the operator did, but no pause comes before it"),
                "no pause before this",
                format!("put `{what}` right after the `pause` that asks the operator to do it"),
            );
        }
    }

    fn free_slot(&mut self, slot: &SlotRef, tube: usize, span: Span) -> bool {
        if self.double_booked.contains(slot) {
            return true;
        }
        match self.bench.slots.get(slot) {
            Some(&other) if other != tube => {
                let name = self.bench.tubes[other].name.clone();
                let free = self.bench.first_free_slot(self.m, &slot.rack);
                let help = free
                    .map_or("every slot is taken; unload a tube first".to_owned(), |s| {
                        format!("{s} is free")
                    });
                self.err(
                    PlanCode::SlotOccupied,
                    span,
                    format!("{slot} is taken by `{name}` at this point"),
                    "taken",
                    help,
                );
                false
            }
            _ => true,
        }
    }

    fn load(&mut self, tube: &ast::Ident, spec: &ast::BucketSpec, span: Span) {
        let Some(t) = self.tube(tube) else { return };
        let name = self.bench.tubes[t].name.clone();
        let from = match self.bench.tubes[t].place.clone() {
            Place::Slot(s) => s,
            Place::OffBench => {
                let decl = self.bench.tubes[t].span;
                self.report(
                    PlanError::new(PlanCode::NotPlaced, tube.span, format!("`{name}` is not on the bench yet"))
                        .label("not placed")
                        .related(decl, "declared without a location")
                        .help(format!("give it a start (`tube {name} … at rack.A1`) or `place {name} at …` after a pause")),
                );
                return;
            }
            Place::Bucket(b) => {
                let mut e = PlanError::new(
                    PlanCode::LoadedTwice,
                    tube.span,
                    format!("`{name}` is already in bucket {}", b + 1),
                )
                .label("loaded again");
                if let Some(first) = self.bench.tubes[t].load_span {
                    e = e.related(first, "loaded here");
                }
                self.report(e.help(format!("unload `{name}` before loading it again")));
                return;
            }
        };
        let Some(bucket) = self.pick_bucket(t, spec) else {
            self.bench.tubes[t].doubt = true;
            return;
        };
        self.bench.tubes[t].doubt = false;
        self.ensure_ready_for_rotor(span);
        self.bench.slots.remove(&from);
        self.bench.buckets[bucket] = Some(t);
        self.bench.tubes[t].place = Place::Bucket(bucket);
        self.bench.tubes[t].home = Some(from.clone());
        self.bench.tubes[t].load_span = Some(span);
        self.bench.parked = false;
        self.bench.rotor_touched = true;
        self.push(
            StepAction::Load {
                tube: name,
                from,
                bucket: BucketNo(bucket),
            },
            span,
            None,
        );
    }

    fn pick_bucket(&mut self, t: usize, spec: &ast::BucketSpec) -> Option<usize> {
        let n = self.bench.buckets.len();
        let free: Vec<usize> = (0..n)
            .filter(|&b| self.bench.buckets[b].is_none())
            .collect();
        if free.is_empty() {
            let occ = self.bench.occupant_list();
            self.err(
                PlanCode::RotorFull,
                spec.span,
                format!("all {n} buckets are full ({occ})"),
                "no free bucket",
                "unload a tube first; the rotor holds one tube per bucket",
            );
            return None;
        }
        let bucket = match &spec.kind {
            BucketKind::Any => {
                // The free bucket that leaves the rotor best balanced; the lowest on a tie.
                let mass = self.bench.mass(self.m, t);
                let loads = self.bench.loads(self.m);
                let s = imbalance(self.m, &loads);
                let score = |b: usize| (s + self.m.bucket_dir(b) * mass).norm();
                let best = free
                    .iter()
                    .copied()
                    .fold(None::<(usize, f64)>, |acc, b| match acc {
                        Some((_, v)) if v <= score(b) + 1e-9 => acc,
                        _ => Some((b, score(b))),
                    });
                return best.map(|(b, _)| b);
            }
            BucketKind::Number(k) => {
                if k.value == 0 || k.value > n as u64 {
                    self.err(
                        PlanCode::NoSuchBucket,
                        k.span,
                        format!("machine `{}` has buckets 1 to {n}", self.m.name),
                        "no such bucket",
                        format!("choose a bucket from 1 to {n}, or `bucket any`"),
                    );
                    return None;
                }
                k.value as usize - 1
            }
            BucketKind::Opposite(other) => {
                let o = self.tube(other)?;
                let Place::Bucket(ob) = self.bench.tubes[o].place else {
                    let oname = self.bench.tubes[o].name.clone();
                    self.err(
                        PlanCode::NotPlaced,
                        other.span,
                        format!("`{oname}` is not in the centrifuge, so it has no opposite bucket"),
                        "not loaded",
                        format!("load `{oname}` first"),
                    );
                    return None;
                };
                let Some(b) = self.m.opposite(ob) else {
                    self.err(PlanCode::NoOpposite, spec.span, format!("a {n}-bucket rotor has no bucket opposite another"), "no opposite", "name the bucket, or use `bucket any`: labrun picks the one that balances best");
                    return None;
                };
                b
            }
        };
        if let Some(o) = self.bench.buckets[bucket] {
            let oname = self.bench.tubes[o].name.clone();
            let free_list = free
                .iter()
                .map(|b| (b + 1).to_string())
                .collect::<Vec<_>>()
                .join(", ");
            self.err(
                PlanCode::BucketOccupied,
                spec.span,
                format!("bucket {} already holds `{oname}`", bucket + 1),
                "occupied",
                format!("free buckets: {free_list}"),
            );
            return None;
        }
        Some(bucket)
    }

    fn unload(&mut self, tube: &ast::Ident, to: Option<&ast::Location>, span: Span) {
        let Some(t) = self.tube(tube) else { return };
        let name = self.bench.tubes[t].name.clone();
        let Place::Bucket(bucket) = self.bench.tubes[t].place else {
            if self.bench.tubes[t].doubt {
                // Its load was refused; from here it is where the protocol means it to be.
                self.bench.tubes[t].doubt = false;
                return;
            }
            let where_ = self.bench.tubes[t].place.clone();
            self.err(
                PlanCode::NotInCentrifuge,
                tube.span,
                format!("`{name}` is not in the centrifuge (it is {where_})"),
                "not loaded",
                format!("only tubes in the rotor can be unloaded; load `{name}` first"),
            );
            return;
        };
        let dest = match to {
            Some(loc) => {
                let Some(slot) = self.slot(loc) else { return };
                if !self.free_slot(&slot, t, loc.span) {
                    return;
                }
                slot
            }
            None => {
                let Some(home) = self.bench.tubes[t].home.clone() else {
                    return;
                };
                if !self.free_slot(&home, t, span) {
                    return;
                }
                home
            }
        };
        self.ensure_ready_for_rotor(span);
        self.bench.buckets[bucket] = None;
        self.bench.move_to_slot(t, dest.clone());
        self.bench.parked = false;
        self.bench.rotor_touched = true;
        self.push(
            StepAction::Unload {
                tube: name,
                bucket: BucketNo(bucket),
                to: dest,
            },
            span,
            None,
        );
    }

    fn spin(&mut self, speed: &Arg, duration: &Arg, span: Span) {
        let r = self.m.swing_radius();
        let speed = self
            .quantity(speed, Dimension::Speed)
            .and_then(|(v, unit)| self.speed(v, unit, speed.span(), r));
        let duration = self.duration(duration, MAX_SPIN_S, "spin");
        let loads = self.bench.loads(self.m);
        if self.bench.tubes.iter().any(|t| t.doubt) {
            // A refused load leaves the rotor's contents unknown.
        } else if loads.is_empty() {
            self.err(
                PlanCode::EmptySpin,
                span,
                "the rotor is empty at this spin",
                "nothing loaded",
                "load the tubes to spin first, or remove the spin",
            );
        } else if self
            .bench
            .buckets
            .iter()
            .flatten()
            .all(|&t| self.bench.tubes[t].volume_known)
        {
            self.check_balance(&loads, span);
        }
        let (Some((rpm, rcf)), Some(duration)) = (speed, duration) else {
            return;
        };
        self.verify_rotor(span, AddedReason::VerifyBeforeSpin);
        if !self.bench.parked {
            self.bench.parked = true;
            self.add(StepAction::Park, span, AddedReason::ClearBeforeSpin);
        }
        self.bench.rotor = Some(AddedReason::RotorMovedBySpin);
        self.push(
            StepAction::Spin {
                rpm,
                rcf,
                duration_s: duration,
            },
            span,
            None,
        );
    }

    /// Checks a requested speed (rpm or ×g) against the centrifuge; returns both forms.
    fn speed(&mut self, value: f64, unit: Unit, span: Span, r: Length) -> Option<(Rpm, Rcf)> {
        if value <= 0.0 {
            self.err(
                PlanCode::Speed,
                span,
                "a spin needs a positive speed",
                "not positive",
                self.m.speed_range_text(),
            );
            return None;
        }
        let rpm = match unit {
            Unit::Rpm => Rpm(value),
            _ => Rcf(value).to_rpm(r),
        };
        let ok = match self.m.centrifuge.speed {
            Speed::FixedRpm(fixed) => {
                if ((rpm.0 - fixed) / fixed).abs() <= FIXED_SPEED_TOLERANCE {
                    // A fixed-speed centrifuge makes its one speed, whatever was rounded.
                    return Some((Rpm(fixed), Rpm(fixed).to_rcf(r)));
                }
                false
            }
            Speed::VariableRpm { min, max } => {
                rpm.0 >= min * (1.0 - 1e-9) && rpm.0 <= max * (1.0 + 1e-9)
            }
        };
        if !ok {
            let asked = match unit {
                Unit::Rpm => show_q(value, "rpm"),
                _ => format!(
                    "{} (it would need {})",
                    show_q(value, "×g"),
                    show_q(rpm.0.round(), "rpm")
                ),
            };
            self.err(
                PlanCode::Speed,
                span,
                format!(
                    "centrifuge `{}` cannot spin at {asked}",
                    self.m.centrifuge.model
                ),
                "impossible speed",
                self.m.speed_range_text(),
            );
            return None;
        }
        Some((rpm, rpm.to_rcf(r)))
    }

    fn check_balance(&mut self, loads: &[Load], span: Span) {
        let s = imbalance(self.m, loads);
        let tol = self.m.centrifuge.balance_tolerance_g;
        if s.norm() <= tol {
            return;
        }
        let loaded: Vec<String> = loads
            .iter()
            .filter_map(|l| self.bench.buckets[l.bucket].map(|t| self.bench.tubes[t].name.clone()))
            .collect();
        let loaded_refs: Vec<&str> = loaded.iter().map(String::as_str).collect();
        let spare: Vec<(String, f64)> = (0..self.bench.tubes.len())
            .filter(|&t| matches!(self.bench.tubes[t].place, Place::Slot(_)))
            .map(|t| (self.bench.tubes[t].name.clone(), self.bench.mass(self.m, t)))
            .collect();
        let spare_refs: Vec<(&str, f64)> = spare.iter().map(|(n, m)| (n.as_str(), *m)).collect();
        let help = match suggest_balance(self.m, loads, &loaded_refs, &spare_refs) {
            Some(BalanceFix::LoadTube { tube, bucket }) => {
                format!("load `{tube}` into bucket {} to balance it", bucket + 1)
            }
            Some(BalanceFix::LoadNew { bucket, volume_ul }) => {
                format!(
                    "load a balance tube holding {} of water into bucket {}",
                    Volume(volume_ul.round()),
                    bucket + 1
                )
            }
            Some(BalanceFix::Fill { tube, volume_ul }) => {
                format!(
                    "fill `{tube}` to {} (after a pause) to balance it",
                    Volume(volume_ul.round())
                )
            }
            None => {
                let opposite: Vec<String> = loads
                    .iter()
                    .filter_map(|l| self.m.opposite(l.bucket))
                    .filter(|b| self.bench.buckets[*b].is_none())
                    .map(|b| (b + 1).to_string())
                    .collect();
                if opposite.len() == loads.len() {
                    format!("no single tube balances it; put a tube of equal mass opposite each loaded tube (buckets {})", opposite.join(", "))
                } else {
                    "no single tube balances it; arrange the tubes so their centre of mass lies on the rotor axis".to_owned()
                }
            }
        };
        let contents = self.bench.occupant_list();
        self.err(
            PlanCode::Unbalanced,
            span,
            format!(
                "the rotor is unbalanced at this spin: {:.2} g off centre at the swing radius ({:.1} g·mm), tolerance {} g",
                s.norm(),
                s.norm() * self.m.centrifuge.swing_radius,
                tol
            ),
            format!("unbalanced: {contents}"),
            help,
        );
    }

    fn finish(mut self, protocol: &ast::Protocol) -> Lowered {
        let end = Span::new(protocol.span.end.saturating_sub(1), protocol.span.end);
        if !self.overflow {
            self.verify_rotor(end, AddedReason::VerifyAtEnd);
        }
        if self.steps.iter().any(|s| s.action.moves()) && !self.bench.parked && !self.overflow {
            self.add(StepAction::Park, end, AddedReason::ParkAtEnd);
        }
        let left: Vec<String> = self
            .bench
            .buckets
            .iter()
            .flatten()
            .map(|&t| self.bench.tubes[t].name.clone())
            .collect();
        if !left.is_empty() {
            let list = left
                .iter()
                .map(|n| format!("`{n}`"))
                .collect::<Vec<_>>()
                .join(", ");
            self.err(
                PlanCode::LeftInRotor,
                end,
                format!("the protocol ends with {list} still in the centrifuge"),
                "ends here",
                "unload every tube, or the next run starts with a loaded rotor",
            );
        }
        let mut unused: Vec<(Span, String, PlanCode)> = Vec::new();
        for t in &self.bench.tubes {
            if !t.used {
                unused.push((t.span, t.name.clone(), PlanCode::UnusedTube));
            }
        }
        for (name, d) in &self.lets {
            if !d.used {
                unused.push((d.span, name.clone(), PlanCode::UnusedName));
            }
        }
        unused.sort_by(|a, b| (a.0, &a.1).cmp(&(b.0, &b.1)));
        for (span, name, code) in unused {
            let what = if code == PlanCode::UnusedTube {
                "tube"
            } else {
                "constant"
            };
            self.err(
                code,
                span,
                format!("the {what} `{name}` is never used"),
                "unused",
                "remove it, or use it in a step",
            );
        }
        self.problems.sort_by_key(|p| (p.span.start, p.span.end));
        let has_errors = self.problems.iter().any(|p| p.is_error());
        let plan = (!has_errors).then(|| Plan {
            protocol: protocol.name.value.clone(),
            machine: self.m.name.clone(),
            tubes: self
                .bench
                .tubes
                .iter()
                .map(|t| TubeInfo {
                    name: t.name.clone(),
                    volume_ul: t.declared,
                    color: t.color.clone(),
                    start: t.start.clone(),
                    span: t.span,
                })
                .collect(),
            blocks: std::mem::take(&mut self.blocks),
            steps: std::mem::take(&mut self.steps),
            final_locations: self
                .bench
                .tubes
                .iter()
                .map(|t| (t.name.clone(), t.place.clone()))
                .collect(),
        });
        Lowered {
            plan,
            problems: self.problems,
        }
    }
}

fn example_unit(d: Dimension) -> &'static str {
    match d {
        Dimension::Volume => "mL",
        Dimension::Duration => "s",
        Dimension::Speed => "xg",
        Dimension::Length => "mm",
    }
}

/// A number for a message: as written for everyday sizes, in scientific notation for the
/// absurd ones (`1e308`, not 309 digits).
fn show(v: f64) -> String {
    if v != 0.0 && (v.abs() >= 1e9 || v.abs() < 1e-3) {
        // Four significant digits: `1.221e152`, `1e308`.
        let s = format!("{v:.3e}");
        let (mantissa, exp) = s.split_once('e').unwrap_or((&s, "0"));
        let mantissa = mantissa.trim_end_matches('0').trim_end_matches('.');
        format!("{mantissa}e{exp}")
    } else {
        crate::units::trim(v)
    }
}

/// A duration as a person reads it ("90 s", "2 min", "30 h"), with [`show`]'s number.
fn human(s: f64) -> String {
    match s {
        s if s < 120.0 => show_q(s, "s"),
        s if s < 7200.0 => show_q(s / 60.0, "min"),
        s => show_q(s / 3600.0, "h"),
    }
}

/// A quantity for a message, with [`show`]'s number.
fn show_q(v: f64, symbol: &str) -> String {
    format!("{} {symbol}", show(v))
}

fn collapse_ws(s: &str) -> String {
    s.split_whitespace().collect::<Vec<_>>().join(" ")
}

fn fmt_big(n: u64) -> String {
    if n >= 1_000_000_000 {
        format!("{:.1e}", n as f64)
    } else {
        n.to_string()
    }
}
