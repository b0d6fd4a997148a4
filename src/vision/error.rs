//! The vision stage's errors. Images have no source text, so these carry a code and help
//! but no span.

use miette::Diagnostic;
use thiserror::Error;

#[derive(Debug, Error, Diagnostic)]
pub enum VisionError {
    #[error("cannot read the image {path}: {why}")]
    #[diagnostic(
        code(labrun::vision::unreadable),
        help("give a PNG or JPEG file from the bench camera")
    )]
    Unreadable { path: String, why: String },

    #[error(
        "the image is {width}x{height}; the camera of machine `{machine}` gives {want_w}x{want_h}"
    )]
    #[diagnostic(
        code(labrun::vision::wrong_size),
        help(
            "capture at the camera's resolution, or give the machine file that matches this camera"
        )
    )]
    WrongSize {
        width: i32,
        height: i32,
        want_w: u32,
        want_h: u32,
        machine: String,
    },

    #[error("the image has {channels} channel(s); the bench camera gives colour (3 channels)")]
    #[diagnostic(
        code(labrun::vision::not_color),
        help("occupancy and tube colours need a colour image")
    )]
    NotColor { channels: i32 },

    #[error("OpenCV failed while {during}: {message}")]
    #[diagnostic(
        code(labrun::vision::opencv),
        help("this is a bug in labrun or a broken OpenCV install; please report it")
    )]
    OpenCv {
        during: &'static str,
        message: String,
    },

    #[error(
        "only {usable} usable chessboard view(s); calibration needs at least {needed}{rejected}"
    )]
    #[diagnostic(
        code(labrun::vision::too_few_views),
        help("give 10 to 20 sharp views of the whole board at different tilts and positions, all at one resolution")
    )]
    TooFewViews {
        usable: usize,
        needed: usize,
        rejected: String,
    },

    #[error("bad chessboard: {why}")]
    #[diagnostic(
        code(labrun::vision::bad_pattern),
        help("give the board's inner corners (a board of 10x7 squares has 9x6) and its square size in mm")
    )]
    BadPattern { why: String },

    #[error("cannot write `{field}` into the machine file: {why}")]
    #[diagnostic(
        code(labrun::vision::machine_edit),
        help("write the section in block style, one `key: value` a line, with numbers as plain scalars")
    )]
    MachineEdit { field: String, why: String },

    #[error("cannot fit the rotor circle: {why}")]
    #[diagnostic(
        code(labrun::vision::rotor_fit),
        help("jog to at least 3 (better 6 or more) points spread around the bucket circle")
    )]
    RotorFit { why: String },

    #[error("cannot learn this bench's look: {why}{}", frame_list(frames))]
    #[diagnostic(
        code(labrun::vision::learn),
        help("give sharp frames taken at the capture pose, with the whole rotor in view, at least one of them of the empty rotor (`--empty FRAME`)")
    )]
    Learn {
        why: String,
        frames: Vec<(String, String)>,
    },

    #[error("the labels contradict each other or their frame: {why}")]
    #[diagnostic(
        code(labrun::vision::labels),
        help("`--teach COLOUR=FRAME:BUCKET` names a bucket by its number in `labrun detect FRAME` or by a pixel `U,V` inside its hole; `--empty FRAME` says every bucket of FRAME is empty")
    )]
    Labels { why: String },

    #[error("cannot write {path}: {why}")]
    #[diagnostic(
        code(labrun::vision::write),
        help("check that the folder exists and is writable")
    )]
    Write { path: String, why: String },
}

/// The frames set aside and why, one a line.
fn frame_list(frames: &[(String, String)]) -> String {
    frames
        .iter()
        .map(|(f, why)| format!("\n  {f}: {why}"))
        .collect()
}

/// Adds what was being done to an OpenCV error.
pub trait Context<T> {
    fn during(self, what: &'static str) -> Result<T, VisionError>;
}

impl<T> Context<T> for opencv::Result<T> {
    fn during(self, what: &'static str) -> Result<T, VisionError> {
        self.map_err(|e| VisionError::OpenCv {
            during: what,
            message: e.message,
        })
    }
}
