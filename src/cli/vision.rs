//! The vision commands: render, detect, eval, calibrate.

use std::path::{Path, PathBuf};

use clap::{Subcommand, ValueEnum};

use super::{emit, report, BenchArg, CalibrateArg, EXIT_INPUT, EXIT_OK, EXIT_USAGE};
use crate::diag::Source;
use crate::driver::resolve_machine;
use crate::machine::{Machine, Preset};
use crate::sim::render;
use crate::vision::camera::PlaneCamera;
use crate::vision::detect::{annotate, load_image, Detector};
use crate::vision::{calibrate, eval, VisionError};

#[derive(Clone, Copy, Debug, ValueEnum)]
pub(crate) enum PresetArg {
    /// labrun's own pipeline.
    Default,
    /// The published prototype's pipeline, step for step.
    Paper,
}

impl From<PresetArg> for Preset {
    fn from(p: PresetArg) -> Self {
        match p {
            PresetArg::Default => Preset::Default,
            PresetArg::Paper => Preset::Paper,
        }
    }
}

/// A scene family: a renderer of the bench camera's view.
#[derive(Clone, Copy, Debug, PartialEq, Eq, ValueEnum)]
pub(crate) enum FamilyArg {
    /// labrun's first renderer (`sim::render`): one bench's look, every sensor effect.
    Labrun,
    /// The second (`sim::varied`): bucket bodies, rotors, housings, caps and light varied.
    Varied,
}

impl From<FamilyArg> for crate::sim::Family {
    fn from(f: FamilyArg) -> Self {
        match f {
            FamilyArg::Labrun => crate::sim::Family::Labrun,
            FamilyArg::Varied => crate::sim::Family::Varied,
        }
    }
}

#[derive(Subcommand, Debug)]
pub(crate) enum VisionCommand {
    /// Render bench-camera frames with their ground truth (PNG + JSON pairs).
    Render {
        /// The folder to write the frames and their truth into (made if missing).
        outdir: PathBuf,
        /// The seed every scene is drawn from: the same seed draws the same frames.
        #[arg(long, default_value_t = 1)]
        seed: u64,
        /// How many frames to draw.
        #[arg(long, default_value_t = 10)]
        n: usize,
        /// Clean conditions only: even light, no glare, no distractors, no pose error.
        #[arg(long)]
        clean: bool,
        /// Which renderer draws the frames: two that share no drawing code.
        #[arg(long, value_enum, default_value_t = FamilyArg::Labrun)]
        family: FamilyArg,
        #[command(flatten)]
        machine: BenchArg,
    },
    /// Find the buckets and tell which hold tubes, in one or more frames.
    Detect {
        #[arg(required = true, value_name = "IMAGE")]
        images: Vec<PathBuf>,
        #[command(flatten)]
        machine: BenchArg,
        /// The vision pipeline; the machine file's preset when not given.
        #[arg(long, value_enum)]
        preset: Option<PresetArg>,
        /// One JSON object per image, one per line.
        #[arg(long)]
        json: bool,
        /// Write annotated frames into this folder.
        #[arg(long, value_name = "DIR")]
        annotate: Option<PathBuf>,
    },
    /// Measure a preset's accuracy on sets of frames with ground truth (both presets when
    /// none is given), each set (a scene family) reported on its own.
    Eval {
        /// Folders of frames (PNG or JPEG) with a JSON truth beside each.
        #[arg(required = true, value_name = "DIR")]
        dirs: Vec<PathBuf>,
        #[command(flatten)]
        machine: BenchArg,
        /// Only this preset (both when not given).
        #[arg(long, value_enum)]
        preset: Option<PresetArg>,
        /// One JSON report per set and preset, one per line, instead of text.
        #[arg(long)]
        json: bool,
    },
    /// Calibrate the camera or register the rotor, and write the result into a machine file.
    Calibrate {
        #[command(subcommand)]
        what: CalibrateCommand,
    },
}

#[derive(Subcommand, Debug)]
pub(crate) enum CalibrateCommand {
    /// Camera intrinsics from chessboard views.
    Chessboard {
        #[arg(required = true, value_name = "IMAGE")]
        images: Vec<PathBuf>,
        /// The side of one square, with its unit (e.g. 25mm).
        #[arg(long)]
        square: String,
        /// Inner corners, columns x rows.
        #[arg(long, default_value = "9x6")]
        pattern: String,
        #[command(flatten)]
        machine: CalibrateArg,
        /// Write the updated machine file here instead of in place.
        #[arg(short = 'o', long, value_name = "OUT")]
        output: Option<PathBuf>,
    },
    /// The rotor centre in the gantry frame, from points on the bucket circle.
    Rotor {
        /// A point on the bucket circle: the gantry position over a bucket (mm), or with
        /// --pixels the bucket's centre in a frame captured at the capture pose.
        #[arg(long = "point", value_name = "X,Y", required = true)]
        points: Vec<String>,
        #[arg(long)]
        pixels: bool,
        #[command(flatten)]
        machine: CalibrateArg,
        #[arg(short = 'o', long, value_name = "OUT")]
        output: Option<PathBuf>,
    },
    /// This bench's look from its own frames: the hole's size in the image, the rotor axis
    /// in the image, and the cap colours under its light (`vision.bench`).
    Vision {
        /// Frames from the bench camera at the capture pose, at any rotor angles (the
        /// frames that --teach and --empty name count too).
        #[arg(value_name = "FRAME", required_unless_present_any = ["teach", "empty"])]
        frames: Vec<PathBuf>,
        /// What a bucket holds: COLOUR=FRAME:BUCKET, the bucket by its number in
        /// `labrun detect FRAME` or as U,V (a pixel inside its hole); COLOUR is a tube
        /// colour, `clear`, or `empty`.
        #[arg(long = "teach", value_name = "COLOUR=FRAME:BUCKET")]
        teach: Vec<String>,
        /// A frame of the empty rotor: every bucket empty.
        #[arg(long = "empty", value_name = "FRAME")]
        empty: Vec<PathBuf>,
        #[command(flatten)]
        machine: CalibrateArg,
        #[arg(short = 'o', long, value_name = "OUT")]
        output: Option<PathBuf>,
    },
}

pub(crate) fn run(cmd: VisionCommand) -> u8 {
    match cmd {
        VisionCommand::Render {
            outdir,
            seed,
            n,
            clean,
            family,
            machine,
        } => with_machine(machine.machine.as_deref(), |m| {
            match family {
                FamilyArg::Labrun => {
                    let cond = if clean {
                        render::Conditions::Clean
                    } else {
                        render::Conditions::Hard
                    };
                    render::write_set(m, seed, n, &outdir, cond)?;
                }
                FamilyArg::Varied => crate::sim::varied::write_set(m, seed, n, &outdir, !clean)?,
            }
            println!(
                "wrote {n} frames and their ground truth to {}",
                outdir.display()
            );
            Ok(EXIT_OK)
        }),
        VisionCommand::Detect {
            images,
            machine,
            preset,
            json,
            annotate,
        } => with_machine(machine.machine.as_deref(), |m| {
            detect(
                m,
                &images,
                preset.map(Into::into),
                json,
                annotate.as_deref(),
            )
        }),
        VisionCommand::Eval {
            dirs,
            machine,
            preset,
            json,
        } => with_machine(machine.machine.as_deref(), |m| {
            let presets = match preset {
                Some(p) => vec![p.into()],
                None => vec![Preset::Default, Preset::Paper],
            };
            for dir in &dirs {
                for &p in &presets {
                    let r = eval::evaluate(m, p, dir)?;
                    if json {
                        println!("{}", serde_json::to_string(&r).unwrap_or_default());
                    } else {
                        print!("{}", r.render_text());
                    }
                }
            }
            Ok(EXIT_OK)
        }),
        VisionCommand::Calibrate { what } => match what {
            CalibrateCommand::Chessboard {
                images,
                square,
                pattern,
                machine,
                output,
            } => chessboard(
                &images,
                &square,
                &pattern,
                machine.machine.as_deref(),
                output.as_deref(),
            ),
            CalibrateCommand::Rotor {
                points,
                pixels,
                machine,
                output,
            } => rotor(
                &points,
                pixels,
                machine.machine.as_deref(),
                output.as_deref(),
            ),
            CalibrateCommand::Vision {
                frames,
                teach,
                empty,
                machine,
                output,
            } => learn(
                frames,
                &teach,
                &empty,
                machine.machine.as_deref(),
                output.as_deref(),
            ),
        },
    }
}

/// Loads `--machine` (default `benchtop`) and runs `f`, printing any error as a diagnostic.
fn with_machine(arg: Option<&str>, f: impl FnOnce(&Machine) -> Result<u8, VisionError>) -> u8 {
    let spec = arg.unwrap_or("benchtop");
    let machine = match resolve_machine(spec, Path::new(""), None, &Source::new("--machine", "")) {
        Ok(m) => m,
        Err(d) => {
            report(&d);
            return EXIT_INPUT;
        }
    };
    match f(&machine) {
        Ok(code) => code,
        Err(e) => {
            eprintln!("{:?}", miette::Report::new(e));
            EXIT_INPUT
        }
    }
}

fn detect(
    m: &Machine,
    images: &[PathBuf],
    preset: Option<Preset>,
    json: bool,
    annotate_dir: Option<&Path>,
) -> Result<u8, VisionError> {
    let detector = Detector::new(m, preset.unwrap_or(m.vision.preset));
    if let Some(dir) = annotate_dir {
        std::fs::create_dir_all(dir).map_err(|e| VisionError::Write {
            path: dir.display().to_string(),
            why: e.to_string(),
        })?;
    }
    let mut failed = 0;
    for path in images {
        let name = path.display().to_string();
        let result = load_image(&name, m).and_then(|img| {
            let d = detector.detect(&img, &name)?;
            if let Some(dir) = annotate_dir {
                let out = annotate(&img, &d)?;
                let file = dir
                    .join(path.file_name().unwrap_or_default())
                    .with_extension("png");
                let file_s = file.display().to_string();
                let ok = opencv::imgcodecs::imwrite(&file_s, &out, &opencv::core::Vector::new())
                    .map_err(|e| VisionError::Write {
                        path: file_s.clone(),
                        why: e.message,
                    })?;
                if !ok {
                    return Err(VisionError::Write {
                        path: file_s,
                        why: "OpenCV could not encode it".into(),
                    });
                }
            }
            Ok(d)
        });
        match result {
            Ok(d) if json => println!("{}", serde_json::to_string(&d).unwrap_or_default()),
            Ok(d) => {
                match d.rotor_center_px {
                    None => println!("{name}: no rotor found"),
                    Some([u, v]) => println!(
                        "{name}: rotor at ({u:.1}, {v:.1}) px, {} buckets, {:.2} ms",
                        d.buckets.len(),
                        d.elapsed_ms
                    ),
                }
                for (i, b) in d.buckets.iter().enumerate() {
                    let what = if b.occupied {
                        format!("tube ({})", b.color.as_deref().unwrap_or("?"))
                    } else {
                        "empty".into()
                    };
                    println!(
                        "  bucket {}: ({:.1}, {:.1}) px = ({:.2}, {:.2}) mm, {what}, confidence {:.2}",
                        i + 1,
                        b.center_px[0],
                        b.center_px[1],
                        b.gantry_mm[0],
                        b.gantry_mm[1],
                        b.confidence
                    );
                }
            }
            Err(e) => {
                failed += 1;
                eprintln!("{:?}", miette::Report::new(e));
            }
        }
    }
    Ok(if failed > 0 { EXIT_INPUT } else { EXIT_OK })
}

/// The machine file to rewrite: its text and where the result goes.
fn machine_target(
    arg: Option<&str>,
    output: Option<&Path>,
) -> Result<(String, Option<PathBuf>), u8> {
    let spec = arg.unwrap_or("benchtop");
    if let Some(text) = crate::machine::builtin(spec) {
        return Ok((text.to_owned(), output.map(Path::to_path_buf)));
    }
    match std::fs::read_to_string(spec) {
        Ok(text) => Ok((
            text,
            Some(output.map_or_else(|| PathBuf::from(spec), Path::to_path_buf)),
        )),
        Err(e) => {
            eprintln!("labrun: cannot read the machine file {spec}: {e}");
            Err(EXIT_INPUT)
        }
    }
}

/// [`machine_target`], with the file loaded as a machine.
fn loaded_target(
    arg: Option<&str>,
    output: Option<&Path>,
) -> Result<(String, Option<PathBuf>, Machine), u8> {
    let (text, to) = machine_target(arg, output)?;
    match crate::machine::load_machine(&text) {
        Ok(m) => Ok((text, to, m)),
        Err(_) => {
            eprintln!("labrun: the machine file does not load; check it with `labrun check`");
            Err(EXIT_INPUT)
        }
    }
}

/// `X,Y` as two finite numbers.
fn parse_xy(s: &str) -> Option<[f64; 2]> {
    let (a, b) = s.split_once(',')?;
    let xy = [a.trim().parse::<f64>().ok()?, b.trim().parse::<f64>().ok()?];
    xy.iter().all(|v| v.is_finite()).then_some(xy)
}

fn write_machine(text: &str, to: Option<&Path>) -> u8 {
    if let Err(errs) = crate::machine::load_machine(text) {
        eprintln!(
            "labrun: the updated machine file does not load ({} problems); nothing written",
            errs.len()
        );
        return EXIT_INPUT;
    }
    let code = emit(text, to);
    if let (Some(p), EXIT_OK) = (to, code) {
        eprintln!("wrote {}", p.display());
    }
    code
}

fn chessboard(
    images: &[PathBuf],
    square: &str,
    pattern: &str,
    arg: Option<&str>,
    output: Option<&Path>,
) -> u8 {
    let Some(square_mm) = parse_mm(square) else {
        eprintln!("labrun: --square takes a length such as 25mm");
        return EXIT_USAGE;
    };
    let Some((cols, rows)) = pattern
        .split_once(['x', 'X'])
        .and_then(|(a, b)| Some((a.trim().parse().ok()?, b.trim().parse().ok()?)))
    else {
        eprintln!("labrun: --pattern takes inner corners as COLSxROWS, such as 9x6");
        return EXIT_USAGE;
    };
    let (text, to) = match machine_target(arg, output) {
        Ok(t) => t,
        Err(code) => return code,
    };
    let cal = match calibrate::calibrate_chessboard(images, (cols, rows), square_mm) {
        Ok(c) => c,
        Err(e) => {
            eprintln!("{:?}", miette::Report::new(e));
            return EXIT_INPUT;
        }
    };
    eprintln!(
        "calibrated from {} of {} views: fx {:.3}, fy {:.3}, cx {:.3}, cy {:.3}, RMS {:.4} px",
        cal.used.len(),
        images.len(),
        cal.fx,
        cal.fy,
        cal.cx,
        cal.cy,
        cal.rms
    );
    for (img, why) in &cal.rejected {
        eprintln!("  skipped {img}: {why}");
    }
    match calibrate::write_intrinsics(&text, &cal) {
        Ok(updated) => write_machine(&updated, to.as_deref()),
        Err(e) => {
            eprintln!("{:?}", miette::Report::new(e));
            EXIT_INPUT
        }
    }
}

fn rotor(points: &[String], pixels: bool, arg: Option<&str>, output: Option<&Path>) -> u8 {
    let mut pts = Vec::new();
    for p in points {
        match parse_xy(p) {
            Some(xy) => pts.push(xy),
            None => {
                eprintln!("labrun: --point takes X,Y (numbers), not {p:?}");
                return EXIT_USAGE;
            }
        }
    }
    let (text, to, machine) = match loaded_target(arg, output) {
        Ok(t) => t,
        Err(code) => return code,
    };
    let fit = if pixels {
        calibrate::register_rotor_from_pixels(&pts, &PlaneCamera::at_capture(&machine))
    } else {
        calibrate::register_rotor(&pts)
    };
    let fit = match fit {
        Ok(f) => f,
        Err(e) => {
            eprintln!("{:?}", miette::Report::new(e));
            return EXIT_INPUT;
        }
    };
    eprintln!(
        "rotor centre ({:.3}, {:.3}) mm, bucket circle radius {:.3} mm (machine file: {} mm), fit RMS {:.3} mm over {} points",
        fit.center[0], fit.center[1], fit.radius, machine.centrifuge.bucket_radius, fit.rms_mm, fit.points
    );
    match calibrate::write_rotor_center(&text, fit.center) {
        Ok(updated) => write_machine(&updated, to.as_deref()),
        Err(e) => {
            eprintln!("{:?}", miette::Report::new(e));
            EXIT_INPUT
        }
    }
}

/// `calibrate vision`: reads the frames (the labels' too), learns, writes `vision.bench`.
fn learn(
    mut frames: Vec<PathBuf>,
    teach: &[String],
    empty: &[PathBuf],
    arg: Option<&str>,
    output: Option<&Path>,
) -> u8 {
    use crate::vision::learn::{self, BucketRef, Label};
    let (text, to, machine) = match loaded_target(arg, output) {
        Ok(t) => t,
        Err(code) => return code,
    };
    // One frame, however it is named: the same file given twice is read once.
    let same = |a: &Path, b: &Path| match (a.canonicalize(), b.canonicalize()) {
        (Ok(x), Ok(y)) => x == y,
        _ => a == b,
    };
    let index = |p: &Path, frames: &mut Vec<PathBuf>| match frames.iter().position(|f| same(f, p)) {
        Some(i) => i,
        None => {
            frames.push(p.to_path_buf());
            frames.len() - 1
        }
    };
    let mut labels = Vec::new();
    for t in teach {
        let parsed = t.split_once('=').and_then(|(color, rest)| {
            let (frame, bucket) = rest.rsplit_once(':')?;
            let color = match color.trim() {
                "empty" => None,
                c => Some(*crate::vision::COLORS.iter().find(|k| **k == c)?),
            };
            let bucket = if bucket.contains(',') {
                BucketRef::Pixel(parse_xy(bucket)?)
            } else {
                BucketRef::Number(bucket.trim().parse().ok()?)
            };
            Some((color, PathBuf::from(frame), bucket))
        });
        let Some((color, frame, bucket)) = parsed else {
            eprintln!(
                "labrun: --teach takes COLOUR=FRAME:BUCKET (COLOUR one of {}, clear or empty; BUCKET a number or U,V), not {t:?}",
                crate::vision::COLORS
                    .iter()
                    .filter(|c| **c != "clear")
                    .copied()
                    .collect::<Vec<_>>()
                    .join(", ")
            );
            return EXIT_USAGE;
        };
        labels.push(Label {
            frame: index(&frame, &mut frames),
            bucket: Some(bucket),
            color,
        });
    }
    for e in empty {
        labels.push(Label {
            frame: index(e, &mut frames),
            bucket: None,
            color: None,
        });
    }
    // Every frame is read; one that cannot be is set aside with its reason, like one that
    // cannot teach anything.
    let mut read = Vec::with_capacity(frames.len());
    let mut unreadable = Vec::new();
    let mut keep = Vec::with_capacity(frames.len());
    for f in &frames {
        let name = f.display().to_string();
        match load_image(&name, &machine) {
            Ok(img) => {
                keep.push(Some(read.len()));
                read.push((name, img));
            }
            Err(e) => {
                keep.push(None);
                unreadable.push((name, e.to_string()));
            }
        }
    }
    let labels: Vec<Label> = labels
        .into_iter()
        .filter_map(|l| keep[l.frame].map(|frame| Label { frame, ..l }))
        .collect();
    let fit = match learn::learn_bench(&machine, &read, &labels) {
        Ok(f) => f,
        Err(VisionError::Learn { why, mut frames }) => {
            unreadable.append(&mut frames);
            eprintln!(
                "{:?}",
                miette::Report::new(VisionError::Learn {
                    why,
                    frames: unreadable
                })
            );
            return EXIT_INPUT;
        }
        Err(e) => {
            eprintln!("{:?}", miette::Report::new(e));
            return EXIT_INPUT;
        }
    };
    let l = &fit.look;
    eprintln!(
        "learned from {} of {} frames: hole radius {:.2} px (from {} empty holes, sd {:.2}; the machine file gives {:.2}), rotor axis ({:.2}, {:.2}) px (frames' RMS spread {:.2} px)",
        fit.used.len(),
        frames.len(),
        l.hole_radius_px,
        fit.radius_from,
        fit.radius_sd,
        machine.centrifuge.hole_radius * PlaneCamera::at_capture(&machine).scale(),
        l.rotor_center_px[0],
        l.rotor_center_px[1],
        fit.axis_rms
    );
    for (name, c) in &l.colors {
        eprintln!(
            "  {name}: hue {:.1}°, chroma {:.1}, from {} bucket(s)",
            c.hue, c.chroma, c.samples
        );
    }
    if let (Some(mark), Some(said)) = (&fit.mark, machine.centrifuge.fiducial) {
        let f = &mark.fiducial;
        eprintln!(
            "  the rotor's mark: {} mm from the axis, {}° from bucket 1, {} (the machine file said {} mm, {}°, {}); it stood out in {} of {} frames, at a mean contrast of {:.0} gray levels",
            f.radius,
            f.angle_deg,
            f.look.as_str(),
            said.radius,
            said.angle_deg,
            said.look.as_str(),
            mark.stood_out,
            mark.frames,
            mark.contrast
        );
    }
    for (img, why) in unreadable.iter().chain(&fit.rejected) {
        eprintln!("  set aside {img}: {why}");
    }
    let updated = learn::write_bench(&text, l).and_then(|t| match &fit.mark {
        Some(mark) => calibrate::write_fiducial(&t, &mark.fiducial),
        None => Ok(t),
    });
    match updated {
        Ok(updated) => write_machine(&updated, to.as_deref()),
        Err(e) => {
            eprintln!("{:?}", miette::Report::new(e));
            EXIT_INPUT
        }
    }
}

/// "25mm", "25 mm", "2.5cm" in mm.
fn parse_mm(s: &str) -> Option<f64> {
    let s = s.trim();
    let (num, scale) = if let Some(n) = s.strip_suffix("mm") {
        (n, 1.0)
    } else if let Some(n) = s.strip_suffix("cm") {
        (n, 10.0)
    } else {
        (s, 1.0)
    };
    let v: f64 = num.trim().parse().ok()?;
    (v.is_finite() && v > 0.0).then_some(v * scale)
}
