//! The executor's ledger: where it believes every tube is, and how sure it is.
//!
//! The ledger follows the plan line by line, not step by step: a tube is at its source until
//! the gripper closes on it, in the gripper until the gripper opens over its destination, and
//! at the destination after that. So a run that stops in the middle of a load still says where
//! the tube is. A detect that agrees confirms every bucket; one that disagrees puts the tubes
//! it disagrees about in doubt, with what the camera saw and where else the tube may be.

use serde::Serialize;

use crate::plan::{Place, Plan, StepAction};

/// Where one tube is, as far as the executor knows.
#[derive(Debug, Clone, PartialEq, Serialize)]
pub struct Entry {
    pub tube: String,
    /// Where the tube is, or where it should be if `doubt` is set.
    pub at: Where,
    /// Set when the camera disagreed: what it saw, and where else the tube may be.
    #[serde(skip_serializing_if = "Option::is_none")]
    pub doubt: Option<String>,
}

/// A tube's place, or the gripper (between a pick and a place).
#[derive(Debug, Clone, PartialEq, Eq)]
pub enum Where {
    Place(Place),
    /// Picked from `from`, on its way to `to`.
    Gripper {
        from: Place,
        to: Place,
    },
}

impl std::fmt::Display for Where {
    fn fmt(&self, f: &mut std::fmt::Formatter<'_>) -> std::fmt::Result {
        match self {
            Where::Place(p) => write!(f, "{p}"),
            Where::Gripper { from, to } => write!(f, "in the gripper (from {from}, to {to})"),
        }
    }
}

impl Serialize for Where {
    fn serialize<S: serde::Serializer>(&self, s: S) -> Result<S::Ok, S::Error> {
        s.collect_str(self)
    }
}

/// Where a load or unload is, line by line.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub enum Transfer {
    Idle,
    /// The step has started; the gripper has not closed on the tube yet.
    Approaching,
    /// The gripper closed on the tube.
    Holding,
    /// The gripper opened over the destination.
    Released,
}

#[derive(Debug, Clone)]
pub struct Ledger {
    entries: Vec<Entry>,
    /// The tube of the load or unload under way, its source and destination.
    moving: Option<(usize, Place, Place)>,
    transfer: Transfer,
    /// The tube's last place before its last move, for the doubt message.
    last_from: Vec<Option<Place>>,
}

impl Ledger {
    /// Every tube at its start, as the plan declares them.
    pub fn new(plan: &Plan) -> Self {
        let entries: Vec<Entry> = plan
            .tubes
            .iter()
            .map(|t| Entry {
                tube: t.name.clone(),
                at: Where::Place(t.start.clone().map_or(Place::OffBench, Place::Slot)),
                doubt: None,
            })
            .collect();
        let n = entries.len();
        Ledger {
            entries,
            moving: None,
            transfer: Transfer::Idle,
            last_from: vec![None; n],
        }
    }

    pub fn entries(&self) -> &[Entry] {
        &self.entries
    }

    pub fn get(&self, tube: &str) -> Option<&Entry> {
        self.entries.iter().find(|e| e.tube == tube)
    }

    fn index(&self, tube: &str) -> Option<usize> {
        self.entries.iter().position(|e| e.tube == tube)
    }

    /// The load or unload under way: its tube and how far it has got.
    pub fn transfer(&self) -> Option<(&str, Transfer)> {
        self.moving
            .as_ref()
            .map(|(i, _, _)| (self.entries[*i].tube.as_str(), self.transfer))
    }

    /// Is any tube in doubt?
    pub fn in_doubt(&self) -> bool {
        self.entries.iter().any(|e| e.doubt.is_some())
    }

    /// The source and destination of the load or unload under way, with its tube.
    pub fn transfer_ends(&self) -> Option<(&str, &Place, &Place)> {
        self.moving
            .as_ref()
            .map(|(i, from, to)| (self.entries[*i].tube.as_str(), from, to))
    }

    /// The operator looked at the bench and says where the tube of the transfer under way
    /// is: back at its source (the step is carried out again from its start) or at its
    /// destination (the step carries on after its release). Nowhere else: labrun does not
    /// plan a way on from a place the protocol never put the tube.
    pub fn settle(&mut self, tube: &str, at: &Place) -> Result<(), String> {
        let Some((i, from, to)) = self.moving.clone() else {
            return Err(format!(
                "no tube was on its way anywhere when the run ended: the journal knows where `{tube}` is"
            ));
        };
        if self.entries[i].tube != tube {
            return Err(format!(
                "`{tube}` was not being moved when the run ended; `{}` was",
                self.entries[i].tube
            ));
        }
        if *at == from {
            self.entries[i].at = Where::Place(from);
            self.transfer = Transfer::Approaching;
        } else if *at == to {
            self.entries[i].at = Where::Place(to);
            self.last_from[i] = Some(from);
            self.transfer = Transfer::Released;
        } else {
            return Err(format!(
                "`{tube}` can be settled at {from}, where it came from, or at {to}, where it was going, not at {at}: put it in one of them"
            ));
        }
        self.entries[i].doubt = None;
        Ok(())
    }

    /// A step starts: a load or unload becomes the transfer under way.
    pub fn step_started(&mut self, action: &StepAction) {
        let (tube, from, to) = match action {
            StepAction::Load { tube, from, bucket } => {
                (tube, Place::Slot(from.clone()), Place::Bucket(bucket.0))
            }
            StepAction::Unload { tube, bucket, to } => {
                (tube, Place::Bucket(bucket.0), Place::Slot(to.clone()))
            }
            _ => return,
        };
        if let Some(i) = self.index(tube) {
            self.moving = Some((i, from, to));
            self.transfer = Transfer::Approaching;
        }
    }

    /// The gripper closed (`open == false`) or opened, as acknowledged by the board.
    pub fn gripper(&mut self, open: bool) {
        let Some((i, from, to)) = self.moving.clone() else {
            return;
        };
        match (self.transfer, open) {
            (Transfer::Approaching, false) => {
                self.transfer = Transfer::Holding;
                self.entries[i].at = Where::Gripper { from, to };
            }
            (Transfer::Holding, true) => {
                self.transfer = Transfer::Released;
                self.last_from[i] = Some(from);
                self.entries[i].at = Where::Place(to);
            }
            _ => {}
        }
    }

    /// A step stopped before its end: a transfer that had not released its tube leaves the
    /// tube in doubt where the ledger last had it (the source, or the gripper).
    pub fn step_aborted(&mut self) {
        if let Some((i, _, to)) = self.moving.take() {
            if self.transfer == Transfer::Holding {
                self.entries[i].doubt = Some(format!(
                    "the run stopped while the gripper held it on the way to {to}"
                ));
            } else if self.transfer == Transfer::Approaching {
                self.entries[i].doubt = Some(format!(
                    "the run stopped before the gripper took it to {to}; it should still be here"
                ));
            }
        }
        self.transfer = Transfer::Idle;
    }

    /// A step finished: operator steps take effect; a transfer must have released its tube.
    pub fn step_finished(&mut self, action: &StepAction) {
        if let StepAction::Place { tube, at } = action {
            let placed = Where::Place(Place::Slot(at.clone()));
            if let Some(i) = self.index(tube).filter(|&i| self.entries[i].at != placed) {
                self.last_from[i] = match &self.entries[i].at {
                    Where::Place(p) => Some(p.clone()),
                    Where::Gripper { .. } => None,
                };
                self.entries[i].at = placed;
                self.entries[i].doubt = None;
            }
        }
        if let Some((i, _, to)) = self.moving.take() {
            if self.transfer != Transfer::Released {
                // A step that ended without its release: the plan's own G-code always has
                // one, so this only happens when a step is cut short.
                self.entries[i].doubt = Some(format!(
                    "the step that moves it to {to} did not finish its release"
                ));
            }
        }
        self.transfer = Transfer::Idle;
    }

    /// What the ledger says each bucket holds (by tube name), for `buckets` buckets.
    pub fn buckets(&self, buckets: usize) -> Vec<Option<String>> {
        let mut out = vec![None; buckets];
        for e in &self.entries {
            if let Where::Place(Place::Bucket(b)) = e.at {
                if let Some(slot) = out.get_mut(b) {
                    *slot = Some(e.tube.clone());
                }
            }
        }
        out
    }

    /// The camera confirmed every bucket: nothing on the rotor is in doubt any more.
    pub fn confirmed(&mut self) {
        for e in &mut self.entries {
            if matches!(e.at, Where::Place(Place::Bucket(_))) {
                e.doubt = None;
            }
        }
    }

    /// The camera disagreed. `seen[i]` is what bucket `i` looked like (`Some(true)` occupied,
    /// `Some(false)` empty, `None` not read at all); every tube the frame puts in question
    /// gets a doubt naming what was seen and where else it may be.
    pub fn disputed(&mut self, seen: &[Option<bool>], why: &str) {
        let expect = self.buckets(seen.len());
        for (b, (want, saw)) in expect.iter().zip(seen).enumerate() {
            match (want, saw) {
                (Some(_), Some(true)) | (None, Some(false)) | (None, None) => {}
                (Some(tube), Some(false)) => {
                    let i = self.index(tube);
                    let elsewhere = i
                        .and_then(|i| self.last_from[i].clone())
                        .map_or(String::new(), |p| format!("; it may still be at {p}"));
                    self.doubt(
                        tube,
                        format!("the camera sees bucket {} empty{elsewhere}", b + 1),
                    );
                }
                (None, Some(true)) => {
                    // Which tube left this bucket last? It may never have left.
                    let left = (0..self.entries.len())
                        .filter(|&i| self.last_from[i] == Some(Place::Bucket(b)))
                        .map(|i| self.entries[i].tube.clone())
                        .collect::<Vec<_>>();
                    for tube in left {
                        self.doubt(
                            &tube,
                            format!(
                                "the camera sees a tube still in bucket {}, the bucket it was taken from",
                                b + 1
                            ),
                        );
                    }
                }
                (Some(tube), None) => {
                    self.doubt(tube, format!("unconfirmed: {why}"));
                }
            }
        }
    }

    fn doubt(&mut self, tube: &str, why: String) {
        if let Some(i) = self.index(tube) {
            self.entries[i].doubt = Some(why);
        }
    }
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::driver::compile_bytes;
    use crate::plan::{BucketNo, SlotRef};
    use crate::syntax::Format;

    fn slot(s: &str) -> SlotRef {
        let b = s.as_bytes();
        SlotRef {
            rack: "rack".into(),
            row: u32::from(b[5] - b'A'),
            col: u32::from(b[6] - b'1'),
        }
    }

    fn plan() -> Plan {
        let src = "protocol \"t\" {\n tube a 500 uL at rack.A1 color red\n tube b 500 uL at rack.A2 color blue\n step \"s\" {\n  load a into bucket 1\n  load b into bucket 2\n  spin 10000 rpm for 1 min\n  unload a\n  unload b\n }\n}\n";
        compile_bytes(
            "t.proto",
            src.as_bytes(),
            Format::Proto,
            std::path::Path::new("."),
            None,
        )
        .unwrap_or_else(|d| panic!("{}", d.render(crate::diag::Style::Plain { width: 80 })))
        .plan
    }

    fn load(tube: &str, slot: &str, b: usize) -> StepAction {
        StepAction::Load {
            tube: tube.into(),
            from: self::slot(slot),
            bucket: BucketNo(b),
        }
    }

    #[test]
    fn a_tube_is_in_the_gripper_between_the_grip_and_the_release() {
        let mut l = Ledger::new(&plan());
        assert_eq!(l.get("a").unwrap().at.to_string(), "rack.A1");
        let a = load("a", "rack.A1", 0);
        l.step_started(&a);
        l.gripper(true); // open before the approach: the tube is still in the rack
        assert_eq!(l.get("a").unwrap().at.to_string(), "rack.A1");
        l.gripper(false);
        assert_eq!(
            l.get("a").unwrap().at.to_string(),
            "in the gripper (from rack.A1, to bucket 1)"
        );
        l.gripper(true);
        l.step_finished(&a);
        assert_eq!(l.get("a").unwrap().at, Where::Place(Place::Bucket(0)));
        assert_eq!(l.buckets(2), [Some("a".to_string()), None]);
        assert!(!l.in_doubt());
    }

    #[test]
    fn a_step_cut_short_leaves_its_tube_in_doubt_where_it_was() {
        let mut l = Ledger::new(&plan());
        let a = load("a", "rack.A1", 0);
        l.step_started(&a);
        l.gripper(false);
        l.step_aborted();
        let e = l.get("a").unwrap();
        assert!(matches!(e.at, Where::Gripper { .. }));
        assert!(e.doubt.as_deref().unwrap().contains("bucket 1"));
    }

    #[test]
    fn a_disagreeing_frame_names_the_tube_and_where_else_it_may_be() {
        let mut l = Ledger::new(&plan());
        for (t, s, b) in [("a", "rack.A1", 0), ("b", "rack.A2", 1)] {
            let step = load(t, s, b);
            l.step_started(&step);
            l.gripper(false);
            l.gripper(true);
            l.step_finished(&step);
        }
        // Bucket 1 looks empty: `a` was never gripped.
        l.disputed(&[Some(false), Some(true)], "frame disagrees");
        let a = l.get("a").unwrap();
        assert!(
            a.doubt
                .as_deref()
                .unwrap()
                .contains("may still be at rack.A1"),
            "{a:?}"
        );
        assert!(l.get("b").unwrap().doubt.is_none());
        l.confirmed();
        assert!(!l.in_doubt());
    }

    #[test]
    fn a_tube_seen_in_the_bucket_it_left_is_in_doubt() {
        let mut l = Ledger::new(&plan());
        let a = load("a", "rack.A1", 0);
        l.step_started(&a);
        l.gripper(false);
        l.gripper(true);
        l.step_finished(&a);
        let un = StepAction::Unload {
            tube: "a".into(),
            bucket: BucketNo(0),
            to: self::slot("rack.A1"),
        };
        l.step_started(&un);
        l.gripper(false);
        l.gripper(true);
        l.step_finished(&un);
        l.disputed(&[Some(true), Some(false)], "frame disagrees");
        let e = l.get("a").unwrap();
        assert_eq!(e.at.to_string(), "rack.A1");
        assert!(e.doubt.as_deref().unwrap().contains("still in bucket 1"));
    }
}
