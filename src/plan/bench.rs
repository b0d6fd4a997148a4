//! The bench as the planner follows it through a protocol: where each tube is and what it
//! holds, what each bucket and slot holds, and the gantry's and the rotor's state. The
//! lowerer's name tables and reports live beside it in `lower.rs`.

use std::collections::HashMap;

use super::balance::Load;
use super::{AddedReason, Place, SlotRef};
use crate::machine::Machine;
use crate::span::Span;
use crate::units::Volume;

pub(super) struct TubeState {
    pub(super) name: String,
    pub(super) span: Span,
    pub(super) declared: Volume,
    pub(super) volume: Volume,
    /// False once a volume given for it was refused: its mass is unknown, so no balance
    /// check is made with it (that would only repeat the volume's error).
    pub(super) volume_known: bool,
    /// A load of it was refused, so where the protocol meant it to be is unknown: no balance
    /// check or unload error is made on its account (that would only repeat the load's).
    pub(super) doubt: bool,
    pub(super) color: Option<String>,
    /// Its `color` was refused: its look is unknown, so no look-alike error is made on its
    /// account (that would only repeat the colour's).
    pub(super) color_refused: bool,
    pub(super) start: Option<SlotRef>,
    pub(super) place: Place,
    /// The slot it last left, where a bare `unload` returns it.
    pub(super) home: Option<SlotRef>,
    pub(super) load_span: Option<Span>,
    pub(super) used: bool,
}

/// The bench's state at one point of the protocol.
pub(super) struct BenchState {
    pub(super) tubes: Vec<TubeState>,
    /// Each bucket's tube, an index into `tubes`.
    pub(super) buckets: Vec<Option<usize>>,
    /// Each taken slot's tube.
    pub(super) slots: HashMap<SlotRef, usize>,
    pub(super) homed: bool,
    pub(super) tool: bool,
    pub(super) parked: bool,
    /// Why the rotor's angle is unknown, if it is.
    pub(super) rotor: Option<AddedReason>,
    /// A tube went into or out of a bucket since the camera last looked at the rotor.
    pub(super) rotor_touched: bool,
}

impl BenchState {
    /// A bench before the protocol: nothing homed, no tool, the rotor never seen.
    pub(super) fn new(buckets: usize) -> Self {
        BenchState {
            tubes: Vec::new(),
            buckets: vec![None; buckets],
            slots: HashMap::new(),
            homed: false,
            tool: false,
            parked: false,
            rotor: Some(AddedReason::RotorNotSeen),
            rotor_touched: false,
        }
    }

    pub(super) fn mass(&self, m: &Machine, t: usize) -> f64 {
        m.tubes.empty_mass_g + self.tubes[t].volume.ml() * m.tubes.density_g_per_ml
    }

    pub(super) fn loads(&self, m: &Machine) -> Vec<Load> {
        self.buckets
            .iter()
            .enumerate()
            .filter_map(|(b, t)| {
                t.map(|t| Load {
                    bucket: b,
                    mass_g: self.mass(m, t),
                })
            })
            .collect()
    }

    pub(super) fn expectation(&self) -> Vec<Option<String>> {
        self.buckets
            .iter()
            .map(|t| t.map(|t| self.tubes[t].name.clone()))
            .collect()
    }

    pub(super) fn first_free_slot(&self, m: &Machine, rack: &str) -> Option<SlotRef> {
        let r = m.rack(rack)?;
        (0..r.rows)
            .flat_map(|row| {
                (0..r.columns).map(move |col| SlotRef {
                    rack: rack.to_owned(),
                    row,
                    col,
                })
            })
            .find(|s| !self.slots.contains_key(s))
    }

    pub(super) fn move_to_slot(&mut self, t: usize, slot: SlotRef) {
        if let Place::Slot(old) = &self.tubes[t].place {
            self.slots.remove(old);
        }
        self.slots.insert(slot.clone(), t);
        self.tubes[t].home = Some(slot.clone());
        self.tubes[t].place = Place::Slot(slot);
    }

    pub(super) fn occupant_list(&self) -> String {
        self.buckets
            .iter()
            .enumerate()
            .filter_map(|(b, t)| t.map(|t| format!("{} in {}", self.tubes[t].name, b + 1)))
            .collect::<Vec<_>>()
            .join(", ")
    }
}
