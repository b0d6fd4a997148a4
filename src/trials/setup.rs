//! Each trial's setup: drawn from its own RNG, and the protocol written for it.

use super::*;

/// Faults planted in every trial, for tests: a trial must put them down to the right cause.
#[derive(Debug, Clone, Default, PartialEq)]
pub struct Plant {
    /// The world's tolerances instead of [`Tolerances::default`].
    pub tolerances: Option<Tolerances>,
    /// The gantry's repeatability noise instead of [`Config::new`]'s.
    pub noise_sigma: Option<[f64; 4]>,
    /// The first grip of the trial fails ([`World::fail_next_grip`]).
    pub fail_next_grip: bool,
    /// A bucket-like recess on the bucket circle ([`World::set_spurious_bucket`]).
    pub spurious_bucket: bool,
}

/// One tube of a trial.
#[derive(Debug, Clone, PartialEq)]
pub struct TrialTube {
    pub name: String,
    /// A colour of [`COLORS`]; `None`: declared without one (drawn clear).
    pub color: Option<String>,
    /// The bucket (0-based) it is in when the trial starts; `None`: in its slot.
    pub bucket: Option<usize>,
    /// The rack slot it is declared at: where it starts when not in a bucket, else where the
    /// `set up by hand` step loads it from. `None` in a detect trial.
    pub slot: Option<SlotRef>,
}

/// What an insertion or removal does.
#[derive(Debug, Clone, PartialEq)]
pub enum Op {
    /// Load [`SAMPLE`] from its slot into this bucket (0-based).
    Insert { bucket: usize },
    /// Unload [`SAMPLE`] from its bucket to this slot.
    Remove { to: SlotRef },
}

/// Everything a trial was drawn with.
#[derive(Debug, Clone, PartialEq)]
pub struct Setup {
    pub kind: Kind,
    pub index: usize,
    /// The rotor's true angle, degrees.
    pub rotor_deg: f64,
    pub tubes: Vec<TrialTube>,
    pub op: Option<Op>,
    pub firmware_seed: u64,
    pub world_seed: u64,
    /// Seeds the simulated camera's conditions.
    pub camera_seed: u64,
}

impl Setup {
    /// Tubes in the rotor when the trial starts.
    pub fn tubes_present(&self) -> usize {
        self.tubes.iter().filter(|t| t.bucket.is_some()).count()
    }

    /// The protocol the executor runs for an insertion or removal.
    pub fn protocol(&self) -> String {
        let mut t = format!(
            "# Written by labrun trials.\nprotocol \"labrun trials: {} {}\" {{\n",
            self.kind, self.index
        );
        for tube in &self.tubes {
            let at = tube
                .slot
                .as_ref()
                .map(|s| format!(" at {s}"))
                .unwrap_or_default();
            let color = tube
                .color
                .as_ref()
                .map(|c| format!(" color {c}"))
                .unwrap_or_default();
            t.push_str(&format!("  tube {} 1 mL{at}{color}\n", tube.name));
        }
        let held: Vec<(&str, usize)> = self
            .tubes
            .iter()
            .filter_map(|t| t.bucket.map(|b| (t.name.as_str(), b)))
            .collect();
        if !held.is_empty() {
            t.push_str(&format!("  step \"{SET_UP_BY_HAND}\" {{\n"));
            for (name, b) in held {
                t.push_str(&format!("    load {name} into bucket {}\n", b + 1));
            }
            t.push_str("  }\n");
        }
        t.push_str(&format!("  step \"{}\" {{\n    detect\n", self.kind));
        match &self.op {
            Some(Op::Insert { bucket }) => {
                t.push_str(&format!("    load {SAMPLE} into bucket {}\n", bucket + 1));
            }
            Some(Op::Remove { to }) => t.push_str(&format!("    unload {SAMPLE} to {to}\n")),
            None => {}
        }
        t.push_str("  }\n}\n");
        t
    }
}

/// The RNG of trial `index` of `kind` for `seed`: independent of how many trials run.
pub fn trial_rng(seed: u64, kind: Kind, index: usize) -> StdRng {
    let stream: u64 = frame_rng(seed, kind.stream()).gen();
    frame_rng(stream, index)
}

/// Draws a tube colour. With `distinct`, a look (`None` looks clear) not in `taken` while
/// one is left.
pub(super) fn draw_color(
    rng: &mut StdRng,
    taken: &mut Vec<&'static str>,
    distinct: bool,
) -> Option<String> {
    let options: Vec<Option<&'static str>> =
        COLORS.iter().map(|c| Some(*c)).chain([None]).collect();
    let look = |o: &Option<&'static str>| o.unwrap_or("clear");
    let free: Vec<Option<&'static str>> = options
        .iter()
        .copied()
        .filter(|o| !distinct || !taken.contains(&look(o)))
        .collect();
    let pool = if free.is_empty() { &options } else { &free };
    let pick = pool[rng.gen_range(0..pool.len())];
    taken.push(look(&pick));
    pick.map(str::to_owned)
}

/// Draws trial `index` of `kind`: see the module documentation.
pub fn setup(m: &Machine, seed: u64, kind: Kind, index: usize) -> Result<Setup, TrialsError> {
    setup_with(m, seed, kind, index, false)
}

/// [`setup`], and with `identical` every tube red: the same trial, but only the rotor's
/// fiducial, where it has one, can tell the tubes apart.
pub fn setup_with(
    m: &Machine,
    seed: u64,
    kind: Kind,
    index: usize,
    identical: bool,
) -> Result<Setup, TrialsError> {
    let n = m.centrifuge.buckets as usize;
    let unfit = |why: String| TrialsError::Machine {
        machine: m.name.clone(),
        why,
    };
    if n == 0 {
        return Err(unfit("its rotor has no buckets".into()));
    }
    let mut rng = trial_rng(seed, kind, index);
    let mut buckets: Vec<usize> = (0..n).collect();
    buckets.shuffle(&mut rng);
    let mut slots: Vec<SlotRef> = m
        .racks
        .iter()
        .flat_map(|r| {
            (0..r.rows).flat_map(move |row| {
                (0..r.columns).map(move |col| SlotRef {
                    rack: r.name.clone(),
                    row,
                    col,
                })
            })
        })
        .collect();
    slots.shuffle(&mut rng);
    let present = match kind {
        Kind::Detect => rng.gen_range(0..=n),
        Kind::Insert => rng.gen_range(0..n),
        Kind::Remove => rng.gen_range(1..=n),
    };
    if kind != Kind::Detect && slots.len() < present + 1 {
        return Err(unfit(format!(
            "a trial with {present} tube(s) in the rotor needs {} rack slots, it has {}",
            present + 1,
            slots.len()
        )));
    }
    let target = match kind {
        Kind::Remove => rng.gen_range(0..present),
        _ => present,
    };
    let distinct = kind != Kind::Detect;
    let mut taken = Vec::new();
    let mut tubes: Vec<TrialTube> = (0..present)
        .map(|k| TrialTube {
            name: if kind == Kind::Remove && k == target {
                SAMPLE.to_owned()
            } else {
                format!("held{}", k + 1)
            },
            color: draw_color(&mut rng, &mut taken, distinct),
            bucket: Some(buckets[k]),
            slot: (kind != Kind::Detect).then(|| slots[k].clone()),
        })
        .collect();
    let op = match kind {
        Kind::Detect => None,
        Kind::Insert => {
            tubes.push(TrialTube {
                name: SAMPLE.to_owned(),
                color: draw_color(&mut rng, &mut taken, distinct),
                bucket: None,
                slot: Some(slots[present].clone()),
            });
            Some(Op::Insert {
                bucket: buckets[present],
            })
        }
        Kind::Remove => Some(Op::Remove {
            to: slots[present].clone(),
        }),
    };
    if identical {
        for t in &mut tubes {
            t.color = Some("red".to_owned());
        }
    }
    Ok(Setup {
        kind,
        index,
        rotor_deg: rng.gen_range(0.0..360.0),
        tubes,
        op,
        firmware_seed: rng.gen(),
        world_seed: rng.gen(),
        camera_seed: rng.gen(),
    })
}
