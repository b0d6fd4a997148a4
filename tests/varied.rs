//! The `varied` scene family seen from outside the crate: determinism, truth against the
//! projection formula and against the pixels, holes darker than their bodies, caps of their
//! colour, scenes that really vary, and the files of a set.
#![cfg(feature = "sim-server")] // needs the whole runtime: the default features

use labrun::machine::{builtin, load_machine, Machine};
use labrun::sim::varied::{random_scene, render, set_scene, write_set, FrameTruth, VariedScene};
use opencv::core::Mat;
use opencv::prelude::*;
use rand::rngs::StdRng;
use rand::SeedableRng;

fn benchtop() -> Machine {
    load_machine(builtin("benchtop").unwrap()).unwrap()
}

/// A frame as RGB rows of f64 (0..255), for sampling.
struct Img {
    w: usize,
    h: usize,
    rgb: Vec<[f64; 3]>,
}

impl Img {
    fn from(mat: &Mat) -> Img {
        assert_eq!(mat.channels(), 3);
        let (w, h) = (mat.cols() as usize, mat.rows() as usize);
        let bytes = mat.data_bytes().unwrap();
        let rgb = bytes
            .chunks(3)
            .map(|b| [b[2] as f64, b[1] as f64, b[0] as f64])
            .collect();
        Img { w, h, rgb }
    }

    fn gray(&self, x: usize, y: usize) -> f64 {
        let p = self.rgb[y * self.w + x];
        0.299 * p[0] + 0.587 * p[1] + 0.114 * p[2]
    }

    /// Bilinear gray at a continuous point (pixel centres at integers).
    fn gray_at(&self, x: f64, y: f64) -> f64 {
        let (x0, y0) = (x.floor(), y.floor());
        let (tx, ty) = (x - x0, y - y0);
        let (i, j) = (x0 as usize, y0 as usize);
        let a = self.gray(i, j) * (1.0 - tx) + self.gray(i + 1, j) * tx;
        let b = self.gray(i, j + 1) * (1.0 - tx) + self.gray(i + 1, j + 1) * tx;
        a * (1.0 - ty) + b * ty
    }

    /// Mean RGB over a 3x3 block.
    fn rgb3(&self, c: [f64; 2]) -> [f64; 3] {
        let (u, v) = (c[0].round() as usize, c[1].round() as usize);
        assert!(u >= 1 && v >= 1 && u + 1 < self.w && v + 1 < self.h);
        let mut s = [0.0; 3];
        for y in v - 1..=v + 1 {
            for x in u - 1..=u + 1 {
                let p = self.rgb[y * self.w + x];
                for k in 0..3 {
                    s[k] += p[k] / 9.0;
                }
            }
        }
        s
    }

    /// Mean gray over the ring between radii `r0` and `r1` about `c`.
    fn ring(&self, c: [f64; 2], r0: f64, r1: f64) -> f64 {
        let (mut s, mut n) = (0.0, 0.0);
        for k in 0..180 {
            let a = (k as f64 * 2.0f64).to_radians();
            for j in 0..4 {
                let r = r0 + (r1 - r0) * (j as f64 + 0.5) / 4.0;
                s += self.gray_at(c[0] + r * a.cos(), c[1] + r * a.sin());
                n += 1.0;
            }
        }
        s / n
    }
}

/// Hue (degrees), saturation, value of an RGB triple in 0..255.
fn hsv(p: [f64; 3]) -> (f64, f64, f64) {
    let (r, g, b) = (p[0] / 255.0, p[1] / 255.0, p[2] / 255.0);
    let max = r.max(g).max(b);
    let min = r.min(g).min(b);
    let d = max - min;
    let h = if d == 0.0 {
        0.0
    } else if max == r {
        60.0 * ((g - b) / d).rem_euclid(6.0)
    } else if max == g {
        60.0 * ((b - r) / d + 2.0)
    } else {
        60.0 * ((r - g) / d + 4.0)
    };
    (h, if max > 0.0 { d / max } else { 0.0 }, max)
}

/// The named colour whose hue is nearest.
fn nearest_colour(h: f64) -> &'static str {
    let named = [
        ("red", 0.0),
        ("orange", 25.0),
        ("yellow", 54.0),
        ("green", 125.0),
        ("blue", 213.0),
        ("purple", 277.0),
        ("pink", 332.0),
    ];
    let dist = |a: f64| {
        let d = (h - a).rem_euclid(360.0);
        d.min(360.0 - d)
    };
    named
        .iter()
        .min_by(|a, b| dist(a.1).total_cmp(&dist(b.1)))
        .unwrap()
        .0
}

/// Fits the hole's rim from the pixels: the strongest dark-inside edge along rays from the
/// truth's centre, then a least-squares circle. Returns the centre and radius.
fn fit_rim(img: &Img, c: [f64; 2], r: f64) -> ([f64; 2], f64) {
    let mut pts = Vec::new();
    for k in 0..90 {
        let a = (k as f64 * 4.0).to_radians();
        let (dx, dy) = (a.cos(), a.sin());
        let at = |rho: f64| img.gray_at(c[0] + rho * dx, c[1] + rho * dy);
        let mut best = (f64::MIN, 0.0);
        let mut rho = r - 4.0;
        while rho <= r + 4.0 {
            let g = at(rho + 0.5) - at(rho - 0.5);
            if g > best.0 {
                best = (g, rho);
            }
            rho += 0.25;
        }
        // Refine with a parabola through the neighbours.
        let (g0, g1, g2) = (
            at(best.1 - 0.25 + 0.5) - at(best.1 - 0.25 - 0.5),
            best.0,
            at(best.1 + 0.25 + 0.5) - at(best.1 + 0.25 - 0.5),
        );
        let den = g0 - 2.0 * g1 + g2;
        let off = if den.abs() > 1e-9 {
            (0.5 * (g0 - g2) / den).clamp(-1.0, 1.0) * 0.25
        } else {
            0.0
        };
        let rho = best.1 + off;
        pts.push([c[0] + rho * dx, c[1] + rho * dy]);
    }
    // Kasa fit: x² + y² + D x + E y + F = 0, solved by normal equations.
    let mut m = [[0.0f64; 3]; 3];
    let mut v = [0.0f64; 3];
    for p in &pts {
        let row = [p[0], p[1], 1.0];
        let rhs = -(p[0] * p[0] + p[1] * p[1]);
        for i in 0..3 {
            for j in 0..3 {
                m[i][j] += row[i] * row[j];
            }
            v[i] += row[i] * rhs;
        }
    }
    let x = solve3(m, v);
    let (cx, cy) = (-x[0] / 2.0, -x[1] / 2.0);
    ([cx, cy], (cx * cx + cy * cy - x[2]).sqrt())
}

#[allow(clippy::needless_range_loop)] // row operations read one row while writing another
fn solve3(mut a: [[f64; 3]; 3], mut b: [f64; 3]) -> [f64; 3] {
    for i in 0..3 {
        let p = (i..3)
            .max_by(|&x, &y| a[x][i].abs().total_cmp(&a[y][i].abs()))
            .unwrap();
        a.swap(i, p);
        b.swap(i, p);
        for j in i + 1..3 {
            let f = a[j][i] / a[i][i];
            for k in i..3 {
                a[j][k] -= f * a[i][k];
            }
            b[j] -= f * b[i];
        }
    }
    let mut x = [0.0; 3];
    for i in (0..3).rev() {
        let s: f64 = (i + 1..3).map(|k| a[i][k] * x[k]).sum();
        x[i] = (b[i] - s) / a[i][i];
    }
    x
}

#[test]
fn the_same_scene_gives_the_same_bytes() {
    let m = benchtop();
    for hard in [false, true] {
        let s = set_scene(&m, 5, 3, hard);
        assert_eq!(s, set_scene(&m, 5, 3, hard));
        let (a, ta) = render(&m, &s).unwrap();
        let (b, tb) = render(&m, &s).unwrap();
        assert_eq!(a.data_bytes().unwrap(), b.data_bytes().unwrap());
        assert_eq!(ta, tb);
        // The truth file's scene draws the same frame again.
        let back: FrameTruth = serde_json::from_str(&serde_json::to_string(&ta).unwrap()).unwrap();
        let (c, _) = render(&m, &back.scene).unwrap();
        assert_eq!(a.data_bytes().unwrap(), c.data_bytes().unwrap());
        assert_eq!((a.cols(), a.rows(), a.channels()), (1280, 720, 3));
    }
    // Different frames of a set differ.
    let (x, _) = render(&m, &set_scene(&m, 5, 4, true)).unwrap();
    let (y, _) = render(&m, &set_scene(&m, 5, 5, true)).unwrap();
    assert_ne!(x.data_bytes().unwrap(), y.data_bytes().unwrap());
}

#[test]
fn truth_follows_the_pinhole_through_the_true_pose() {
    let m = benchtop();
    let (fx, fy, cx, cy) = (m.camera.fx, m.camera.fy, m.camera.cx, m.camera.cy);
    let c = m.centrifuge.center;
    let mut moved = 0;
    for i in 0..20 {
        let s = set_scene(&m, 11, i, i % 2 == 0);
        let (_, t) = render(&m, &s).unwrap();
        let lens = [c[0] + s.camera_offset_mm[0], c[1] + s.camera_offset_mm[1]];
        let h = m.camera.capture_height + s.height_error_mm;
        if s.camera_offset_mm != [0.0, 0.0] {
            moved += 1;
        }
        let px = |x: f64, y: f64| [cx + fx * (x - lens[0]) / h, cy + fy * (y - lens[1]) / h];
        let rc = px(c[0], c[1]);
        assert!((t.rotor_center_px[0] - rc[0]).abs() < 1e-9);
        assert!((t.rotor_center_px[1] - rc[1]).abs() < 1e-9);
        assert_eq!(t.family, "varied");
        assert_eq!(t.rotor_deg, s.rotor_deg);
        assert_eq!(t.buckets.len(), 2);
        for (k, b) in t.buckets.iter().enumerate() {
            let a = (m.centrifuge.yaw_deg + s.rotor_deg + 180.0 * k as f64).to_radians();
            let e = px(
                c[0] + m.centrifuge.bucket_radius * a.cos(),
                c[1] + m.centrifuge.bucket_radius * a.sin(),
            );
            assert!((b.center_px[0] - e[0]).abs() < 1e-9, "frame {i} bucket {k}");
            assert!((b.center_px[1] - e[1]).abs() < 1e-9, "frame {i} bucket {k}");
            assert!((b.radius_px - 5.5 * 1420.0 / h).abs() < 1e-9);
            let tube = s.tubes.get(k).and_then(|t| t.as_ref());
            assert_eq!(b.occupied, tube.is_some());
            assert_eq!(b.color, tube.map(|t| t.color.clone()));
        }
    }
    assert!(moved >= 8, "hard frames move the camera");
}

#[test]
fn the_pixels_put_each_empty_hole_where_the_truth_says() {
    let m = benchtop();
    let mut checked = 0;
    for i in 0..40 {
        let s = set_scene(&m, 21, i, false);
        let (img, t) = render(&m, &s).unwrap();
        let img = Img::from(&img);
        for b in t.buckets.iter().filter(|b| !b.occupied) {
            let (c, r) = fit_rim(&img, b.center_px, b.radius_px);
            let err = (c[0] - b.center_px[0]).hypot(c[1] - b.center_px[1]);
            assert!(
                err < 0.3,
                "frame {i}: rim centre {c:?} is {err:.2} px from the truth {:?} ({} body)",
                b.center_px,
                s.body.kind.name()
            );
            assert!(
                (r - b.radius_px).abs() < 0.6,
                "frame {i}: rim radius {r:.2} px, truth {:.2} px",
                b.radius_px
            );
            checked += 1;
        }
        if checked >= 16 {
            break;
        }
    }
    assert!(checked >= 16);
}

#[test]
fn an_empty_hole_is_darker_than_the_body_around_it() {
    let m = benchtop();
    let mut checked = 0;
    for i in 0..30 {
        let s = set_scene(&m, 31, i, false);
        let (img, t) = render(&m, &s).unwrap();
        let img = Img::from(&img);
        for b in t.buckets.iter().filter(|b| !b.occupied) {
            let c = b.center_px;
            let centre = img.rgb3(c);
            let centre = 0.299 * centre[0] + 0.587 * centre[1] + 0.114 * centre[2];
            let ring = img.ring(c, b.radius_px * 1.06, b.radius_px * 1.14);
            assert!(
                centre < ring * 0.85 && centre < ring - 8.0,
                "frame {i}: hole centre {centre:.1} vs body ring {ring:.1} ({} body)",
                s.body.kind.name()
            );
            checked += 1;
        }
    }
    assert!(checked >= 20);
}

#[test]
fn a_coloured_cap_shows_its_colour_at_the_hole_centre() {
    let m = benchtop();
    let mut seen = std::collections::BTreeSet::new();
    for i in 0..40 {
        let s = set_scene(&m, 41, i, false);
        let (img, t) = render(&m, &s).unwrap();
        let img = Img::from(&img);
        for b in &t.buckets {
            let Some(colour) = b.color.as_deref() else {
                continue;
            };
            if colour == "clear" {
                continue;
            }
            let (h, sat, val) = hsv(img.rgb3(b.center_px));
            assert!(
                nearest_colour(h) == colour && sat > 0.2 && val > 0.15,
                "frame {i}: a {colour} cap reads hue {h:.0}, saturation {sat:.2}, value {val:.2}"
            );
            seen.insert(colour.to_string());
        }
    }
    assert_eq!(seen.len(), 7, "every colour was checked: {seen:?}");
}

#[test]
fn scenes_really_vary() {
    let m = benchtop();
    let scenes: Vec<VariedScene> = (0..50).map(|i| set_scene(&m, 51, i, i % 2 == 1)).collect();
    let names = |f: &dyn Fn(&VariedScene) -> &'static str| {
        scenes
            .iter()
            .map(f)
            .collect::<std::collections::BTreeSet<_>>()
    };
    let bodies = names(&|s| s.body.kind.name());
    let rotors = names(&|s| s.rotor.kind.name());
    assert_eq!(bodies.len(), 4, "{bodies:?}");
    assert_eq!(rotors.len(), 3, "{rotors:?}");
    let benches = scenes
        .iter()
        .map(|s| format!("{:?}", s.bench.kind))
        .collect::<std::collections::BTreeSet<_>>();
    assert!(benches.len() >= 5, "{benches:?}");
    // Sizes and colours differ scene by scene, and reach past the buckets.
    for s in &scenes {
        assert!(s.rotor.radius_mm > 40.0 + 5.5);
        assert!(s.housing.well_mm > s.rotor.radius_mm);
    }
    let radii = scenes
        .iter()
        .map(|s| (s.rotor.radius_mm * 100.0) as i64)
        .collect::<std::collections::BTreeSet<_>>();
    assert!(radii.len() > 40);
    let caps: Vec<_> = scenes
        .iter()
        .flat_map(|s| s.tubes.iter().flatten())
        .collect();
    assert!(caps.iter().any(|t| t.ml == 0.5) && caps.iter().any(|t| t.ml == 2.0));
    assert!(caps
        .iter()
        .all(|t| t.cap_mm >= 0.75 * 5.5 && t.cap_mm <= 1.1 * 5.5));
    // Easy scenes keep the nominal pose and light and no distractors; hard ones do not.
    for (i, s) in scenes.iter().enumerate() {
        if i % 2 == 0 {
            assert_eq!(s.camera_offset_mm, [0.0, 0.0]);
            assert_eq!(s.height_error_mm, 0.0);
            assert!(s.distractors.is_empty() && s.light.glare.is_empty());
            assert_eq!(s.light.gain, 1.0);
        }
    }
    assert!(scenes
        .iter()
        .skip(1)
        .step_by(2)
        .any(|s| !s.distractors.is_empty()));
    assert!(scenes
        .iter()
        .skip(1)
        .step_by(2)
        .any(|s| s.light.jpeg_quality.is_some()));
}

#[test]
fn random_scene_keeps_the_angle_and_tubes_it_is_given() {
    let m = benchtop();
    let mut rng = StdRng::seed_from_u64(9);
    let s = random_scene(&m, &mut rng, true, 123.5, vec![Some("red".into()), None]);
    assert_eq!(s.rotor_deg, 123.5);
    assert_eq!(s.tubes[0].as_ref().unwrap().color, "red");
    assert!(s.tubes[1].is_none());
    let (_, t) = render(&m, &s).unwrap();
    assert!(t.buckets[0].occupied && !t.buckets[1].occupied);
    // A colour the renderer does not know is still drawn, and named in the truth as given.
    let s = random_scene(&m, &mut rng, false, 0.0, vec![Some("teal".into())]);
    let (_, t) = render(&m, &s).unwrap();
    assert_eq!(t.buckets[0].color.as_deref(), Some("teal"));
    assert!(!t.buckets[1].occupied);
}

#[test]
fn bad_input_is_an_error_not_a_panic() {
    let mut m = benchtop();
    let s = set_scene(&m, 1, 0, true);
    m.camera.resolution = [0, 720];
    assert!(render(&m, &s).is_err());
    let m = benchtop();
    let mut odd = s.clone();
    odd.height_error_mm = -300.0;
    assert!(render(&m, &odd).is_err());
    odd.height_error_mm = 0.0;
    odd.rotor_deg = f64::NAN;
    assert!(render(&m, &odd).is_err());
    // Strange but finite values draw something.
    let mut odd = s;
    odd.rotor_deg = 1e12;
    odd.rotor.radius_mm = -5.0;
    odd.housing.outer_mm = 1e9;
    odd.light.gain = 1e6;
    odd.light.blur_sigma = 1e6;
    odd.hole.depth_mm = -1.0;
    for t in odd.tubes.iter_mut().flatten() {
        t.cap_mm = 1e9;
    }
    assert!(render(&m, &odd).is_ok());
}

#[test]
fn write_set_writes_frames_and_truth() {
    let m = benchtop();
    let dir = std::env::temp_dir().join(format!("labrun-varied-set-{}", std::process::id()));
    write_set(&m, 77, 2, &dir, true).unwrap();
    for i in 0..2 {
        let text = std::fs::read_to_string(dir.join(format!("frame_{i:04}.json"))).unwrap();
        let truth: FrameTruth = serde_json::from_str(&text).unwrap();
        assert_eq!(truth.family, "varied");
        assert_eq!(truth.scene, set_scene(&m, 77, i, true));
        assert_eq!(truth.buckets.len(), 2);
        let raw: serde_json::Value = serde_json::from_str(&text).unwrap();
        assert!(raw["buckets"][0]["center_px"][0].is_number());
        assert!(raw["rotor_center_px"][1].is_number());
        let img = opencv::imgcodecs::imread(
            dir.join(format!("frame_{i:04}.png")).to_str().unwrap(),
            opencv::imgcodecs::IMREAD_COLOR,
        )
        .unwrap();
        let (rendered, _) = render(&m, &truth.scene).unwrap();
        assert_eq!(img.data_bytes().unwrap(), rendered.data_bytes().unwrap());
    }
    std::fs::remove_dir_all(&dir).unwrap();
}
