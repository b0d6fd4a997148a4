//! Reading and checking machine files.

use miette::Severity;

use super::{Machine, Range, Speed};
use crate::diag::{closest, Code, StageError};
use crate::span::Span;
use crate::yamlspan::{Seg, YamlIndex};

#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub enum MachineCode {
    /// The protocol names a machine that is neither built in nor a readable file.
    Unknown,
    /// The machine file is not well-formed YAML.
    Yaml,
    /// A field the schema does not have (often a typo).
    UnknownField,
    /// A required field is missing.
    MissingField,
    /// A field holds the wrong type of value.
    FieldType,
    /// Axis limits that are empty or reversed.
    Limits,
    /// A position the gantry cannot reach.
    Reach,
    /// A value out of its physical range (negative radius, zero buckets, …).
    Value,
    /// A pin name that is not an RRF pin name, or ports that collide.
    Port,
    /// The park position inside the keep-out volume over the rotor.
    KeepOut,
    /// Text (a name, a description) with control, invisible or direction-changing
    /// characters, or too long to show.
    Text,
}

impl Code for MachineCode {
    fn name(self) -> &'static str {
        match self {
            MachineCode::Unknown => "labrun::machine::unknown",
            MachineCode::Yaml => "labrun::machine::yaml",
            MachineCode::UnknownField => "labrun::machine::unknown_field",
            MachineCode::MissingField => "labrun::machine::missing_field",
            MachineCode::FieldType => "labrun::machine::field_type",
            MachineCode::Text => "labrun::machine::text",
            MachineCode::Limits => "labrun::machine::limits",
            MachineCode::Reach => "labrun::machine::reach",
            MachineCode::Value => "labrun::machine::value",
            MachineCode::Port => "labrun::machine::port",
            MachineCode::KeepOut => "labrun::machine::keep_out",
        }
    }

    fn severity(self) -> Severity {
        Severity::Error
    }
}

pub type MachineError = StageError<MachineCode>;

const BENCHTOP: &str = include_str!("../../examples/machines/benchtop.yaml");

/// The machines built into labrun, by name, with their YAML text.
const SIX_BUCKET: &str = include_str!("../../examples/machines/six_bucket.yaml");

/// The text of the built-in machine `name`: each is the file of that name in
/// `examples/machines/`, compiled in.
pub fn builtin(name: &str) -> Option<&'static str> {
    match name {
        "benchtop" => Some(BENCHTOP),
        "six_bucket" => Some(SIX_BUCKET),
        _ => None,
    }
}

pub fn builtin_names() -> &'static [&'static str] {
    &["benchtop", "six_bucket"]
}

/// Reads and checks a machine file. All problems are reported at once.
pub fn load_machine(text: &str) -> Result<Machine, Vec<MachineError>> {
    let machine: Machine = serde_yaml::from_str(text).map_err(|e| vec![serde_error(&e, text)])?;
    let errors = check(&machine, &YamlIndex::new(text));
    if errors.is_empty() {
        Ok(machine)
    } else {
        Err(errors)
    }
}

fn serde_error(e: &serde_yaml::Error, text: &str) -> MachineError {
    let full = e.to_string();
    let msg = full.split(" at line ").next().unwrap_or(&full).to_owned();
    let at = e.location().map(|l| l.index()).unwrap_or(0).min(text.len());
    // serde_yaml points at the start of the offending key or value; show that token.
    let rest = &text[at..];
    let len = rest.find([':', '\n']).unwrap_or(rest.len());
    let span = Span::new(at, at + len);
    let (code, label) = if msg.contains("unknown field") {
        (MachineCode::UnknownField, "not a field here")
    } else if msg.contains("missing field") {
        (MachineCode::MissingField, "in this section")
    } else if msg.contains("invalid type")
        || msg.contains("invalid value")
        || msg.contains("invalid length")
        || msg.contains("unknown variant")
    {
        (MachineCode::FieldType, "wrong type")
    } else {
        (MachineCode::Yaml, "here")
    };
    let mut err = MachineError::new(code, span, format!("machine file: {msg}")).label(label);
    if code == MachineCode::UnknownField {
        // "unknown field `safe_zz`, expected one of `axes`, `safe_z`, …"
        let names: Vec<&str> = msg.split('`').skip(1).step_by(2).collect();
        if let Some((bad, expected)) = names.split_first() {
            err = match closest(bad, expected.iter().copied()) {
                Some(c) => err.help(format!("did you mean `{c}`?")),
                None => err.help(format!("this section takes {}", expected.join(", "))),
            };
        }
    } else if code == MachineCode::Yaml {
        err = err.help("check the indentation and quoting on this line");
    }
    err
}

/// The longest name or description a machine file may hold, in characters.
const MAX_TEXT: usize = 200;

/// A length as a message shows it: at most 3 decimals.
fn round3(v: f64) -> f64 {
    (v * 1000.0).round() / 1000.0
}

/// RRF pin names: letters, digits, `.` and `_`, optionally prefixed by `!` (invert) or `^`
/// (pull-up). Anything else could smuggle G-code into the `M950 … C"pin"` header.
fn valid_pin(pin: &str) -> bool {
    let body = pin.trim_start_matches(['!', '^']);
    !body.is_empty()
        && body.len() <= 32
        && body
            .chars()
            .all(|c| c.is_ascii_alphanumeric() || c == '.' || c == '_')
}

/// A path of keys and list indices (`["racks", "0", "name"]`) as the index reads it.
fn segs<'p>(path: &[&'p str]) -> Vec<Seg<'p>> {
    path.iter()
        .map(|p| match p.parse::<usize>() {
            Ok(i) => Seg::Index(i),
            Err(_) => Seg::Key(p),
        })
        .collect()
}

/// Names and descriptions reach the terminal, the plan and G-code comments: none may hold a
/// control, invisible or direction-changing character, or run past [`MAX_TEXT`].
fn check_texts(m: &Machine, idx: &YamlIndex<'_>) -> Vec<MachineError> {
    use Seg::{Index, Key};
    let mut texts = vec![
        (vec![Key("name")], m.name.as_str()),
        (vec![Key("description")], m.description.as_str()),
        (
            vec![Key("centrifuge"), Key("model")],
            m.centrifuge.model.as_str(),
        ),
    ];
    for (i, r) in m.racks.iter().enumerate() {
        texts.push((vec![Key("racks"), Index(i), Key("name")], r.name.as_str()));
    }
    let mut errs = Vec::new();
    for (path, text) in texts {
        let name = path
            .iter()
            .map(|s| match s {
                Key(k) => (*k).to_owned(),
                Index(i) => i.to_string(),
            })
            .collect::<Vec<_>>()
            .join(".");
        let mut prev = None;
        let bad = text.chars().find(|&c| {
            let hidden = c.is_control()
                || crate::syntax::chars::is_bidi(c)
                || crate::syntax::chars::invisible(c, prev).is_some();
            prev = Some(c);
            hidden
        });
        let len = text.chars().count();
        if let Some(c) = bad {
            errs.push(
                MachineError::new(
                    MachineCode::Text,
                    idx.char_span(&path, c),
                    format!(
                        "{name} holds the character U+{:04X}, which cannot be shown safely",
                        c as u32
                    ),
                )
                .label(format!("U+{:04X}", c as u32))
                .help(
                    "write it with visible characters only: no control, invisible or \
                     direction-changing characters"
                        .to_owned(),
                ),
            );
        } else if len > MAX_TEXT {
            errs.push(
                MachineError::new(
                    MachineCode::Text,
                    idx.value_span(&path),
                    format!("{name} is {len} characters long; at most {MAX_TEXT}"),
                )
                .label("too long")
                .help("shorten it".to_owned()),
            );
        }
    }
    errs
}

fn check(m: &Machine, idx: &YamlIndex<'_>) -> Vec<MachineError> {
    let mut errs = check_texts(m, idx);
    let at = |path: &[&str]| idx.span(&segs(path));
    let mut err = |code, path: &[&str], msg: String, help: &str| {
        errs.push(
            MachineError::new(code, at(path), msg)
                .label("here")
                .help(help.to_owned()),
        );
    };
    let finite = |v: f64| v.is_finite();

    let axes = &m.gantry.axes;
    for (name, r) in [("x", axes.x), ("y", axes.y), ("z", axes.z), ("a", axes.a)] {
        if !(finite(r.min) && finite(r.max) && r.min < r.max) {
            err(
                MachineCode::Limits,
                &["gantry", "axes", name],
                format!(
                    "axis {} has limits {}..{}: min must be below max",
                    name.to_uppercase(),
                    r.min,
                    r.max
                ),
                "soft limits are `{min: LOW, max: HIGH}` in mm (A: degrees)",
            );
        }
    }
    let reach = |x: f64, y: f64| axes.x.contains(x) && axes.y.contains(y);
    let z_ok = |z: f64| axes.z.contains(z);
    let g = &m.gantry;
    if !z_ok(g.safe_z) {
        err(
            MachineCode::Reach,
            &["gantry", "safe_z"],
            format!(
                "safe_z {} mm is outside the Z limits {}..{}",
                g.safe_z, axes.z.min, axes.z.max
            ),
            "travel height must be reachable",
        );
    }
    if !reach(g.park[0], g.park[1]) {
        err(
            MachineCode::Reach,
            &["gantry", "park"],
            format!(
                "the park position ({}, {}) is outside the X/Y limits",
                g.park[0], g.park[1]
            ),
            "park must be reachable and clear of the rotor",
        );
    }
    for (name, v) in [("xy", g.feed.xy), ("z", g.feed.z), ("a", g.feed.a)] {
        if !(finite(v) && v > 0.0) {
            err(
                MachineCode::Value,
                &["gantry", "feed", name],
                format!("feed rate {name} is {v}; it must be positive"),
                "feed rates are mm/min",
            );
        }
    }
    for (name, v) in [("xy", g.accel.xy), ("z", g.accel.z), ("a", g.accel.a)] {
        if !(finite(v) && v > 0.0) {
            err(
                MachineCode::Value,
                &["gantry", "accel", name],
                format!("acceleration {name} is {v}; it must be positive"),
                "accelerations are mm/s²",
            );
        }
    }

    let t = &m.tool;
    if !reach(t.dock[0], t.dock[1]) || !z_ok(t.dock[2]) {
        err(
            MachineCode::Reach,
            &["tool", "dock"],
            "the tool dock is outside the gantry limits".into(),
            "the gripper must be reachable to attach it",
        );
    }
    if !axes.a.contains(t.a_vertical_deg) {
        err(
            MachineCode::Reach,
            &["tool", "a_vertical_deg"],
            "a_vertical_deg is outside the A limits".into(),
            "the A axis must reach the vertical pose",
        );
    }

    let c = &m.centrifuge;
    if c.buckets == 0 || c.buckets > 64 {
        err(
            MachineCode::Value,
            &["centrifuge", "buckets"],
            format!("a rotor with {} buckets", c.buckets),
            "a rotor has 1 to 64 buckets",
        );
    }
    for (name, v) in [
        ("bucket_radius", c.bucket_radius),
        ("swing_radius", c.swing_radius),
        ("hole_radius", c.hole_radius),
        ("bucket_capacity_ul", c.bucket_capacity_ul),
    ] {
        if !(finite(v) && v > 0.0) {
            err(
                MachineCode::Value,
                &["centrifuge", name],
                format!("{name} is {v}; it must be positive"),
                "radii are mm, capacities µL",
            );
        }
    }
    if c.swing_radius < c.bucket_radius {
        err(
            MachineCode::Value,
            &["centrifuge", "swing_radius"],
            format!(
                "the swing radius {} mm is smaller than the resting bucket radius {} mm",
                c.swing_radius, c.bucket_radius
            ),
            "swung-out buckets sit farther from the axis than resting ones",
        );
    }
    let r = c.bucket_radius.max(0.0) + c.hole_radius.max(0.0);
    let corners = [
        (c.center[0] - r, c.center[1] - r),
        (c.center[0] + r, c.center[1] + r),
    ];
    if !corners.iter().all(|&(x, y)| reach(x, y)) {
        err(MachineCode::Reach, &["centrifuge", "center"], "the gantry cannot reach every bucket position around the rotor".into(), "the bucket circle (center ± bucket_radius) must lie inside the X/Y limits, since the rotor stops at any angle");
    }
    for (name, z) in [
        ("place_z", c.place_z),
        ("pick_z", c.pick_z),
        ("top_z", c.top_z),
    ] {
        if !z_ok(z) || z >= g.safe_z {
            err(
                MachineCode::Reach,
                &["centrifuge", name],
                format!(
                    "{name} {z} mm must be within the Z limits and below safe_z ({} mm)",
                    g.safe_z
                ),
                "the gripper descends from safe Z to reach a bucket",
            );
        }
    }
    match c.speed {
        Speed::FixedRpm(rpm) if !(finite(rpm) && rpm > 0.0) => {
            err(
                MachineCode::Value,
                &["centrifuge", "speed"],
                format!("a fixed speed of {rpm} rpm"),
                "speeds are positive rpm",
            );
        }
        Speed::VariableRpm { min, max }
            if !(finite(min) && finite(max) && min > 0.0 && min < max) =>
        {
            err(
                MachineCode::Value,
                &["centrifuge", "speed"],
                format!("a speed range of {min}..{max} rpm"),
                "write `variable_rpm: {min: LOW, max: HIGH}` with 0 < LOW < HIGH",
            );
        }
        _ => {}
    }
    for (name, v) in [
        ("spin_up_s", c.spin_up_s),
        ("spin_down_s", c.spin_down_s),
        ("balance_tolerance_g", c.balance_tolerance_g),
    ] {
        if !(finite(v) && v >= 0.0) {
            err(
                MachineCode::Value,
                &["centrifuge", name],
                format!("{name} is {v}; it must not be negative"),
                "times are seconds, masses grams",
            );
        }
    }
    if !(finite(c.spin_slice_s) && (0.1..=60.0).contains(&c.spin_slice_s)) {
        err(
            MachineCode::Value,
            &["centrifuge", "spin_slice_s"],
            format!(
                "spin_slice_s is {}; it must be from 0.1 to 60 s",
                c.spin_slice_s
            ),
            "it is the longest dwell while the centrifuge is on, and bounds how long a stop waits",
        );
    }
    let swept = c.swing_radius + c.hole_radius;
    let keep_out_ok = match c.keep_out_radius {
        Some(r) if !(finite(r) && r > 0.0) => {
            err(
                MachineCode::Value,
                &["centrifuge", "keep_out_radius"],
                format!("keep_out_radius is {r}; it must be a positive number of mm"),
                "the radius of the cylinder over the rotor axis that no move may enter while the rotor turns",
            );
            false
        }
        Some(r) if finite(swept) && r < swept => {
            err(
                MachineCode::Value,
                &["centrifuge", "keep_out_radius"],
                format!(
                    "keep_out_radius {r} mm is smaller than the swung-out tubes' reach, {} mm (swing_radius + hole_radius)",
                    round3(swept)
                ),
                &format!(
                    "the keep-out must hold everything the rotor sweeps; leave the field out for the default, {} mm",
                    round3(swept + super::KEEP_OUT_MARGIN_MM)
                ),
            );
            false
        }
        _ => finite(m.keep_out_radius()),
    };
    let parked_inside = (keep_out_ok && reach(g.park[0], g.park[1]))
        .then(|| m.in_keep_out(g.park[0], g.park[1]))
        .flatten();
    if let Some((part, d)) = parked_inside {
        let at = format!("({}, {})", g.park[0], g.park[1]);
        let whose = if part == "tool point" {
            format!("the park position {at} is")
        } else {
            format!("at the park position {at} the {part} is")
        };
        err(
            MachineCode::KeepOut,
            &["gantry", "park"],
            format!(
                "{whose} {} mm from the rotor axis, inside the keep-out radius of {} mm",
                round3(d),
                round3(m.keep_out_radius())
            ),
            &format!(
                "the gantry waits at park while the rotor spins, and no move may enter the keep-out then; put park where the tool point and the camera (camera.offset {}, {} from it) are at least {} mm from centrifuge.center ({}, {})",
                m.camera.offset[0],
                m.camera.offset[1],
                round3(m.keep_out_radius()),
                c.center[0],
                c.center[1]
            ),
        );
    }
    if matches!(c.speed, Speed::VariableRpm { .. }) && m.ports.centrifuge_power.pwm_hz.is_none() {
        err(
            MachineCode::Port,
            &["ports", "centrifuge_power"],
            "a variable-speed centrifuge needs a PWM port".into(),
            "add `pwm_hz: 500` (or your drive's frequency) to centrifuge_power",
        );
    }

    if m.racks.is_empty() {
        err(
            MachineCode::Value,
            &["racks"],
            "the machine has no rack".into(),
            "tubes start in and return to a rack; describe at least one",
        );
    }
    let mut names: Vec<&str> = Vec::new();
    for (i, rack) in m.racks.iter().enumerate() {
        let i_s = i.to_string();
        if names.contains(&rack.name.as_str()) {
            err(
                MachineCode::Value,
                &["racks", &i_s, "name"],
                format!("two racks are named `{}`", rack.name),
                "rack names must be unique",
            );
        }
        names.push(&rack.name);
        if !rack
            .name
            .chars()
            .all(|c| c.is_ascii_alphanumeric() || c == '_')
            || rack.name.is_empty()
        {
            err(
                MachineCode::Value,
                &["racks", &i_s, "name"],
                format!("`{}` is not a name a protocol can write", rack.name),
                "use letters, digits and `_`",
            );
        }
        if rack.rows == 0 || rack.rows > 26 || rack.columns == 0 || rack.columns > 99 {
            err(
                MachineCode::Value,
                &["racks", &i_s, "rows"],
                format!("a rack of {} rows and {} columns", rack.rows, rack.columns),
                "racks have 1 to 26 rows (A–Z) and 1 to 99 columns",
            );
            continue;
        }
        // Slots beyond the gantry's reach are allowed: the planner refuses the ones a
        // protocol uses.
        for (name, z) in [("pick_z", rack.pick_z), ("place_z", rack.place_z)] {
            if !z_ok(z) || z >= g.safe_z {
                err(
                    MachineCode::Reach,
                    &["racks", &i_s, name],
                    format!("{name} {z} mm must be within the Z limits and below safe_z"),
                    "the gripper descends from safe Z into the rack",
                );
            }
        }
    }

    let cam = &m.camera;
    if !(cam.fx > 0.0
        && cam.fy > 0.0
        && cam.resolution[0] > 0
        && cam.resolution[1] > 0
        && finite(cam.fx)
        && finite(cam.fy))
    {
        err(
            MachineCode::Value,
            &["camera", "fx"],
            "camera intrinsics must be positive".into(),
            "fx, fy in pixels; resolution in pixels",
        );
    }
    if !(Range {
        min: 0.0,
        max: cam.resolution[0] as f64,
    }
    .contains(cam.cx)
        && Range {
            min: 0.0,
            max: cam.resolution[1] as f64,
        }
        .contains(cam.cy))
    {
        err(
            MachineCode::Value,
            &["camera", "cx"],
            "the principal point lies outside the image".into(),
            "cx, cy are pixels inside the resolution",
        );
    }
    let pose = m.capture_pose();
    if !reach(pose[0], pose[1]) || !z_ok(pose[2]) {
        err(
            MachineCode::Reach,
            &["camera", "capture_height"],
            format!(
                "the capture pose ({:.1}, {:.1}, {:.1}) is outside the gantry limits",
                pose[0], pose[1], pose[2]
            ),
            "the camera must look down on the rotor axis from capture_height above the buckets",
        );
    }

    if !(finite(m.tubes.empty_mass_g)
        && m.tubes.empty_mass_g >= 0.0
        && finite(m.tubes.density_g_per_ml)
        && m.tubes.density_g_per_ml > 0.0)
    {
        err(
            MachineCode::Value,
            &["tubes"],
            "tube mass must not be negative and density must be positive".into(),
            "grams and g/mL",
        );
    }

    if let Some(f) = m.centrifuge.fiducial {
        let sane = finite(f.radius) && finite(f.angle_deg) && finite(f.size) && f.size >= 0.5;
        if !sane || !m.mark_on_face(&f) {
            err(
                MachineCode::Value,
                &["centrifuge", "fiducial"],
                "the fiducial must be a mark at least 0.5 mm across on the rotor's face".into(),
                "radius (mm from the axis), angle_deg (from bucket 1), size (the mark's radius, mm), look (dark or light)",
            );
        } else if !m.mark_clear_of_buckets(&f) {
            err(
                MachineCode::Value,
                &["centrifuge", "fiducial"],
                "the fiducial lies on a bucket: vision would take it for part of the hole".into(),
                "put it between two buckets, or nearer the axis",
            );
        }
    }

    let rise = m.tubes.cap_rise_mm;
    if !(finite(rise) && rise >= 0.0 && rise < 0.5 * m.camera.capture_height) {
        err(
            MachineCode::Value,
            &["tubes", "cap_rise_mm"],
            format!("a cap rise of {rise} mm is not a seated tube's"),
            "the height of a seated tube's cap top above the bucket opening, at least 0 and \
             below half the camera's capture_height",
        );
    }

    if let Some(b) = &m.vision.bench {
        let [w, h] = m.camera.resolution;
        let (w, h) = (w as f64, h as f64);
        if !(finite(b.hole_radius_px) && b.hole_radius_px > 1.0 && b.hole_radius_px < w.min(h)) {
            err(
                MachineCode::Value,
                &["vision", "bench", "hole_radius_px"],
                format!(
                    "hole_radius_px is {}; it must be a radius inside the frame",
                    b.hole_radius_px
                ),
                "run `labrun calibrate vision` again rather than edit what it learned",
            );
        }
        let [u, v] = b.rotor_center_px;
        if !(finite(u) && finite(v) && (0.0..w).contains(&u) && (0.0..h).contains(&v)) {
            err(
                MachineCode::Value,
                &["vision", "bench", "rotor_center_px"],
                format!("rotor_center_px ({u}, {v}) is not inside the {w}x{h} frame"),
                "run `labrun calibrate vision` again rather than edit what it learned",
            );
        }
        for (name, c) in &b.colors {
            if !crate::plan::COLORS.contains(&name.as_str()) {
                err(
                    MachineCode::Value,
                    &["vision", "bench", "colors", name],
                    format!("`{}` is not a cap colour labrun names", name.escape_debug()),
                    "taught colours are red, orange, yellow, green, blue, purple, pink or clear",
                );
            }
            if !(finite(c.hue)
                && (0.0..360.0).contains(&c.hue)
                && finite(c.chroma)
                && c.chroma >= 0.0)
            {
                err(
                    MachineCode::Value,
                    &["vision", "bench", "colors", name],
                    format!(
                        "colour `{}` has hue {} and chroma {}",
                        name.escape_debug(),
                        c.hue,
                        c.chroma
                    ),
                    "a hue is 0 to 360 degrees and a chroma is 0 or more",
                );
            }
        }
    }

    let p = &m.ports;
    for (name, pin) in [
        ("centrifuge_power", &p.centrifuge_power.pin),
        ("tool_magnet", &p.tool_magnet.pin),
        ("gripper_servo", &p.gripper_servo.pin),
    ] {
        if !valid_pin(pin) {
            err(MachineCode::Port, &["ports", name, "pin"], format!("`{}` is not an RRF pin name", pin.escape_debug()), "pin names are letters, digits, `.` and `_`, optionally after `!` or `^` (e.g. `out1`, `!io2.out`)");
        }
    }
    if p.centrifuge_power.port == p.tool_magnet.port {
        err(
            MachineCode::Port,
            &["ports", "tool_magnet", "port"],
            format!(
                "the tool magnet and the centrifuge share port {}",
                p.tool_magnet.port
            ),
            "each output needs its own M950 port number",
        );
    }
    errs
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::machine::MarkLook;

    #[test]
    fn builtin_benchtop_loads_clean() {
        let m = load_machine(BENCHTOP).expect("benchtop is valid");
        assert_eq!(m.name, "benchtop");
        assert_eq!(m.centrifuge.buckets, 2);
    }

    #[test]
    fn every_builtin_machine_loads_clean_under_its_own_name() {
        for name in builtin_names() {
            let text = builtin(name).expect("each name has its text");
            let m = load_machine(text).unwrap_or_else(|e| panic!("{name}: {e:?}"));
            assert_eq!(m.name, *name);
        }
        assert_eq!(load_machine(SIX_BUCKET).unwrap().centrifuge.buckets, 6);
        assert!(builtin("six-bucket").is_none());
    }

    #[test]
    fn pins_are_checked() {
        assert!(valid_pin("out1"));
        assert!(valid_pin("!io2.out"));
        assert!(valid_pin("exp.heater3"));
        assert!(!valid_pin("out1\" G91"));
        assert!(!valid_pin(""));
        assert!(!valid_pin("a;b"));
    }

    #[test]
    fn a_typo_points_at_its_line_with_a_suggestion() {
        let text = BENCHTOP.replace("  safe_z:", "  safe_zz:");
        let errs = load_machine(&text).unwrap_err();
        assert_eq!(errs.len(), 1);
        let e = &errs[0];
        assert_eq!(e.code, MachineCode::UnknownField);
        assert_eq!(&text[e.span.start..e.span.end], "safe_zz");
        assert_eq!(e.help.as_deref(), Some("did you mean `safe_z`?"));
    }

    #[test]
    fn a_cap_rise_no_seated_tube_has_is_refused_at_its_key() {
        for bad in ["-1", "125", ".nan"] {
            let text = BENCHTOP.replace("  cap_rise_mm: 4\n", &format!("  cap_rise_mm: {bad}\n"));
            let errs = load_machine(&text).unwrap_err();
            assert_eq!(errs.len(), 1, "{bad}: {errs:?}");
            assert_eq!(errs[0].code, MachineCode::Value);
            assert_eq!(&text[errs[0].span.start..errs[0].span.end], "cap_rise_mm");
        }
        // Left out, it is a closed flip cap's.
        let m = load_machine(&BENCHTOP.replace("  cap_rise_mm: 4\n", "")).unwrap();
        assert_eq!(m.tubes.cap_rise_mm, 4.0);
    }

    #[test]
    fn a_fiducial_must_be_on_the_rotors_face_and_clear_of_the_buckets() {
        let with = |mark: &str| {
            BENCHTOP.replace(
                "  keep_out_radius: 85.5\n",
                &format!("  keep_out_radius: 85.5\n  fiducial: {mark}\n"),
            )
        };
        let good = load_machine(&with("{radius: 22, angle_deg: 0, size: 2.5, look: light}"));
        let f = good.unwrap().centrifuge.fiducial.unwrap();
        assert_eq!((f.radius, f.look), (22.0, MarkLook::Light));
        for bad in [
            "{radius: 36, angle_deg: 0, size: 2.5, look: dark}", // on bucket 1's collar
            "{radius: 60, angle_deg: 90, size: 2.5, look: dark}", // off the rotor
            "{radius: 22, angle_deg: 90, size: 0.1, look: dark}", // too small to see
            "{radius: 22, angle_deg: .nan, size: 2, look: dark}",
        ] {
            let errs = load_machine(&with(bad)).unwrap_err();
            assert_eq!(errs.len(), 1, "{bad}: {errs:?}");
            assert_eq!(errs[0].code, MachineCode::Value, "{bad}");
        }
        let errs = load_machine(&with("{radius: 22, angle_deg: 0, size: 2, look: shiny}"));
        assert!(errs.is_err());
    }

    #[test]
    fn a_hidden_character_is_pointed_at_inside_its_value() {
        let text = BENCHTOP
            .replace("  - name: rack\n", "  - name: ra\u{202e}ck\n")
            .replace(
                "description: Duet 2",
                &format!("description: {} Duet 2", "x".repeat(MAX_TEXT)),
            );
        let errs: Vec<_> = load_machine(&text)
            .unwrap_err()
            .into_iter()
            .filter(|e| e.code == MachineCode::Text)
            .collect();
        assert_eq!(errs.len(), 2, "{errs:?}");
        let shown: Vec<&str> = errs
            .iter()
            .map(|e| &text[e.span.start..e.span.end])
            .collect();
        assert!(shown[0].starts_with("xxxx") && shown[0].ends_with("rotor"));
        assert_eq!(shown[1], "\u{202e}");
        assert!(errs[1]
            .message
            .contains("racks.0.name holds the character U+202E"));
    }
}
