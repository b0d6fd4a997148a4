//! Draws a varied scene onto the canvas, back to front: the bench, the housing and its well,
//! the rotor and hub, each bucket's body and hole, the tubes, the distractors, the glare.

use opencv::core::{Mat, Point, Scalar, CV_8UC1};
use opencv::imgproc;
use opencv::prelude::*;

use super::raster::*;
use super::scene::*;
use crate::machine::{Machine, MarkLook};
use crate::vision::{Context, VisionError};

/// Heights above the surface below, mm, for the shadows things cast.
const BODY_H: f64 = 3.0;
const CAP_H: f64 = 5.0;
const ROTOR_H: f64 = 12.0;
/// Sizes beyond these are clamped so that a strange scene cannot make a frame take forever.
const MAX_DISTRACTORS: usize = 64;
/// The darkening round a thing's foot where it stands on another (ambient occlusion).
const AO: f64 = 0.3;

struct Ctx {
    /// Towards the light.
    l: P,
    /// Where shadows fall per mm of height.
    sh: P,
    soft: f64,
    strength: f64,
    seed: u64,
    center: P,
    rotor_x: P,
    hr: f64,
}

impl Ctx {
    fn shadow_at(&self, height: f64) -> P {
        scale(self.sh, height)
    }
}

enum Brush {
    /// Turned about a centre (a rotor).
    Turned(P),
    /// Brushed along a direction.
    Along(P),
}

/// The brightness factor of a material's texture at `p`.
fn texture(m: &Material, p: P, brush: &Brush, seed: u64) -> f64 {
    let g = m.grain.clamp(0.0, 1.0);
    let t = match m.finish {
        Finish::Brushed => match brush {
            Brush::Turned(c) => {
                let r = len(sub(p, *c));
                0.55 * vnoise(r * 7.0, 0.5, seed)
                    + 0.25 * vnoise(r * 23.0, 3.5, seed + 1)
                    + 0.3 * fbm(p[0] * 0.15, p[1] * 0.15, seed + 2, 2)
            }
            Brush::Along(d) => {
                let a = p[0] * -d[1] + p[1] * d[0];
                let b = dot(p, *d);
                0.55 * vnoise(a * 8.0, b * 0.2, seed)
                    + 0.25 * vnoise(a * 25.0, b * 0.5, seed + 1)
                    + 0.3 * fbm(p[0] * 0.2, p[1] * 0.2, seed + 2, 2)
            }
        },
        Finish::Blasted => 0.5 * grain(p, 0.09, seed) + 0.5 * fbm(p[0], p[1], seed + 3, 2),
        Finish::Anodised => {
            0.6 * fbm(p[0] * 0.4, p[1] * 0.4, seed + 4, 3) + 0.4 * grain(p, 0.1, seed + 5)
        }
        Finish::Plastic => fbm(p[0] * 0.3, p[1] * 0.3, seed + 6, 2),
    };
    1.0 + g * t
}

/// A turned or brushed metal's anisotropic sheen: a bright band through the centre towards
/// and away from the light.
fn sheen(m: &Material, p: P, c: P, l: P) -> f64 {
    if m.finish != Finish::Brushed {
        return 1.0;
    }
    let d = sub(p, c);
    let r = len(d);
    if r < 1e-6 {
        return 1.0;
    }
    let cos = dot(d, l) / r;
    let band = (1.0 - cos * cos).max(0.0);
    1.0 + 0.35 * m.gloss * (-(band / 0.05)).exp() - 0.08 * m.gloss
}

fn shade_surface(m: &Material, p: P, brush: &Brush, seed: u64) -> Rgb {
    mul(m.rgb, texture(m, p, brush, seed))
}

pub fn draw(m: &Machine, s: &VariedScene, cv: &mut Canvas) -> Result<(), VisionError> {
    let ld = dir(s.light.light_deg);
    let ctx = Ctx {
        l: ld,
        sh: scale(ld, -s.light.shadow_mm.clamp(0.0, 5.0)),
        soft: s.light.shadow_soft_mm.clamp(0.0, 10.0),
        strength: s.light.shadow_strength.clamp(0.0, 1.0),
        seed: s.noise_seed,
        center: m.centrifuge.center,
        rotor_x: dir(m.centrifuge.yaw_deg + s.rotor_deg),
        hr: m.centrifuge.hole_radius.abs(),
    };
    bench(s, cv, &ctx);
    housing(s, cv, &ctx);
    well(m, s, cv, &ctx);
    rotor(m, s, cv, &ctx);
    hub(s, cv, &ctx);
    if let (Some(f), Some(at)) = (m.centrifuge.fiducial, m.fiducial_xy(s.rotor_deg)) {
        // The rotor's mark: a matte sticker or spot, flat on its face.
        let c = [at.x, at.y];
        let r = f.size.abs().clamp(0.2, 50.0);
        let rgb = match f.look {
            MarkLook::Dark => grey(0.01),
            MarkLook::Light => grey(0.75),
        };
        cv.paint(c, r + 1.0, |p| sd_circle(sub(p, c), r), |_, _| px(rgb, 0.1));
    }
    let poses = bucket_poses(m, s.rotor_deg);
    for &(c, x) in &poses {
        bucket(s, cv, &ctx, c, x);
    }
    for (i, &(c, _)) in poses.iter().enumerate() {
        if let Some(Some(t)) = s.tubes.get(i) {
            tube(t, cv, &ctx, c);
        }
    }
    for d in s.distractors.iter().take(MAX_DISTRACTORS) {
        distractor(d, cv, &ctx)?;
    }
    room_light(s, cv, &ctx);
    for g in s.light.glare.iter().take(MAX_DISTRACTORS) {
        let sig = g.radius_mm.abs().clamp(0.05, 60.0);
        let k = g.strength.clamp(0.0, 20.0);
        cv.add(g.center_mm, sig * 3.5, true, |p| {
            let d2 = dot(sub(p, g.center_mm), sub(p, g.center_mm));
            let a = k * (-d2 / (2.0 * sig * sig)).exp();
            [a, a * 0.98, a * 0.93]
        });
    }
    Ok(())
}

/// The room's uneven light: a broad lamp and a faint mottle, over everything.
fn room_light(s: &VariedScene, cv: &mut Canvas, ctx: &Ctx) {
    let l = &s.light;
    let lamp = add(ctx.center, l.lamp_mm);
    let spread = l.lamp_spread_mm.abs().clamp(1.0, 10_000.0);
    let k = l.lamp.clamp(0.0, 0.9);
    let seed = ctx.seed ^ 0x1A;
    let (w, h) = (cv.w as f64, cv.h as f64);
    let mid = cv.to_mm(w * 0.5, h * 0.5);
    let reach = len(sub(cv.to_mm(0.0, 0.0), mid)) + 2.0;
    cv.tint(mid, reach, |p, now| {
        let d2 = dot(sub(p, lamp), sub(p, lamp));
        let f = (1.0 - k + k * (-d2 / (2.0 * spread * spread)).exp())
            * (1.0 + 0.04 * vnoise(p[0] * 0.012, p[1] * 0.012, seed));
        mul(now, f)
    });
}

fn bench(s: &VariedScene, cv: &mut Canvas, ctx: &Ctx) {
    let b = &s.bench;
    let d = dir(b.angle_deg);
    let sc = b.scale_mm.abs().clamp(0.05, 100.0);
    let seed = ctx.seed ^ 0xBE4C;
    let pm = cv.px_mm;
    // The housing covers the bench inside its outline: no need to draw it there.
    let shape = housing_shape(&s.housing, ctx.center);
    let covered = move |p: P| shape(p) < -4.0 * pm;
    cv.fill(covered, |p| {
        let a = p[0] * -d[1] + p[1] * d[0];
        let u = dot(p, d);
        match b.kind {
            BenchKind::Laminate => {
                let mott = 1.0 + 0.05 * fbm(p[0] * 0.08, p[1] * 0.08, seed, 3);
                let fleck = grain(p, sc, seed + 1);
                let c = if fleck > 0.86 {
                    b.rgb2
                } else {
                    mul(b.rgb, 1.0 + 0.04 * fleck)
                };
                px(mul(c, mott), 0.25)
            }
            BenchKind::Wood => {
                let warp = 3.0 * fbm(a * 0.02, u * 0.004, seed, 3);
                let ring = 0.5 + 0.5 * ((a / sc + warp) * std::f64::consts::TAU).sin();
                let late = ring.powi(6) * (0.6 + 0.4 * vnoise(a * 0.3, u * 0.02, seed + 3));
                let fibre = 0.5 + 0.5 * vnoise(a * 4.0, u * 0.08, seed + 2);
                let t = (0.55 * late + 0.25 * fibre * fibre).clamp(0.0, 1.0);
                let tone = 1.0 + 0.08 * fbm(p[0] * 0.01, p[1] * 0.01, seed + 4, 2);
                px(mul(lerp(b.rgb, b.rgb2, t), tone), 0.3)
            }
            BenchKind::Steel => {
                let t = 1.0
                    + 0.07 * vnoise(a * 6.0, u * 0.1, seed)
                    + 0.04 * vnoise(a * 20.0, u * 0.3, seed + 1)
                    + 0.05 * fbm(p[0] * 0.03, p[1] * 0.03, seed + 2, 2);
                px(mul(b.rgb, t), 0.7)
            }
            BenchKind::Epoxy => {
                let t = 1.0 + 0.25 * fbm(p[0] * 0.1, p[1] * 0.1, seed, 3);
                let fleck = grain(p, sc, seed + 1);
                let c = if fleck > 0.93 { b.rgb2 } else { b.rgb };
                px(mul(c, t), 0.6)
            }
            BenchKind::Pad => {
                let fib = fbm(p[0] / sc, p[1] / sc, seed, 3);
                let quilt = (a / 6.0 * std::f64::consts::TAU).sin()
                    * (u / 6.0 * std::f64::consts::TAU).sin();
                px(mul(b.rgb, 1.0 + 0.08 * fib - 0.03 * quilt.abs()), 0.05)
            }
            BenchKind::CuttingMat => {
                let grid = |x: f64| {
                    let f = (x / sc).rem_euclid(1.0);
                    f.min(1.0 - f) * sc
                };
                let major = |x: f64| {
                    let f = (x / (sc * 5.0)).rem_euclid(1.0);
                    f.min(1.0 - f) * sc * 5.0
                };
                let line = smoothstep(0.06 + pm, 0.06, grid(a).min(grid(u)));
                let thick = smoothstep(0.15 + pm, 0.15, major(a).min(major(u)));
                let t = line.max(thick) * 0.45;
                let base = mul(b.rgb, 1.0 + 0.04 * fbm(p[0] * 0.2, p[1] * 0.2, seed, 2));
                px(lerp(base, b.rgb2, t), 0.2)
            }
        }
    });
}

/// The housing's outline about the rotor axis `c`.
fn housing_shape(h: &Housing, c: P) -> impl Fn(P) -> f64 + '_ {
    let outer = h.outer_mm.abs().clamp(1.0, 2000.0);
    move |p: P| -> f64 {
        let q = sub(p, c);
        match h.shape {
            HousingShape::Round => sd_circle(q, outer),
            HousingShape::Square { corner_mm } => sd_box(q, [outer, outer], corner_mm.abs()),
        }
    }
}

fn housing(s: &VariedScene, cv: &mut Canvas, ctx: &Ctx) {
    let h = &s.housing;
    let c = ctx.center;
    let outer = h.outer_mm.abs().clamp(1.0, 2000.0);
    let well = h.well_mm.abs().clamp(0.5, outer);
    let shape = housing_shape(h, c);
    let reach = outer * 1.45 + 20.0;
    // Its shadow on the bench.
    let o = ctx.shadow_at(h.height_mm.clamp(0.0, 50.0));
    cv.shadow(
        c,
        reach,
        |p| shape(sub(p, o)),
        ctx.soft * 2.5 + 1.0,
        ctx.strength * 0.9,
    );
    let top = |p: P| shape(p).max(-(len(sub(p, c)) - well));
    let mat = &h.material;
    let seed = ctx.seed ^ 0x4005;
    cv.paint(c, reach, top, |p, d| {
        let n = if d > -1.5 {
            normal(&top, p, 0.05)
        } else {
            [0.0, 0.0]
        };
        let r = len(sub(p, c));
        // A gentle rise to the lip, lit from the light's side.
        let lip = 1.0
            + 0.08
                * smoothstep(well + 6.0, well, r)
                * dot(scale(sub(c, p), 1.0 / r.max(1e-6)), ctx.l);
        let k = bevel(d, n, ctx.l, 1.5, 0.35) * lip;
        px(
            mul(shade_surface(mat, p, &Brush::Along([1.0, 0.0]), seed), k),
            mat.gloss,
        )
    });
    if let Some((rgb, w)) = h.gasket {
        let w = w.abs().clamp(0.1, 10.0);
        let ring = |p: P| {
            let r = len(sub(p, c));
            (r - (well + w)).max(well - r)
        };
        cv.paint(c, well + w + 1.0, ring, |p, d| {
            let n = normal(&ring, p, 0.05);
            let t = 1.0 + 0.15 * fbm(p[0] * 0.6, p[1] * 0.6, seed + 9, 2);
            px(mul(rgb, t * bevel(d, n, ctx.l, w * 0.5, 0.6)), 0.4)
        });
    }
}

/// The well: its floor far below, darker under the lip (drawn only where the rotor leaves
/// it in view).
fn well(m: &Machine, s: &VariedScene, cv: &mut Canvas, ctx: &Ctx) {
    let h = &s.housing;
    let c = ctx.center;
    let outer = h.outer_mm.abs().clamp(1.0, 2000.0);
    let well = h.well_mm.abs().clamp(0.5, outer);
    let seed = ctx.seed ^ 0x4005;
    let wr = h.well_rgb;
    let rotor = rotor_sdf(m, s, ctx);
    let hidden = 3.0 * cv.px_mm;
    cv.paint(
        c,
        well + 1.0,
        |p| len(sub(p, c)) - well,
        |p, _| {
            if rotor(p) < -hidden {
                return px(wr, 0.0);
            }
            let r = len(sub(p, c));
            let ao = 0.3 + 0.7 * smoothstep(well, well - 12.0, r);
            let t = 1.0 + 0.08 * fbm(p[0] * 0.1, p[1] * 0.1, seed + 11, 2);
            px(mul(wr, ao * t), 0.2)
        },
    );
}

/// The rotor's outline in the plane, as a distance field.
fn rotor_sdf<'a>(m: &'a Machine, s: &'a VariedScene, ctx: &'a Ctx) -> impl Fn(P) -> f64 + 'a {
    let r = s.rotor.radius_mm.abs().clamp(1.0, 1000.0);
    let pad = s.rotor.pad_mm.abs().clamp(0.0, r);
    let n = m.centrifuge.buckets.clamp(1, 64);
    let br = m.centrifuge.bucket_radius;
    let hub = s.hub.radius_mm.abs();
    let c = ctx.center;
    let x = ctx.rotor_x;
    let cut = body_sdf(s.body.kind, ctx.hr);
    let kind = s.rotor.kind;
    let arms: Vec<P> = (0..n).map(|i| dir(i as f64 * 360.0 / n as f64)).collect();
    let (lightening, cutouts, spokes) = match kind {
        RotorKind::Disc {
            lightening,
            cutouts,
        } => (lightening.min(64), cutouts, 0),
        RotorKind::Spoked { spokes, .. } => (0, false, spokes.clamp(1, 256)),
        RotorKind::Bar { .. } => (0, false, 0),
    };
    let light_holes: Vec<P> = (0..lightening)
        .map(|i| {
            scale(
                dir((i as f64 + 0.5) * 360.0 / lightening.max(1) as f64),
                br * 0.52,
            )
        })
        .collect();
    let spoke_dirs: Vec<P> = (0..spokes)
        .map(|i| dir(i as f64 * 360.0 / spokes.max(1) as f64))
        .collect();
    let lr = ctx.hr * 0.6;
    move |p: P| -> f64 {
        let q = local(p, c, x);
        match kind {
            RotorKind::Disc { .. } => {
                let mut d = sd_circle(q, r);
                for lc in &light_holes {
                    d = d.max(-sd_circle(sub(q, *lc), lr));
                }
                if cutouts {
                    for a in &arms {
                        let bq = local(q, scale(*a, br), *a);
                        d = d.max(-(cut(bq) - 0.9));
                    }
                }
                d
            }
            RotorKind::Bar {
                half_width_mm,
                round_ends,
            } => {
                let w = half_width_mm.abs().min(r);
                let mut d = sd_circle(q, hub * 1.7 + 1.0);
                for a in &arms {
                    let arm = if round_ends {
                        sd_segment(q, [0.0, 0.0], scale(*a, r - w), w)
                    } else {
                        sd_box(local(q, scale(*a, r * 0.5), *a), [r * 0.5, w], 0.6)
                    };
                    d = d.min(arm);
                }
                d
            }
            RotorKind::Spoked {
                spoke_mm, rim_mm, ..
            } => {
                let rim = rim_mm.abs().clamp(0.2, r);
                let mut d = (len(q) - (r - rim * 0.5)).abs() - rim * 0.5;
                d = d.min(sd_circle(q, hub * 1.5 + 1.0));
                for a in &spoke_dirs {
                    d = d.min(sd_segment(
                        q,
                        [0.0, 0.0],
                        scale(*a, r - rim * 0.5),
                        spoke_mm.abs() * 0.5,
                    ));
                }
                for a in &arms {
                    d = d.min(sd_circle(sub(q, scale(*a, br)), pad));
                }
                d
            }
        }
    }
}

/// A bucket body's outline in its own frame (x along the rotor's radius).
fn body_sdf(kind: BodyKind, hr: f64) -> impl Fn(P) -> f64 {
    let struts_dirs: Vec<P> = match kind {
        BodyKind::Frame {
            struts, strut_deg, ..
        } => {
            let k = struts.clamp(1, 16);
            (0..k)
                .map(|i| dir(strut_deg + i as f64 * 360.0 / k as f64))
                .collect()
        }
        _ => Vec::new(),
    };
    move |q: P| -> f64 {
        match kind {
            BodyKind::Round { radius_mm } => sd_circle(q, radius_mm.abs()),
            BodyKind::Rect { half_mm, corner_mm } => {
                sd_box(q, [half_mm[0].abs(), half_mm[1].abs()], corner_mm.abs())
            }
            BodyKind::Frame {
                square,
                half_mm,
                bar_mm,
                collar_mm,
                struts,
                ..
            } => {
                let half = half_mm.abs();
                let bar = bar_mm.abs().clamp(0.1, half);
                let mid = half - bar * 0.5;
                let outline = if square {
                    sd_box(q, [mid, mid], bar).abs() - bar * 0.5
                } else {
                    (len(q) - mid).abs() - bar * 0.5
                };
                let collar = sd_circle(q, hr + collar_mm.abs());
                let mut d = outline.min(collar);
                for a in struts_dirs.iter().take(struts.clamp(1, 16) as usize) {
                    d = d.min(sd_segment(q, scale(*a, hr), scale(*a, mid), bar * 0.4));
                }
                d
            }
            BodyKind::None => f64::INFINITY,
        }
    }
}

fn rotor(m: &Machine, s: &VariedScene, cv: &mut Canvas, ctx: &Ctx) {
    let sdf = rotor_sdf(m, s, ctx);
    let c = ctx.center;
    let reach = s.rotor.radius_mm.abs().clamp(1.0, 1000.0) + 2.0;
    let o = ctx.shadow_at(ROTOR_H);
    cv.shadow(
        add(c, o),
        reach,
        |p| sdf(sub(p, o)),
        ctx.soft * 3.0 + 1.5,
        (ctx.strength * 1.4).min(0.8),
    );
    let mat = &s.rotor.material;
    let bev = s.rotor.bevel_mm.abs().clamp(0.0, 5.0);
    let brush = Brush::Turned(c);
    let seed = ctx.seed ^ 0x4070;
    cv.paint(c, reach, &sdf, |p, d| {
        let k = if d > -bev {
            bevel(d, normal(&sdf, p, 0.05), ctx.l, bev, 0.5)
        } else {
            1.0
        };
        let rgb = mul(
            shade_surface(mat, p, &brush, seed),
            k * sheen(mat, p, c, ctx.l),
        );
        px(rgb, mat.gloss)
    });
}

fn hub(s: &VariedScene, cv: &mut Canvas, ctx: &Ctx) {
    let h = &s.hub;
    let c = ctx.center;
    let r = h.radius_mm.abs().clamp(0.3, 200.0);
    let mat = &h.material;
    let seed = ctx.seed ^ 0x4B;
    let disc = move |p: P| sd_circle(sub(p, c), r);
    match h.kind {
        HubKind::Screws {
            count,
            circle_mm,
            head_mm,
        } => {
            let o = ctx.shadow_at(1.5);
            cv.shadow(c, r + 3.0, |p| disc(sub(p, o)), ctx.soft, ctx.strength);
            cv.paint(c, r + 1.0, disc, |p, d| {
                let k = bevel(d, normal(&disc, p, 0.05), ctx.l, 0.8, 0.5);
                px(
                    mul(
                        shade_surface(mat, p, &Brush::Turned(c), seed),
                        k * sheen(mat, p, c, ctx.l),
                    ),
                    mat.gloss,
                )
            });
            for i in 0..count.min(16) {
                let a = dir(i as f64 * 360.0 / count.max(1) as f64);
                let sc = add(c, scale(unlocal(a, ctx.rotor_x), circle_mm));
                let screw_mat = Material {
                    rgb: grey(0.35),
                    finish: Finish::Blasted,
                    gloss: 0.6,
                    grain: 0.08,
                };
                screw(cv, ctx, sc, head_mm.abs(), ScrewHead::Hex, 0.0, &screw_mat);
            }
        }
        HubKind::Nut { across_mm } => {
            let a = (across_mm.abs() * 0.5).clamp(0.3, r);
            cv.paint(c, r + 1.0, disc, |p, d| {
                let k = bevel(d, normal(&disc, p, 0.05), ctx.l, 0.8, 0.5);
                px(
                    mul(shade_surface(mat, p, &Brush::Turned(c), seed), k),
                    mat.gloss,
                )
            });
            let x = ctx.rotor_x;
            let nut = move |p: P| sd_hexagon(local(p, c, x), a).max(sd_circle(sub(p, c), a * 1.1));
            let o = ctx.shadow_at(3.0);
            cv.shadow(c, a * 1.4 + 3.0, |p| nut(sub(p, o)), ctx.soft, ctx.strength);
            let steel = grey(0.4);
            cv.paint(c, a * 1.3, nut, |p, d| {
                let n = normal(&nut, p, 0.03);
                let rr = len(sub(p, c)) / a;
                // The chamfer ring of a nut's top face, then its bore.
                let face = 1.0 - 0.25 * smoothstep(0.85, 1.05, rr);
                let k = bevel(d, n, ctx.l, 0.7, 0.6) * face;
                let tex = 1.0 + 0.06 * grain(p, 0.09, seed + 3);
                px(mul(steel, k * tex), 0.7)
            });
            let stud = a * 0.55;
            cv.paint(
                c,
                stud + 1.0,
                |p| sd_circle(sub(p, c), stud),
                |p, d| {
                    let r = len(sub(p, c));
                    let thread = 0.75 + 0.25 * (r / 0.35 * std::f64::consts::TAU).cos();
                    let k = bevel(
                        d,
                        normal(&|q| sd_circle(sub(q, c), stud), p, 0.03),
                        ctx.l,
                        0.4,
                        0.5,
                    );
                    px(mul(grey(0.28), thread * k), 0.6)
                },
            );
        }
        HubKind::Knob { ridges } => {
            let rk = r * 1.15;
            let k = ridges.min(128) as f64;
            let x = ctx.rotor_x;
            let knob = move |p: P| {
                let q = local(p, c, x);
                let th = q[1].atan2(q[0]);
                let rip = if k > 0.0 {
                    0.25 * (0.5 + 0.5 * (k * th).cos())
                } else {
                    0.0
                };
                len(q) - rk + rip
            };
            let o = ctx.shadow_at(6.0);
            cv.shadow(
                c,
                rk + 8.0,
                |p| knob(sub(p, o)),
                ctx.soft * 1.5,
                ctx.strength * 1.2,
            );
            cv.paint(c, rk + 1.0, knob, |p, d| {
                let q = sub(p, c);
                let dome =
                    1.0 + 0.3 * dot(scale(q, 1.0 / rk), ctx.l) - 0.25 * (len(q) / rk).powi(2);
                let kk = bevel(d, normal(&knob, p, 0.03), ctx.l, 0.8, 0.4) * dome;
                px(
                    mul(shade_surface(mat, p, &Brush::Turned(c), seed), kk),
                    mat.gloss,
                )
            });
            // The knob's top catches a soft highlight.
            let hc = add(c, scale(ctx.l, rk * 0.45));
            let g = 0.06 * mat.gloss;
            cv.add(hc, rk, false, |p| {
                let d2 = dot(sub(p, hc), sub(p, hc));
                let w = (-d2 / (2.0 * (rk * 0.25).powi(2))).exp() * g;
                if len(sub(p, c)) < rk {
                    [w, w, w]
                } else {
                    [0.0; 3]
                }
            });
        }
    }
}

fn screw(cv: &mut Canvas, ctx: &Ctx, c: P, head: f64, kind: ScrewHead, angle: f64, mat: &Material) {
    let head = head.clamp(0.3, 20.0);
    let disc = move |p: P| sd_circle(sub(p, c), head);
    let o = ctx.shadow_at(1.2);
    cv.shadow(
        c,
        head + 3.0,
        |p| disc(sub(p, o)),
        ctx.soft * 0.6,
        ctx.strength,
    );
    let x = dir(angle);
    let seed = ctx.seed ^ 0x5C;
    cv.paint(c, head + 1.0, disc, |p, d| {
        let q = sub(p, c);
        let dome = 1.0 + 0.25 * dot(scale(q, 1.0 / head), ctx.l);
        let k = bevel(d, normal(&disc, p, 0.03), ctx.l, head * 0.35, 0.5) * dome;
        let lq = local(p, c, x);
        let recess = match kind {
            ScrewHead::Hex => sd_hexagon(lq, head * 0.42),
            ScrewHead::Phillips => sd_box(lq, [head * 0.62, head * 0.13], 0.05).min(sd_box(
                lq,
                [head * 0.13, head * 0.62],
                0.05,
            )),
        };
        let dark = smoothstep(0.1, -0.1, recess);
        let rgb = mul(
            shade_surface(mat, p, &Brush::Along(x), seed),
            k * (1.0 - 0.85 * dark),
        );
        px(rgb, mat.gloss * (1.0 - dark))
    });
}

fn bucket(s: &VariedScene, cv: &mut Canvas, ctx: &Ctx, c: P, x: P) {
    let hr = ctx.hr;
    let kind = s.body.kind;
    let sdf = body_sdf(kind, hr);
    let ext = kind.extent();
    let reach = ext[0].hypot(ext[1]).max(hr) + 4.0;
    let mat = &s.body.material;
    let seed = ctx.seed ^ 0xB0D7;
    if !matches!(kind, BodyKind::None) {
        if s.body.pins {
            for side in [-1.0, 1.0] {
                let a = add(c, unlocal([0.0, side * (ext[1] - 0.5)], x));
                let b = add(c, unlocal([0.0, side * (ext[1] + 2.2)], x));
                let pin = move |p: P| sd_segment(p, a, b, 1.0);
                cv.paint(c, reach, pin, |p, d| {
                    let k = bevel(d, normal(&pin, p, 0.03), ctx.l, 0.8, 0.6);
                    px(mul(grey(0.45), k), 0.8)
                });
            }
        }
        let o = ctx.shadow_at(BODY_H);
        cv.shadow(
            add(c, o),
            reach,
            |p| sdf(local(sub(p, o), c, x)),
            ctx.soft,
            ctx.strength,
        );
        cv.shadow(c, reach, |p| sdf(local(p, c, x)), 0.8, AO);
        let f = |p: P| sdf(local(p, c, x));
        cv.paint(c, reach, f, |p, d| {
            let k = bevel(d, normal(&f, p, 0.03), ctx.l, 0.7, 0.45);
            px(
                mul(shade_surface(mat, p, &Brush::Along(x), seed), k),
                mat.gloss,
            )
        });
    }
    // What the hole is cut into.
    let around = match kind {
        BodyKind::None => &s.rotor.material,
        _ => mat,
    };
    let surround = around.rgb;
    let hole = &s.hole;
    if let Some((w, gain)) = hole.chamfer {
        let rc = hr + w.abs().clamp(0.0, hr);
        let gain = gain.clamp(0.0, 3.0);
        cv.paint(
            c,
            rc + 1.0,
            |p| sd_circle(sub(p, c), rc),
            |p, _| {
                let q = sub(p, c);
                let r = len(q).max(1e-6);
                // The chamfer faces up and inwards: lit on the side away from the light.
                let k = gain * (1.0 + 0.35 * dot(scale(q, -1.0 / r), ctx.l));
                px(mul(surround, k), around.gloss)
            },
        );
    }
    let nadir = cv.lens;
    let height = cv.height;
    let depth = hole.depth_mm.abs().clamp(0.1, 200.0);
    let taper = hole.taper.clamp(0.0, 0.9 * hr / depth);
    let wall = hole.wall.clamp(0.0, 0.9);
    let fall = hole.falloff_mm.abs().clamp(0.1, 100.0);
    let floor = hole.floor.abs().min(luma(surround) * 0.4).min(0.2);
    cv.paint(
        c,
        hr + 1.0,
        |p| sd_circle(sub(p, c), hr),
        |p, _| {
            let q = sub(p, c);
            let sv = scale(sub(p, nadir), 1.0 / height);
            match cone_hit(q, sv, hr, taper, depth) {
                Some(z) => {
                    let hit = add(q, scale(sv, z));
                    let hl = len(hit).max(1e-6);
                    let facing = 1.0 + 0.4 * dot(scale(hit, -1.0 / hl), ctx.l);
                    px(mul(surround, wall * (-z / fall).exp() * facing), 0.1)
                }
                None => {
                    let fp = add(q, scale(sv, depth));
                    let t = 1.0 + 0.1 * fbm(fp[0] * 0.8, fp[1] * 0.8, ctx.seed + 77, 2);
                    px(grey(floor * t), 0.05)
                }
            }
        },
    );
}

/// The depth at which the ray through `q` (from the hole's axis on the plane, moving by `s`
/// per mm of depth) meets the hole's conical wall, if it does before the floor.
fn cone_hit(q: P, s: P, r: f64, taper: f64, depth: f64) -> Option<f64> {
    let a = dot(s, s) - taper * taper;
    let b = 2.0 * (dot(q, s) + r * taper);
    let c = dot(q, q) - r * r;
    if c >= 0.0 {
        return Some(0.0);
    }
    let mut best: Option<f64> = None;
    if a.abs() < 1e-12 {
        if b > 0.0 {
            best = Some(-c / b);
        }
    } else {
        let disc = b * b - 4.0 * a * c;
        if disc >= 0.0 {
            let sq = disc.sqrt();
            for z in [(-b - sq) / (2.0 * a), (-b + sq) / (2.0 * a)] {
                if z > 0.0 && best.is_none_or(|b| z < b) {
                    best = Some(z);
                }
            }
        }
    }
    best.filter(|&z| z < depth)
}

/// A cap's outline about its centre, in the plane's frame.
fn cap_sdf(t: &Tube, c: P) -> impl Fn(P) -> f64 + '_ {
    let r = t.cap_mm.abs().clamp(0.2, 50.0);
    move |p: P| -> f64 {
        let q = sub(p, c);
        match t.style {
            CapStyle::Flip {
                tab_deg,
                tab_len_mm,
                tab_w_mm,
                ..
            } => {
                let a = dir(tab_deg);
                let w = (tab_w_mm.abs() * 0.5).clamp(0.2, r);
                let tab = sd_box(
                    local(
                        p,
                        add(c, scale(a, r * 0.5 + tab_len_mm.abs().min(r) * 0.5)),
                        a,
                    ),
                    [r * 0.5 + tab_len_mm.abs().min(r) * 0.5, w],
                    w * 0.6,
                );
                sd_circle(q, r).min(tab)
            }
            CapStyle::Screw { ridges, .. } => {
                let th = q[1].atan2(q[0]);
                let k = ridges.min(200) as f64;
                len(q) - r + 0.12 * (0.5 + 0.5 * (k * th).cos())
            }
        }
    }
}

fn tube(t: &Tube, cv: &mut Canvas, ctx: &Ctx, c: P) {
    let r = t.cap_mm.abs().clamp(0.2, 50.0);
    let sdf = cap_sdf(t, c);
    let reach = r * 2.0 + 6.0;
    let alpha = t.opacity.clamp(0.0, 1.0);
    let o = ctx.shadow_at(CAP_H);
    cv.shadow(
        add(c, o),
        reach,
        |p| sdf(sub(p, o)),
        ctx.soft * 1.3,
        ctx.strength * if t.is_clear() { 0.5 } else { 1.0 },
    );
    cv.shadow(c, reach, &sdf, 0.7, AO);
    let seed = ctx.seed ^ 0xCA9;
    if t.is_clear() {
        // The tube's own wall, seen through the hole: a faint bright ring.
        let tw = ctx.hr * 0.9;
        cv.add(c, ctx.hr + 1.0, false, |p| {
            let d = len(sub(p, c)) - tw;
            let a = 0.05 * (-(d * d) / (2.0 * 0.12)).exp();
            [a, a, a]
        });
        if let Some(liq) = &t.liquid {
            let rm = (liq.meniscus * ctx.hr).clamp(0.1, ctx.hr);
            let st = liq.strength.clamp(0.0, 1.0);
            cv.paint(
                c,
                rm + 1.0,
                |p| sd_circle(sub(p, c), rm),
                |p, _| {
                    let d = len(sub(p, c)) - rm;
                    let ring = (-(d * d) / (2.0 * 0.09)).exp();
                    Px {
                        rgb: mul(liq.rgb, 0.12 + 0.35 * ring),
                        alpha: st * (0.35 + 0.65 * ring),
                        gloss: 0.8,
                    }
                },
            );
        }
    }
    // From here on the cap's top, `rise_mm` above the opening: drawn where the camera's rays
    // through it meet the plane, k times as far from the lens's foot and k times as big.
    let k = cv.height / (cv.height - t.rise_mm.clamp(0.0, 0.5 * cv.height)).max(1e-3);
    let c = add(cv.lens, scale(sub(c, cv.lens), k));
    let top = Tube {
        cap_mm: t.cap_mm * k,
        style: match t.style {
            CapStyle::Flip {
                tab_deg,
                tab_len_mm,
                tab_w_mm,
                ring,
            } => CapStyle::Flip {
                tab_deg,
                tab_len_mm: tab_len_mm * k,
                tab_w_mm: tab_w_mm * k,
                ring,
            },
            screw => screw,
        },
        ..t.clone()
    };
    let t = &top;
    let r = t.cap_mm.abs().clamp(0.2, 50.0);
    let sdf = cap_sdf(t, c);
    cv.paint(c, reach, &sdf, |p, d| {
        let q = sub(p, c);
        let rr = len(q) / r;
        let n = normal(&sdf, p, 0.03);
        let dome = 1.0 + 0.1 * dot(scale(q, 1.0 / r), ctx.l);
        let mut k = bevel(d, n, ctx.l, 0.6, 0.5) * dome;
        match t.style {
            CapStyle::Flip { ring, .. } => {
                if rr > 1.0 {
                    k *= 0.9; // the tab lies a little lower
                } else {
                    let g = (rr - ring).abs() * r;
                    k *= 1.0 - 0.3 * smoothstep(0.35, 0.0, g);
                    if rr < ring {
                        k *= 0.94;
                    }
                }
            }
            CapStyle::Screw { ridges, skirt } => {
                if rr > 1.0 - skirt {
                    let th = q[1].atan2(q[0]);
                    k *= 0.82 + 0.3 * (0.5 + 0.5 * (ridges.min(200) as f64 * th).cos());
                }
            }
        }
        let tex = 1.0 + 0.03 * fbm(p[0] * 0.5, p[1] * 0.5, seed, 2);
        Px {
            rgb: mul(t.rgb, k * tex),
            alpha,
            gloss: t.gloss,
        }
    });
    // Highlights a glossy cap shows whatever the light: its rim (bright on clear tubes), and
    // a soft sheen off centre on the light's side.
    let rim = if t.is_clear() { 0.45 } else { 0.06 * t.gloss };
    let l = ctx.l;
    cv.add(c, r + 1.5, false, |p| {
        let q = sub(p, c);
        let rq = len(q).max(1e-6);
        let d = rq - r * 0.9;
        let facing = dot(scale(q, 1.0 / rq), l);
        let arc = (0.25 + 0.75 * facing.max(0.0).powi(2)) + 0.4 * (-facing).max(0.0).powi(3);
        let a = rim * arc * (-(d * d) / (2.0 * 0.04)).exp();
        [a, a, a]
    });
    let hc = add(c, scale(l, r * 0.55));
    let g = 0.05 * t.gloss;
    cv.add(hc, r, false, |p| {
        let d2 = dot(sub(p, hc), sub(p, hc));
        let a = g * (-d2 / (2.0 * (r * 0.18).powi(2))).exp();
        if sdf(p) < 0.0 {
            [a, a, a]
        } else {
            [0.0; 3]
        }
    });
}

fn distractor(d: &Distractor, cv: &mut Canvas, ctx: &Ctx) -> Result<(), VisionError> {
    let seed = ctx.seed ^ 0xD15;
    match d {
        Distractor::Screw {
            center_mm,
            head_mm,
            head,
            angle_deg,
            material,
        } => screw(cv, ctx, *center_mm, *head_mm, *head, *angle_deg, material),
        Distractor::Label {
            center_mm,
            half_mm,
            angle_deg,
            paper,
            ink,
            lines,
            handwritten,
        } => {
            let half = [
                half_mm[0].abs().clamp(0.5, 60.0),
                half_mm[1].abs().clamp(0.5, 60.0),
            ];
            let mask = text_mask(half, lines, *handwritten)?;
            let x = dir(*angle_deg);
            let c = *center_mm;
            let shape = move |p: P| sd_box(local(p, c, x), half, 0.6);
            let o = ctx.shadow_at(0.3);
            cv.shadow(
                c,
                len(half) + 2.0,
                |p| shape(sub(p, o)),
                ctx.soft * 0.4,
                ctx.strength * 0.6,
            );
            cv.paint(c, len(half) + 1.0, shape, |p, _| {
                let q = local(p, c, x);
                let inkiness =
                    mask.sample([(q[0] + half[0]) * MASK_PX_MM, (q[1] + half[1]) * MASK_PX_MM]);
                let t = 1.0 + 0.03 * fbm(p[0] * 0.7, p[1] * 0.7, seed, 2);
                px(mul(lerp(*paper, *ink, inkiness), t), 0.3 * (1.0 - inkiness))
            });
        }
        Distractor::Tape {
            center_mm,
            half_mm,
            angle_deg,
            rgb,
            opacity,
            gloss,
        } => {
            let half = [
                half_mm[0].abs().clamp(0.5, 200.0),
                half_mm[1].abs().clamp(0.5, 60.0),
            ];
            let x = dir(*angle_deg);
            let c = *center_mm;
            let s = seed.wrapping_add(c[0].to_bits());
            let shape = move |p: P| {
                let q = local(p, c, x);
                // Torn ends.
                let torn = 0.6 * vnoise(q[1] * 2.5, q[0].signum() * 5.0, s);
                sd_box([q[0].abs() + torn, q[1]], half, 0.0)
            };
            let reach = len(half) + 2.0;
            let a = opacity.clamp(0.0, 1.0);
            cv.shadow(
                c,
                reach,
                |p| shape(sub(p, ctx.shadow_at(0.2))),
                ctx.soft * 0.3,
                ctx.strength * 0.4 * a,
            );
            cv.paint(c, reach, shape, |p, dd| {
                let edge = smoothstep(-0.4, 0.0, dd);
                let t =
                    1.0 + 0.05 * fbm(p[0] * 0.6, p[1] * 0.6, s + 1, 2) + 0.25 * edge * (1.0 - a);
                Px {
                    rgb: mul(*rgb, t),
                    alpha: a + (1.0 - a) * 0.3 * edge,
                    gloss: *gloss,
                }
            });
        }
        Distractor::Smudge {
            center_mm,
            half_mm,
            angle_deg,
            ridge_mm,
            strength,
        } => {
            let half = [
                half_mm[0].abs().clamp(0.5, 40.0),
                half_mm[1].abs().clamp(0.5, 40.0),
            ];
            let x = dir(*angle_deg);
            let c = *center_mm;
            let k = strength.clamp(0.0, 1.0);
            let ridge = ridge_mm.abs();
            cv.tint(c, len(half) + 1.0, |p, now| {
                let q = local(p, c, x);
                let e = (q[0] / half[0]).hypot(q[1] / half[1]);
                if e >= 1.0 {
                    return now;
                }
                let fall = smoothstep(1.0, 0.55, e);
                let pat = if ridge > 0.05 {
                    let ph = e * half[0].min(half[1]) / ridge
                        + 1.2 * fbm(p[0] * 0.3, p[1] * 0.3, seed + 5, 2);
                    0.5 + 0.5 * (ph * std::f64::consts::TAU).sin()
                } else {
                    0.6 + 0.4 * fbm(p[0] * 0.4, p[1] * 0.4, seed + 6, 3)
                };
                let t = k * fall * pat;
                let haze = luma(now) * 0.75 + 0.06;
                lerp(now, [haze, haze, haze * 1.02], t)
            });
        }
        Distractor::Washer {
            center_mm,
            outer_mm,
            inner_mm,
            material,
        } => {
            let c = *center_mm;
            let ro = outer_mm.abs().clamp(0.3, 40.0);
            let ri = inner_mm.abs().clamp(0.0, ro * 0.95);
            let ring = move |p: P| {
                let r = len(sub(p, c));
                (r - ro).max(ri - r)
            };
            let o = ctx.shadow_at(0.8);
            cv.shadow(
                c,
                ro + 3.0,
                |p| ring(sub(p, o)),
                ctx.soft * 0.5,
                ctx.strength,
            );
            cv.paint(c, ro + 1.0, ring, |p, dd| {
                let k = bevel(dd, normal(&ring, p, 0.03), ctx.l, 0.5, 0.5);
                px(
                    mul(
                        shade_surface(material, p, &Brush::Turned(c), seed),
                        k * sheen(material, p, c, ctx.l),
                    ),
                    material.gloss,
                )
            });
        }
        Distractor::Cap {
            center_mm,
            radius_mm,
            rgb,
            tab_deg,
        } => {
            let c = *center_mm;
            let r = radius_mm.abs().clamp(0.3, 30.0);
            let t = dir(*tab_deg);
            let shape = move |p: P| {
                let q = sub(p, c);
                sd_circle(q, r).min(sd_segment(q, [0.0, 0.0], scale(t, r + 2.5), 1.5))
            };
            let o = ctx.shadow_at(3.0);
            cv.shadow(c, r + 8.0, |p| shape(sub(p, o)), ctx.soft, ctx.strength);
            cv.paint(c, r + 5.0, shape, |p, dd| {
                let q = sub(p, c);
                let rr = len(q) / r;
                // Lying open side up: the skirt's rim, the dark inside, the plug ring.
                let mut k = bevel(dd, normal(&shape, p, 0.03), ctx.l, 0.5, 0.5);
                if rr < 0.85 {
                    k *= 0.55 + 0.2 * dot(scale(q, 1.0 / r), ctx.l);
                    if (rr - 0.55).abs() < 0.08 {
                        k *= 1.35;
                    }
                }
                px(mul(*rgb, k), 0.5)
            });
        }
    }
    Ok(())
}

const MASK_PX_MM: f64 = 8.0;

struct Mask {
    w: usize,
    h: usize,
    data: Vec<u8>,
}

impl Mask {
    /// Bilinear sample, 0..1.
    fn sample(&self, at: P) -> f64 {
        let (x, y) = (at[0] - 0.5, at[1] - 0.5);
        if !(x > -1.0 && y > -1.0 && x < self.w as f64 && y < self.h as f64) {
            return 0.0;
        }
        let (x0, y0) = (x.floor(), y.floor());
        let (tx, ty) = (x - x0, y - y0);
        let get = |i: f64, j: f64| -> f64 {
            if i < 0.0 || j < 0.0 || i >= self.w as f64 || j >= self.h as f64 {
                0.0
            } else {
                self.data[j as usize * self.w + i as usize] as f64 / 255.0
            }
        };
        let a = get(x0, y0) + (get(x0 + 1.0, y0) - get(x0, y0)) * tx;
        let b = get(x0, y0 + 1.0) + (get(x0 + 1.0, y0 + 1.0) - get(x0, y0 + 1.0)) * tx;
        a + (b - a) * ty
    }
}

/// The label's text, drawn with OpenCV's Hershey fonts at `MASK_PX_MM`.
fn text_mask(half: P, lines: &[String], handwritten: bool) -> Result<Mask, VisionError> {
    let w = ((half[0] * 2.0 * MASK_PX_MM).round() as i32).clamp(4, 1024);
    let h = ((half[1] * 2.0 * MASK_PX_MM).round() as i32).clamp(4, 1024);
    let mut img = Mat::new_rows_cols_with_default(h, w, CV_8UC1, Scalar::all(0.0))
        .during("making a label")?;
    let font = if handwritten {
        imgproc::FONT_HERSHEY_SCRIPT_SIMPLEX
    } else {
        imgproc::FONT_HERSHEY_SIMPLEX
    };
    let lines: Vec<&str> = lines
        .iter()
        .take(6)
        .map(|l| {
            let end = l.char_indices().nth(40).map_or(l.len(), |(i, _)| i);
            &l[..end]
        })
        .filter(|l| !l.trim().is_empty())
        .collect();
    if !lines.is_empty() {
        let row = h as f64 / lines.len() as f64;
        for (i, line) in lines.iter().enumerate() {
            let mut base = 0;
            let size = imgproc::get_text_size(line, font, 1.0, 2, &mut base)
                .during("measuring label text")?;
            let sc = (w as f64 * 0.88 / size.width.max(1) as f64)
                .min(row * 0.62 / size.height.max(1) as f64)
                .clamp(0.05, 20.0);
            let thick = ((sc * 2.0).round() as i32).clamp(1, 8);
            let tw = size.width as f64 * sc;
            let org = Point::new(
                ((w as f64 - tw) * 0.5).round() as i32,
                (row * (i as f64 + 0.5) + size.height as f64 * sc * 0.5).round() as i32,
            );
            imgproc::put_text(
                &mut img,
                line,
                org,
                font,
                sc,
                Scalar::all(255.0),
                thick,
                imgproc::LINE_AA,
                false,
            )
            .during("writing label text")?;
        }
    }
    let data = img.data_bytes().during("reading a label")?.to_vec();
    Ok(Mask {
        w: w as usize,
        h: h as usize,
        data,
    })
}
