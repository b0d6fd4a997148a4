//! The host's vocabulary for RepRapFirmware: what labrun knows of the board's language and
//! replies, on its own side of the wire. Line framing and checksums ([`with_line_number`]),
//! reading a G-code line ([`gcode`]), what a reply says ([`read_reply`]), M114 and M409
//! answers ([`parse_m114`], [`parse_model_number`], [`parse_message_box`]), RRF's emergency-stop scan
//! ([`is_emergency_stop`]) and its buffer limits.
//!
//! The serial and HTTP transports, the executor and the motion guard use this module. The
//! simulated firmware and the served boards (`sim`, `server`) are the test oracle: they do
//! their side of the same things with their own code, and import nothing from here, so a
//! bug in this module fails a test instead of being shared by both ends.
//!
//! Pure text in, values out: no I/O, no state, and nothing here panics on any input.

mod frame;
pub mod gcode;
mod model;
mod reply;

pub use frame::{
    checksum, is_emergency_stop, with_line_number, INPUT_BUFFER, MAX_LINE, OFF_AT_GLOBAL,
};
pub use model::{m409_result, parse_m114, parse_message_box, parse_model_number, parse_output};
pub use reply::{read_reply, Answer};
