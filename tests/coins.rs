//! The hole finder's circle-and-edge stage (`labrun::vision::holes`) on a real photograph:
//! scikit-image's `coins` image (`tests/data/skimage-coins/`, see its README.md for origin,
//! licence and how the truth was measured). The truth was measured with scikit-image,
//! independently of labrun, and each coin carries its own uncertainty.
//!
//! The coins are bright on a dark ground; the bench's holes are dark in a bright bucket, so
//! this photograph also exercises the other polarity on edges nobody drew.
#![cfg(feature = "sim-server")] // needs the whole runtime: the default features

use std::path::{Path, PathBuf};

use labrun::vision::holes::{find_circles, refine_circle, Circle};
use opencv::core::{Mat, Scalar, CV_8UC1};
use opencv::imgcodecs;
use opencv::prelude::*;
use serde::Deserialize;

#[derive(Debug, Deserialize)]
struct Truth {
    image: String,
    circles: Vec<Coin>,
    rejected: Vec<Coin>,
}

#[derive(Debug, Deserialize)]
struct Coin {
    coin: usize,
    center_px: [f64; 2],
    radius_px: f64,
    uncertainty_px: f64,
    /// The hand-picked bounding box (x0, y0, x1, y1), exclusive ends.
    #[serde(rename = "box")]
    bbox: [f64; 4],
}

fn data() -> PathBuf {
    Path::new(env!("CARGO_MANIFEST_DIR")).join("tests/data/skimage-coins")
}

fn truth() -> Truth {
    let text = std::fs::read_to_string(data().join("truth.json")).unwrap();
    let t: Truth = serde_json::from_str(&text).unwrap();
    assert_eq!(t.image, "coins.png");
    assert_eq!(
        t.circles.len() + t.rejected.len(),
        24,
        "the photograph holds 24 coins"
    );
    assert!(t.circles.len() >= 8, "too few coins kept to be a test");
    t
}

fn gray() -> Mat {
    let path = data().join(truth().image);
    let m = imgcodecs::imread(path.to_str().unwrap(), imgcodecs::IMREAD_GRAYSCALE).unwrap();
    assert_eq!(
        (m.cols(), m.rows(), m.typ()),
        (384, 303, CV_8UC1),
        "coins.png as read"
    );
    m
}

fn dist(a: [f64; 2], b: [f64; 2]) -> f64 {
    (a[0] - b[0]).hypot(a[1] - b[1])
}

/// How far refine_circle's centre may be from the truth: the truth's own uncertainty, twice,
/// but never below 0.75 px (a sub-pixel edge fit on a clean rim does better than that).
fn centre_tolerance(c: &Coin) -> f64 {
    (2.0 * c.uncertainty_px).max(0.75)
}

/// The radius from refine_circle may be this far from the truth. The two independent fits
/// of measure.py agree on the radius within 0.3 px for every kept coin; 1 px leaves room for
/// a different edge definition but not for returning the middle of a radius window that is
/// 10% off the truth (2 to 3 px here).
const RADIUS_TOLERANCE_PX: f64 = 1.0;

/// The guess for coin i: the truth moved 3 px in a direction of its own (steps of the
/// golden angle, so the directions cover the circle without a pattern).
fn guess(i: usize, c: &Coin) -> [f64; 2] {
    let a = i as f64 * 137.507_764_f64.to_radians();
    [
        c.center_px[0] + 3.0 * a.cos(),
        c.center_px[1] + 3.0 * a.sin(),
    ]
}

// From a guess 3 px off, with no expected radius, the refinement once took the pile of edges
// most rays agree on, an inner relief ring on 4 of the 10 coins (13, 15, 17, 18); then, taking
// the circle that best parts inside from outside, a bevel 1.2 px inside coin 7's rim in one
// window, because from an origin off the centre one edge spreads over several radii along the
// rays. Each pile's circle is now also followed round the edge it lies on, and every window
// passes.
#[test]
fn refine_finds_each_coins_rim_from_a_displaced_guess() {
    let img = gray();
    let t = truth();
    let mut failures = Vec::new();
    eprintln!("coin   truth centre      r   unc   tol |  window       err_c  err_r  score");
    for (i, c) in t.circles.iter().enumerate() {
        let r = c.radius_px;
        let g = guess(i, c);
        // The window the brief names (truth +-20%), then one shifted 10% up or down, so a
        // finder that answers the window's middle cannot pass.
        let shift = if i % 2 == 0 { 0.1 } else { -0.1 };
        for (name, window) in [
            ("+-20%", [0.8 * r, 1.2 * r]),
            (
                if shift > 0.0 { "+10%" } else { "-10%" },
                [(0.8 + shift) * r, (1.2 + shift) * r],
            ),
        ] {
            let got = refine_circle(&img, g, window).unwrap();
            let Some(Circle {
                center,
                radius,
                score,
            }) = got
            else {
                eprintln!(
                    "{:4} ({:7.2},{:7.2}) {:5.2} {:5.2} {:5.2} | {:6} none",
                    c.coin,
                    c.center_px[0],
                    c.center_px[1],
                    r,
                    c.uncertainty_px,
                    centre_tolerance(c),
                    name
                );
                failures.push(format!("coin {}: no circle with window {name}", c.coin));
                continue;
            };
            let ec = dist(center, c.center_px);
            let er = radius - r;
            eprintln!(
                "{:4} ({:7.2},{:7.2}) {:5.2} {:5.2} {:5.2} | {:6} {:6.2} {:+6.2} {:6.2}",
                c.coin,
                c.center_px[0],
                c.center_px[1],
                r,
                c.uncertainty_px,
                centre_tolerance(c),
                name,
                ec,
                er,
                score
            );
            if ec > centre_tolerance(c) {
                failures.push(format!(
                    "coin {}: centre ({:.2}, {:.2}) is {ec:.2} px from the truth ({:.2}, {:.2}), \
                     tolerance {:.2} (window {name})",
                    c.coin,
                    center[0],
                    center[1],
                    c.center_px[0],
                    c.center_px[1],
                    centre_tolerance(c)
                ));
            }
            if er.abs() > RADIUS_TOLERANCE_PX {
                failures.push(format!(
                    "coin {}: radius {radius:.2} vs truth {r:.2} (window {name})",
                    c.coin
                ));
            }
            if !(window[0]..=window[1]).contains(&radius) {
                failures.push(format!(
                    "coin {}: radius {radius:.2} outside the window [{:.2}, {:.2}]",
                    c.coin, window[0], window[1]
                ));
            }
        }
    }
    assert!(failures.is_empty(), "{}", failures.join("\n"));
}

/// What a found circle lies on.
#[derive(Debug, PartialEq)]
enum Hit {
    /// A kept coin (index into `circles`): centre within 3 px.
    Kept(usize),
    /// A coin rejected as not round: its rim is real, only too worn to be truth. Centre
    /// within 30% of its radius of the rough fit or of the hand-picked box's centre.
    Rejected,
    /// Nothing the photograph holds.
    Nothing,
}

const FIND_CENTRE_PX: f64 = 3.0;

fn what(t: &Truth, c: &Circle) -> Hit {
    if let Some(k) = t
        .circles
        .iter()
        .position(|k| dist(c.center, k.center_px) <= FIND_CENTRE_PX)
    {
        return Hit::Kept(k);
    }
    let near_rejected = t.rejected.iter().any(|k| {
        let b = k.bbox;
        let box_centre = [(b[0] + b[2] - 1.0) / 2.0, (b[1] + b[3] - 1.0) / 2.0];
        let reach = 0.3 * k.radius_px;
        dist(c.center, k.center_px) <= reach || dist(c.center, box_centre) <= reach
    });
    if near_rejected {
        Hit::Rejected
    } else {
        Hit::Nothing
    }
}

/// Top results that lie on no coin may be at most this many of the first 24 (as many as
/// the photograph has coins). Every coin, round or worn, has a strong circular rim against
/// a plain ground, and the ground holds no other circular edge in the radius range, so a
/// finder that ranks rims first fills its top 24 with coins. Three slots are allowed for
/// the worst-worn coins (0 and 20 are visibly oval or flattened; the rays of 14 coins fall
/// within 1 px of one circle less than 85% of the time) losing their place to something
/// else; a fourth would mean the ranking is putting noise above real rims.
const MAX_NOT_COINS_IN_TOP: usize = 3;

#[test]
fn find_circles_finds_every_round_coin() {
    let img = gray();
    let t = truth();
    // Coin radii run 18.4 to 31.6 px (kept and rejected); the range covers them with room.
    let radius = [16.0, 34.0];
    let max = 40;
    let found = find_circles(&img, radius, max).unwrap();
    assert!(
        found.len() <= max,
        "{} results for at most {max}",
        found.len()
    );

    let top = 24;
    let mut not_coins = 0;
    let mut rank_of = vec![None; t.circles.len()];
    eprintln!("rank   centre            r      score  on");
    for (n, c) in found.iter().enumerate() {
        assert!(
            c.radius >= radius[0] - 1e-9 && c.radius <= radius[1] + 1e-9,
            "result {n}: radius {:.2} outside [{}, {}]",
            c.radius,
            radius[0],
            radius[1]
        );
        let hit = what(&t, c);
        if n < top && hit == Hit::Nothing {
            not_coins += 1;
        }
        let on = match hit {
            Hit::Kept(k) => {
                if rank_of[k].is_none() {
                    rank_of[k] = Some(n);
                }
                let e = dist(c.center, t.circles[k].center_px);
                format!(
                    "coin {} (err {e:.2} px, dr {:+.2})",
                    t.circles[k].coin,
                    c.radius - t.circles[k].radius_px
                )
            }
            Hit::Rejected => "a worn coin".into(),
            Hit::Nothing => "NOTHING".into(),
        };
        eprintln!(
            "{n:4} ({:7.2},{:7.2}) {:5.2}  {:5.2}  {on}",
            c.center[0], c.center[1], c.radius, c.score
        );
    }
    for pair in found.windows(2) {
        assert!(pair[0].score >= pair[1].score, "results not best first");
        // centres at least radius[0] apart: checked over all pairs below
    }
    for (i, a) in found.iter().enumerate() {
        for b in &found[i + 1..] {
            assert!(
                dist(a.center, b.center) >= radius[0] - 1e-6,
                "two results {:.2} px apart",
                dist(a.center, b.center)
            );
        }
    }
    eprintln!(
        "{} results; of the top {top}, {not_coins} on no coin (bound {MAX_NOT_COINS_IN_TOP})",
        found.len()
    );

    let missed: Vec<usize> = t
        .circles
        .iter()
        .zip(&rank_of)
        .filter(|(_, r)| r.is_none())
        .map(|(c, _)| c.coin)
        .collect();
    assert!(
        missed.is_empty(),
        "round coins not found (centre within {FIND_CENTRE_PX} px): {missed:?}"
    );
    for (c, r) in t.circles.iter().zip(&rank_of) {
        let k = r.unwrap();
        let err = (found[k].radius - c.radius_px).abs();
        assert!(
            err <= 0.15 * c.radius_px,
            "coin {}: found with radius {:.2}, truth {:.2}",
            c.coin,
            found[k].radius,
            c.radius_px
        );
    }
    assert!(
        not_coins <= MAX_NOT_COINS_IN_TOP,
        "{not_coins} of the top {top} results lie on no coin (at most {MAX_NOT_COINS_IN_TOP})"
    );
}

/// No edge, no circle; nothing found in a blank image; bad input is an error, not a panic.
#[test]
fn blank_and_bad_images() {
    let blank = Mat::new_rows_cols_with_default(303, 384, CV_8UC1, Scalar::all(90.0)).unwrap();
    assert_eq!(
        refine_circle(&blank, [150.0, 150.0], [16.0, 24.0]).unwrap(),
        None,
        "a circle in a blank image"
    );
    assert!(find_circles(&blank, [16.0, 34.0], 10).unwrap().is_empty());

    let empty = Mat::default();
    assert!(find_circles(&empty, [16.0, 34.0], 10).is_err());
    assert!(refine_circle(&empty, [0.0, 0.0], [16.0, 24.0]).is_err());

    // Guesses and windows that make no sense: an answer or an error, never a panic, never a
    // circle outside the window asked for, and never a hang (a window wider than the image
    // must be refused or clamped, not searched radius by radius): a watchdog thread.
    let (done, finished) = std::sync::mpsc::channel();
    std::thread::spawn(move || {
        let img = gray();
        for (g, w) in [
            ([-1e9, 5.0], [16.0, 24.0]),
            ([f64::NAN, 100.0], [16.0, 24.0]),
            ([100.0, 100.0], [24.0, 16.0]),
            ([100.0, 100.0], [0.0, 0.0]),
            ([100.0, 100.0], [-5.0, 20.0]),
            ([100.0, 100.0], [f64::INFINITY, f64::INFINITY]),
            ([100.0, 100.0], [1e7, 2e7]),
        ] {
            if let Ok(Some(c)) = refine_circle(&img, g, w) {
                assert!(
                    c.radius >= w[0] && c.radius <= w[1] && c.center.iter().all(|v| v.is_finite()),
                    "guess {g:?} window {w:?} gave {c:?}"
                );
            }
        }
        for w in [[34.0, 16.0], [0.0, 0.0], [f64::NAN, 20.0], [1e7, 2e7]] {
            if let Ok(v) = find_circles(&img, w, 5) {
                assert!(v.len() <= 5, "window {w:?}: {} results", v.len());
            }
        }
        let _ = find_circles(&img, [16.0, 34.0], 0);
        let _ = done.send(());
    });
    match finished.recv_timeout(std::time::Duration::from_secs(120)) {
        Ok(()) => {}
        Err(std::sync::mpsc::RecvTimeoutError::Disconnected) => {
            panic!("a nonsense guess or window panicked or gave a circle outside it (above)")
        }
        Err(std::sync::mpsc::RecvTimeoutError::Timeout) => {
            panic!("a nonsense radius window ran for over 120 s (a hang)")
        }
    }
}
