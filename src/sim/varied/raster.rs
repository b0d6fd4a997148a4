//! The varied renderer's canvas: a linear-light RGB buffer (with a gloss channel for glare)
//! over the bucket-opening plane, painted shape by shape with coverage taken from each
//! shape's signed distance, so every edge is anti-aliased and a circle's centre stays exact.
//! Also the signed-distance primitives, value noise and colour helpers the scene draws with.

/// A point or vector on the bucket-opening plane, gantry mm.
pub type P = [f64; 2];
/// Linear-light RGB (R, G, B), 0..1 for reflectances.
pub type Rgb = [f64; 3];

/// What a shape puts down at one pixel.
#[derive(Debug, Clone, Copy)]
pub struct Px {
    pub rgb: Rgb,
    /// Opacity of the material (1: opaque); multiplied by the edge coverage.
    pub alpha: f64,
    /// How glossy the surface is for glare, 0..1.
    pub gloss: f64,
}

pub fn px(rgb: Rgb, gloss: f64) -> Px {
    Px {
        rgb,
        alpha: 1.0,
        gloss,
    }
}

/// The frame under construction and the projection from plane to pixels.
pub struct Canvas {
    pub w: usize,
    pub h: usize,
    pub rgb: Vec<[f32; 3]>,
    pub gloss: Vec<f32>,
    /// Where the lens really is over the plane, gantry mm.
    pub lens: P,
    /// The lens's true height over the plane, mm.
    pub height: f64,
    pub fx: f64,
    pub fy: f64,
    pub cx: f64,
    pub cy: f64,
    /// The size of a pixel on the plane, mm.
    pub px_mm: f64,
}

impl Canvas {
    pub fn new(w: usize, h: usize, lens: P, height: f64, f: [f64; 4]) -> Canvas {
        let [fx, fy, cx, cy] = f;
        Canvas {
            w,
            h,
            rgb: vec![[0.0; 3]; w * h],
            gloss: vec![0.0; w * h],
            lens,
            height,
            fx,
            fy,
            cx,
            cy,
            px_mm: 0.5 * (height / fx + height / fy),
        }
    }

    /// The pinhole: a plane point to image coordinates (pixel centres at integers).
    pub fn to_px(&self, p: P) -> P {
        [
            self.cx + self.fx * (p[0] - self.lens[0]) / self.height,
            self.cy + self.fy * (p[1] - self.lens[1]) / self.height,
        ]
    }

    pub fn to_mm(&self, u: f64, v: f64) -> P {
        [
            self.lens[0] + (u - self.cx) * self.height / self.fx,
            self.lens[1] + (v - self.cy) * self.height / self.fy,
        ]
    }

    /// The pixels a disc of `radius` mm around `c` touches, as half-open ranges; `None` when
    /// it is off the frame.
    fn span(&self, c: P, radius: f64) -> Option<(usize, usize, usize, usize)> {
        let a = self.to_px([c[0] - radius, c[1] - radius]);
        let b = self.to_px([c[0] + radius, c[1] + radius]);
        let (u0, u1) = (a[0].min(b[0]).floor() - 1.0, a[0].max(b[0]).ceil() + 2.0);
        let (v0, v1) = (a[1].min(b[1]).floor() - 1.0, a[1].max(b[1]).ceil() + 2.0);
        if !(u0.is_finite() && u1.is_finite() && v0.is_finite() && v1.is_finite()) {
            return None;
        }
        let clamp = |x: f64, n: usize| x.clamp(0.0, n as f64) as usize;
        let (u0, u1) = (clamp(u0, self.w), clamp(u1, self.w));
        let (v0, v1) = (clamp(v0, self.h), clamp(v1, self.h));
        (u0 < u1 && v0 < v1).then_some((u0, u1, v0, v1))
    }

    fn visit(&mut self, c: P, radius: f64, mut f: impl FnMut(&mut Canvas, usize, P)) {
        let Some((u0, u1, v0, v1)) = self.span(c, radius) else {
            return;
        };
        for v in v0..v1 {
            for u in u0..u1 {
                let p = self.to_mm(u as f64, v as f64);
                f(self, v * self.w + u, p);
            }
        }
    }

    /// Paints a shape inside the disc (`c`, `radius`): `sdf` is its signed distance (mm,
    /// negative inside) and `shade` its material at a point, given that distance.
    pub fn paint(
        &mut self,
        c: P,
        radius: f64,
        sdf: impl Fn(P) -> f64,
        shade: impl Fn(P, f64) -> Px,
    ) {
        let pm = self.px_mm;
        self.visit(c, radius, |cv, i, p| {
            let d = sdf(p);
            let cover = (0.5 - d / pm).clamp(0.0, 1.0);
            if cover <= 0.0 {
                return;
            }
            let s = shade(p, d);
            let a = (cover * s.alpha).clamp(0.0, 1.0) as f32;
            for (d, s) in cv.rgb[i].iter_mut().zip(s.rgb) {
                *d += (s as f32 - *d) * a;
            }
            cv.gloss[i] += (s.gloss as f32 - cv.gloss[i]) * a;
        });
    }

    /// Darkens by a soft shadow of a shape: `sdf` already shifted to where the shadow falls.
    pub fn shadow(&mut self, c: P, radius: f64, sdf: impl Fn(P) -> f64, soft: f64, strength: f64) {
        let soft = soft.max(self.px_mm);
        self.visit(c, radius, |cv, i, p| {
            let d = sdf(p);
            let t = smoothstep(soft, -soft, d) * strength.clamp(0.0, 1.0);
            if t > 0.0 {
                let k = (1.0 - t) as f32;
                let dst = &mut cv.rgb[i];
                for x in dst.iter_mut() {
                    *x *= k;
                }
            }
        });
    }

    /// Adds light (a highlight), weighted by `f` at a point (RGB to add, and whether it
    /// scales with the surface's gloss).
    pub fn add(&mut self, c: P, radius: f64, by_gloss: bool, f: impl Fn(P) -> Rgb) {
        self.visit(c, radius, |cv, i, p| {
            let a = f(p);
            let g = if by_gloss { cv.gloss[i] } else { 1.0 };
            let dst = &mut cv.rgb[i];
            for k in 0..3 {
                dst[k] += a[k] as f32 * g;
            }
        });
    }

    /// Multiplies what is there by `f` at a point (a smudge's haze, a shading).
    pub fn tint(&mut self, c: P, radius: f64, f: impl Fn(P, Rgb) -> Rgb) {
        self.visit(c, radius, |cv, i, p| {
            let dst = &mut cv.rgb[i];
            let now = [dst[0] as f64, dst[1] as f64, dst[2] as f64];
            let n = f(p, now);
            *dst = [n[0] as f32, n[1] as f32, n[2] as f32];
        });
    }

    /// Paints every pixel of the frame where `skip` is false (what will be covered anyway).
    pub fn fill(&mut self, skip: impl Fn(P) -> bool, f: impl Fn(P) -> Px) {
        for v in 0..self.h {
            for u in 0..self.w {
                let p = self.to_mm(u as f64, v as f64);
                if skip(p) {
                    continue;
                }
                let s = f(p);
                let i = v * self.w + u;
                self.rgb[i] = [s.rgb[0] as f32, s.rgb[1] as f32, s.rgb[2] as f32];
                self.gloss[i] = s.gloss as f32;
            }
        }
    }
}

// ---- geometry --------------------------------------------------------------------------

pub fn sub(a: P, b: P) -> P {
    [a[0] - b[0], a[1] - b[1]]
}

pub fn add(a: P, b: P) -> P {
    [a[0] + b[0], a[1] + b[1]]
}

pub fn scale(a: P, k: f64) -> P {
    [a[0] * k, a[1] * k]
}

pub fn dot(a: P, b: P) -> f64 {
    a[0] * b[0] + a[1] * b[1]
}

pub fn len(a: P) -> f64 {
    (a[0] * a[0] + a[1] * a[1]).sqrt()
}

pub fn dir(deg: f64) -> P {
    let r = deg.to_radians();
    [r.cos(), r.sin()]
}

/// `p` in a frame at `o` whose x axis points along `x` (a unit vector).
pub fn local(p: P, o: P, x: P) -> P {
    let d = sub(p, o);
    [d[0] * x[0] + d[1] * x[1], -d[0] * x[1] + d[1] * x[0]]
}

/// A local direction back to the plane's frame.
pub fn unlocal(q: P, x: P) -> P {
    [q[0] * x[0] - q[1] * x[1], q[0] * x[1] + q[1] * x[0]]
}

pub fn sd_circle(q: P, r: f64) -> f64 {
    len(q) - r
}

/// A box of half extents `b` with corners rounded by `r`.
pub fn sd_box(q: P, b: P, r: f64) -> f64 {
    let r = r.clamp(0.0, b[0].min(b[1]).max(0.0));
    let dx = q[0].abs() - b[0] + r;
    let dy = q[1].abs() - b[1] + r;
    len([dx.max(0.0), dy.max(0.0)]) + dx.max(dy).min(0.0) - r
}

/// A capsule from `a` to `b` of radius `r`.
pub fn sd_segment(q: P, a: P, b: P, r: f64) -> f64 {
    let pa = sub(q, a);
    let ba = sub(b, a);
    let l2 = dot(ba, ba);
    let t = if l2 > 0.0 {
        (dot(pa, ba) / l2).clamp(0.0, 1.0)
    } else {
        0.0
    };
    len(sub(pa, scale(ba, t))) - r
}

/// A regular hexagon with flat sides `r` from its centre (across flats 2r).
pub fn sd_hexagon(q: P, r: f64) -> f64 {
    let k = [-0.866_025_403_784_438_6, 0.5];
    let mut p = [q[0].abs(), q[1].abs()];
    let m = 2.0 * dot(k, p).min(0.0);
    p = [p[0] - m * k[0], p[1] - m * k[1]];
    let lim = 0.577_350_269_189_625_8 * r;
    p = [p[0] - p[0].clamp(-lim, lim), p[1] - r];
    len(p) * p[1].signum()
}

/// Outward unit normal of a distance field, by central differences.
pub fn normal(sdf: &impl Fn(P) -> f64, p: P, e: f64) -> P {
    let gx = sdf([p[0] + e, p[1]]) - sdf([p[0] - e, p[1]]);
    let gy = sdf([p[0], p[1] + e]) - sdf([p[0], p[1] - e]);
    let l = (gx * gx + gy * gy).sqrt();
    if l > 0.0 {
        [gx / l, gy / l]
    } else {
        [0.0, 0.0]
    }
}

pub fn smoothstep(e0: f64, e1: f64, x: f64) -> f64 {
    if e0 == e1 {
        return if x < e0 { 0.0 } else { 1.0 };
    }
    let t = ((x - e0) / (e1 - e0)).clamp(0.0, 1.0);
    t * t * (3.0 - 2.0 * t)
}

/// Light on a rounded edge: `d` the distance inside (negative), `n` the outward normal, `l`
/// the direction towards the light. Edges facing the light brighten, the others darken.
pub fn bevel(d: f64, n: P, l: P, width: f64, strength: f64) -> f64 {
    if width <= 0.0 || d < -width {
        return 1.0;
    }
    let t = (1.0 + d / width).clamp(0.0, 1.0);
    let t = t * t;
    1.0 + strength * t * dot(n, l) - 0.25 * strength.abs() * t
}

// ---- noise -----------------------------------------------------------------------------

pub fn mix64(mut z: u64) -> u64 {
    z = z.wrapping_add(0x9E37_79B9_7F4A_7C15);
    z = (z ^ (z >> 30)).wrapping_mul(0xBF58_476D_1CE4_E5B9);
    z = (z ^ (z >> 27)).wrapping_mul(0x94D0_49BB_1331_11EB);
    z ^ (z >> 31)
}

fn lattice(ix: i64, iy: i64, seed: u64) -> f64 {
    let h = mix64(
        (ix as u64).wrapping_mul(0x9E37_79B9_7F4A_7C15)
            ^ (iy as u64).wrapping_mul(0xC2B2_AE3D_27D4_EB4F)
            ^ seed,
    );
    (h >> 11) as f64 / (1u64 << 53) as f64 * 2.0 - 1.0
}

/// `x.floor()` as an integer, without a libm call (saturating far out, 0 for NaN).
fn ifloor(x: f64) -> i64 {
    let i = x as i64;
    if (i as f64) > x {
        i - 1
    } else {
        i
    }
}

/// Smooth value noise in -1..1 with unit lattice spacing.
pub fn vnoise(x: f64, y: f64, seed: u64) -> f64 {
    let (ix, iy) = (ifloor(x), ifloor(y));
    let (fx, fy) = (ix as f64, iy as f64);
    let (tx, ty) = (x - fx, y - fy);
    let sx = tx * tx * (3.0 - 2.0 * tx);
    let sy = ty * ty * (3.0 - 2.0 * ty);
    let a = lattice(ix, iy, seed);
    let b = lattice(ix + 1, iy, seed);
    let c = lattice(ix, iy + 1, seed);
    let d = lattice(ix + 1, iy + 1, seed);
    let top = a + (b - a) * sx;
    let bot = c + (d - c) * sx;
    top + (bot - top) * sy
}

/// Fractal value noise, about -1..1.
pub fn fbm(x: f64, y: f64, seed: u64, octaves: u32) -> f64 {
    let (mut s, mut amp, mut f, mut norm) = (0.0, 1.0, 1.0, 0.0);
    for o in 0..octaves {
        s += amp * vnoise(x * f, y * f, seed.wrapping_add(o as u64 * 7919));
        norm += amp;
        amp *= 0.5;
        f *= 2.03;
    }
    s / norm.max(1e-9)
}

/// A per-pixel hash in -1..1 (fine grain that does not interpolate).
pub fn grain(p: P, cell: f64, seed: u64) -> f64 {
    let cell = cell.max(1e-6);
    lattice(ifloor(p[0] / cell), ifloor(p[1] / cell), seed)
}

/// A cheap, nearly Gaussian number (mean 0, variance 1) from a hash: the sum of four
/// 16-bit uniforms, rescaled.
pub fn gauss_hash(h: u64) -> f64 {
    let s = (h & 0xFFFF) + ((h >> 16) & 0xFFFF) + ((h >> 32) & 0xFFFF) + (h >> 48);
    (s as f64 / 65535.0 - 2.0) * 1.732_050_807_568_877_2
}

// ---- colour ----------------------------------------------------------------------------

pub fn srgb_to_linear(c: f64) -> f64 {
    if c <= 0.04045 {
        c / 12.92
    } else {
        ((c + 0.055) / 1.055).powf(2.4)
    }
}

pub fn linear_to_srgb(c: f64) -> f64 {
    let c = c.max(0.0);
    if c <= 0.003_130_8 {
        c * 12.92
    } else {
        1.055 * c.powf(1.0 / 2.4) - 0.055
    }
}

/// HSV (hue in degrees) to linear RGB.
pub fn hsv(h: f64, s: f64, v: f64) -> Rgb {
    let h = h.rem_euclid(360.0) / 60.0;
    let c = v * s;
    let x = c * (1.0 - (h % 2.0 - 1.0).abs());
    let (r, g, b) = match h as u32 {
        0 => (c, x, 0.0),
        1 => (x, c, 0.0),
        2 => (0.0, c, x),
        3 => (0.0, x, c),
        4 => (x, 0.0, c),
        _ => (c, 0.0, x),
    };
    let m = v - c;
    [
        srgb_to_linear(r + m),
        srgb_to_linear(g + m),
        srgb_to_linear(b + m),
    ]
}

pub fn grey(v: f64) -> Rgb {
    [v, v, v]
}

pub fn mul(c: Rgb, k: f64) -> Rgb {
    [c[0] * k, c[1] * k, c[2] * k]
}

pub fn lerp(a: Rgb, b: Rgb, t: f64) -> Rgb {
    [
        a[0] + (b[0] - a[0]) * t,
        a[1] + (b[1] - a[1]) * t,
        a[2] + (b[2] - a[2]) * t,
    ]
}

pub fn luma(c: Rgb) -> f64 {
    0.2126 * c[0] + 0.7152 * c[1] + 0.0722 * c[2]
}
