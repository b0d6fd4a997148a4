//! The planner's diagnostics.

use miette::Severity;

use crate::diag::{Code, StageError};

#[derive(Debug, Clone, Copy, PartialEq, Eq, Hash)]
pub enum PlanCode {
    // Errors.
    UnknownTube,
    UnknownName,
    UnknownLocation,
    UnknownColor,
    UnitKind,
    Duplicate,
    NotPlaced,
    LoadedTwice,
    RotorFull,
    BucketOccupied,
    NoSuchBucket,
    NoOpposite,
    NotInCentrifuge,
    SlotOccupied,
    Unbalanced,
    Speed,
    OutOfReach,
    Duration,
    Volume,
    NeedsPause,
    TooLarge,
    LookAlike,
    // Warnings.
    UnusedTube,
    UnusedName,
    EmptySpin,
    LeftInRotor,
    NeverRuns,
    EmptyStep,
    Message,
}

impl Code for PlanCode {
    fn name(self) -> &'static str {
        match self {
            PlanCode::UnknownTube => "labrun::plan::unknown_tube",
            PlanCode::UnknownName => "labrun::plan::unknown_name",
            PlanCode::UnknownLocation => "labrun::plan::unknown_location",
            PlanCode::UnknownColor => "labrun::plan::unknown_color",
            PlanCode::UnitKind => "labrun::plan::unit_kind",
            PlanCode::Duplicate => "labrun::plan::duplicate",
            PlanCode::NotPlaced => "labrun::plan::not_placed",
            PlanCode::LoadedTwice => "labrun::plan::loaded_twice",
            PlanCode::RotorFull => "labrun::plan::rotor_full",
            PlanCode::BucketOccupied => "labrun::plan::bucket_occupied",
            PlanCode::NoSuchBucket => "labrun::plan::no_such_bucket",
            PlanCode::NoOpposite => "labrun::plan::no_opposite",
            PlanCode::NotInCentrifuge => "labrun::plan::not_in_centrifuge",
            PlanCode::SlotOccupied => "labrun::plan::slot_occupied",
            PlanCode::Unbalanced => "labrun::plan::unbalanced",
            PlanCode::Speed => "labrun::plan::speed",
            PlanCode::OutOfReach => "labrun::plan::out_of_reach",
            PlanCode::Duration => "labrun::plan::duration",
            PlanCode::Volume => "labrun::plan::volume",
            PlanCode::NeedsPause => "labrun::plan::needs_pause",
            PlanCode::TooLarge => "labrun::plan::too_large",
            PlanCode::LookAlike => "labrun::plan::look_alike",
            PlanCode::UnusedTube => "labrun::plan::unused_tube",
            PlanCode::UnusedName => "labrun::plan::unused_name",
            PlanCode::EmptySpin => "labrun::plan::empty_spin",
            PlanCode::LeftInRotor => "labrun::plan::left_in_rotor",
            PlanCode::NeverRuns => "labrun::plan::never_runs",
            PlanCode::EmptyStep => "labrun::plan::empty_step",
            PlanCode::Message => "labrun::plan::message",
        }
    }

    fn severity(self) -> Severity {
        match self {
            PlanCode::UnusedTube
            | PlanCode::UnusedName
            | PlanCode::EmptySpin
            | PlanCode::LeftInRotor
            | PlanCode::NeverRuns
            | PlanCode::EmptyStep
            | PlanCode::Message => Severity::Warning,
            _ => Severity::Error,
        }
    }
}

pub type PlanError = StageError<PlanCode>;
