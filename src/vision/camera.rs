//! The bench camera as a pinhole looking straight down on the bucket plane. Image axes are
//! aligned with the gantry's (+u along +X, +v along +Y); a point on the bucket plane at
//! gantry (x, y) images at u = cx + fx·(x − x_lens)/h, v = cy + fy·(y − y_lens)/h, where h is
//! the lens height above the plane. Lens distortion is applied by the calibrated path only.

use nalgebra::{Point2, Vector2};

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

    /// Pixels per mm on the bucket plane.
    pub fn scale(&self) -> f64 {
        self.fx / self.height
    }

    pub fn to_px(&self, p: Point2<f64>) -> Point2<f64> {
        Point2::new(
            self.cx + self.fx * (p.x - self.lens_xy.x) / self.height,
            self.cy + self.fy * (p.y - self.lens_xy.y) / self.height,
        )
    }

    pub fn to_plane(&self, px: Point2<f64>) -> Point2<f64> {
        Point2::new(
            self.lens_xy.x + (px.x - self.cx) * self.height / self.fx,
            self.lens_xy.y + (px.y - self.cy) * self.height / self.fy,
        )
    }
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
}
