//! The bench camera as a pinhole looking straight down on the bucket plane. Image axes are
//! aligned with the gantry's (+u along +X, +v along +Y); a point on the bucket plane at
//! gantry (x, y) images at u = cx + fx·(x − x_lens)/h, v = cy + fy·(y − y_lens)/h, where h is
//! the lens height above the plane. Lens distortion is applied by the calibrated path only.

use nalgebra::{Matrix3, Point2, Vector2, Vector3};

use crate::machine::Machine;

#[derive(Debug, Clone, Copy, PartialEq)]
pub struct PlaneCamera {
    pub fx: f64,
    pub fy: f64,
    pub cx: f64,
    pub cy: f64,
    /// Where the optical axis meets the bucket plane, gantry frame, mm.
    pub lens_xy: Point2<f64>,
    /// Lens height above the bucket plane, mm.
    pub height: f64,
    pub width: u32,
    pub rows: u32,
}

impl PlaneCamera {
    /// The camera at the machine's capture pose: over the rotor axis, `capture_height` above
    /// the bucket openings.
    pub fn at_capture(m: &Machine) -> Self {
        let c = &m.camera;
        PlaneCamera {
            fx: c.fx,
            fy: c.fy,
            cx: c.cx,
            cy: c.cy,
            lens_xy: Point2::new(m.centrifuge.center[0], m.centrifuge.center[1]),
            height: c.capture_height,
            width: c.resolution[0],
            rows: c.resolution[1],
        }
    }

    /// The same camera moved in X/Y and up or down (a pose error).
    pub fn displaced(mut self, offset_mm: Vector2<f64>, height_error_mm: f64) -> Self {
        self.lens_xy += offset_mm;
        self.height += height_error_mm;
        self
    }

    /// Parallax: how many times as far from the lens's axis (in the image, from the
    /// principal point) a point `height_mm` above the bucket plane images as the point under
    /// it, and how many times as large a thing of its size looks.
    pub fn parallax(&self, height_mm: f64) -> f64 {
        self.height / (self.height - height_mm).max(1e-3)
    }

    /// Pixels per mm on the bucket plane.
    pub fn scale(&self) -> f64 {
        self.fx / self.height
    }

    pub fn to_px(self, p: Point2<f64>) -> Point2<f64> {
        Point2::new(
            self.cx + self.fx * (p.x - self.lens_xy.x) / self.height,
            self.cy + self.fy * (p.y - self.lens_xy.y) / self.height,
        )
    }

    pub fn to_plane(self, px: Point2<f64>) -> Point2<f64> {
        Point2::new(
            self.lens_xy.x + (px.x - self.cx) * self.height / self.fx,
            self.lens_xy.y + (px.y - self.cy) * self.height / self.fy,
        )
    }
}

/// OpenCV's lens model (k1, k2, p1, p2, k3) on normalised image coordinates.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct Lens {
    pub fx: f64,
    pub fy: f64,
    pub cx: f64,
    pub cy: f64,
    pub distortion: [f64; 5],
}

impl Lens {
    pub fn of(m: &Machine) -> Self {
        let c = &m.camera;
        Lens {
            fx: c.fx,
            fy: c.fy,
            cx: c.cx,
            cy: c.cy,
            distortion: c.distortion,
        }
    }

    /// Distorts normalised coordinates (the forward model).
    pub fn distort(&self, p: Point2<f64>) -> Point2<f64> {
        let [k1, k2, p1, p2, k3] = self.distortion;
        let (x, y) = (p.x, p.y);
        let r2 = x * x + y * y;
        let radial = 1.0 + k1 * r2 + k2 * r2 * r2 + k3 * r2 * r2 * r2;
        Point2::new(
            x * radial + 2.0 * p1 * x * y + p2 * (r2 + 2.0 * x * x),
            y * radial + p1 * (r2 + 2.0 * y * y) + 2.0 * p2 * x * y,
        )
    }

    /// A pixel's undistorted normalised coordinates, by fixed-point iteration as OpenCV's
    /// `undistortPoints` does.
    pub fn undistort(&self, px: Point2<f64>) -> Point2<f64> {
        let d = Point2::new((px.x - self.cx) / self.fx, (px.y - self.cy) / self.fy);
        if self.distortion.iter().all(|k| *k == 0.0) {
            return d;
        }
        let mut p = d;
        for _ in 0..20 {
            let e = self.distort(p) - d;
            p -= e;
            if e.norm() < 1e-12 {
                break;
            }
        }
        p
    }
}

/// The calibrated pixel-to-plane method: undistort, then a homography from normalised image
/// coordinates to the bucket plane (gantry mm). It is exact for the height it was fitted at;
/// a bucket plane at another height maps with a parallax error that grows with the distance
/// from the optical axis, which is why it is fitted at the bucket height.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct PlaneMap {
    pub lens: Lens,
    pub h: Matrix3<f64>,
}

impl PlaneMap {
    /// The homography a camera looking straight down at `cam`'s pose has.
    pub fn from_pose(cam: &PlaneCamera, lens: Lens) -> Self {
        let h = Matrix3::new(
            cam.height,
            0.0,
            cam.lens_xy.x,
            0.0,
            cam.height,
            cam.lens_xy.y,
            0.0,
            0.0,
            1.0,
        );
        PlaneMap { lens, h }
    }

    /// Fits the homography to pixel ↔ plane pairs (at least 4, not three on a line) by the
    /// normalised direct linear transform. Returns the map and its RMS error on the plane.
    pub fn fit(lens: Lens, pairs: &[(Point2<f64>, Point2<f64>)]) -> Option<(Self, f64)> {
        if pairs.len() < 4 {
            return None;
        }
        let src: Vec<Point2<f64>> = pairs.iter().map(|(px, _)| lens.undistort(*px)).collect();
        let dst: Vec<Point2<f64>> = pairs.iter().map(|(_, w)| *w).collect();
        let (ts, sn) = normaliser(&src)?;
        let (td, dn) = normaliser(&dst)?;
        let mut a = nalgebra::DMatrix::<f64>::zeros(2 * pairs.len(), 9);
        for (i, (p, q)) in sn.iter().zip(&dn).enumerate() {
            let (x, y, u, v) = (p.x, p.y, q.x, q.y);
            a.row_mut(2 * i)
                .copy_from_slice(&[-x, -y, -1.0, 0.0, 0.0, 0.0, u * x, u * y, u]);
            a.row_mut(2 * i + 1)
                .copy_from_slice(&[0.0, 0.0, 0.0, -x, -y, -1.0, v * x, v * y, v]);
        }
        // The null vector of A: the eigenvector of AᵀA with the smallest eigenvalue.
        let ata = a.transpose() * &a;
        let eig = nalgebra::SymmetricEigen::new(ata);
        let k = eig
            .eigenvalues
            .iter()
            .enumerate()
            .min_by(|x, y| x.1.total_cmp(y.1))?
            .0;
        let v = eig.eigenvectors.column(k);
        let hn = Matrix3::new(v[0], v[1], v[2], v[3], v[4], v[5], v[6], v[7], v[8]);
        let h = td.try_inverse()? * hn * ts;
        let h = h / h[(2, 2)];
        let map = PlaneMap { lens, h };
        let rms = (pairs
            .iter()
            .map(|(px, w)| (map.to_plane(*px) - w).norm_squared())
            .sum::<f64>()
            / pairs.len() as f64)
            .sqrt();
        rms.is_finite().then_some((map, rms))
    }

    pub fn to_plane(self, px: Point2<f64>) -> Point2<f64> {
        let n = self.lens.undistort(px);
        let p = self.h * Vector3::new(n.x, n.y, 1.0);
        Point2::new(p.x / p.z, p.y / p.z)
    }
}

/// Hartley's normalisation: centroid to the origin, mean distance √2.
fn normaliser(points: &[Point2<f64>]) -> Option<(Matrix3<f64>, Vec<Point2<f64>>)> {
    let n = points.len() as f64;
    let c = points
        .iter()
        .fold(Vector2::zeros(), |acc, p| acc + p.coords)
        / n;
    let mean = points.iter().map(|p| (p.coords - c).norm()).sum::<f64>() / n;
    if mean < 1e-12 {
        return None;
    }
    let s = std::f64::consts::SQRT_2 / mean;
    let t = Matrix3::new(s, 0.0, -s * c.x, 0.0, s, -s * c.y, 0.0, 0.0, 1.0);
    Some((
        t,
        points
            .iter()
            .map(|p| Point2::from((p.coords - c) * s))
            .collect(),
    ))
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::machine::{builtin, load_machine};

    #[test]
    fn the_rotor_axis_images_at_the_principal_point_and_scale_is_0_18_mm_per_px() {
        let m = load_machine(builtin("benchtop").unwrap()).unwrap();
        let cam = PlaneCamera::at_capture(&m);
        let c = cam.to_px(Point2::new(150.0, 150.0));
        assert!((c.x - 640.0).abs() < 1e-9 && (c.y - 360.0).abs() < 1e-9);
        assert!((1.0 / cam.scale() - 0.176).abs() < 0.001);
        let back = cam.to_plane(cam.to_px(Point2::new(190.0, 150.0)));
        assert!((back - Point2::new(190.0, 150.0)).norm() < 1e-9);
    }

    #[test]
    fn undistortion_inverts_the_lens_model() {
        let lens = Lens {
            fx: 536.1,
            fy: 536.1,
            cx: 342.4,
            cy: 235.6,
            distortion: [-0.265, -0.045, 0.0018, -0.0003, 0.25],
        };
        for (x, y) in [(0.0, 0.0), (0.3, -0.2), (-0.5, 0.35), (0.1, 0.6)] {
            let d = lens.distort(Point2::new(x, y));
            let px = Point2::new(lens.cx + lens.fx * d.x, lens.cy + lens.fy * d.y);
            let back = lens.undistort(px);
            assert!((back - Point2::new(x, y)).norm() < 1e-9, "{x},{y}: {back}");
        }
    }

    #[test]
    fn a_fitted_homography_recovers_the_pose_and_a_tilt() {
        let m = load_machine(builtin("benchtop").unwrap()).unwrap();
        let cam = PlaneCamera::at_capture(&m);
        let lens = Lens::of(&m);
        let grid: Vec<Point2<f64>> = (0..9)
            .flat_map(|i| {
                (0..6).map(move |j| Point2::new(110.0 + 10.0 * i as f64, 125.0 + 10.0 * j as f64))
            })
            .collect();
        let pairs: Vec<_> = grid.iter().map(|w| (cam.to_px(*w), *w)).collect();
        let (map, rms) = PlaneMap::fit(lens, &pairs).unwrap();
        assert!(rms < 1e-6, "{rms}");
        let probe = Point2::new(190.0, 150.0);
        assert!((map.to_plane(cam.to_px(probe)) - probe).norm() < 1e-6);
        // A slightly tilted plane is a true homography; the fit follows it too.
        let tilt = Matrix3::new(1.0, 0.02, 0.0, -0.01, 1.0, 0.0, 1e-4, -5e-5, 1.0);
        let warp = |p: Point2<f64>| {
            let v = tilt * Vector3::new(p.x, p.y, 1.0);
            Point2::new(v.x / v.z, v.y / v.z)
        };
        let pairs: Vec<_> = grid.iter().map(|w| (warp(cam.to_px(*w)), *w)).collect();
        let (map, rms) = PlaneMap::fit(lens, &pairs).unwrap();
        assert!(rms < 1e-6, "{rms}");
        assert!((map.to_plane(warp(cam.to_px(probe))) - probe).norm() < 1e-6);
        // Too few points, or all in one place.
        assert!(PlaneMap::fit(lens, &pairs[..3]).is_none());
        let same = vec![pairs[0]; 6];
        assert!(PlaneMap::fit(lens, &same).is_none());
    }
}
