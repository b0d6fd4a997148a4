//! From the canvas's linear light to the camera's 8-bit BGR frame: optical blur, exposure,
//! light gradient, vignette, white balance, the sRGB curve, sensor noise, and the JPEG round
//! trip of an MJPEG webcam.

use super::raster::{gauss_hash, linear_to_srgb, mix64, Canvas};
use super::scene::Light;
use crate::vision::{Context, VisionError};
use opencv::core::{self, Mat, Scalar, Size, Vec3f, Vector, CV_32FC3, CV_8UC3};
use opencv::imgcodecs;
use opencv::imgproc;
use opencv::prelude::*;

const LUT_N: usize = 8192;
/// Linear light past 1.33 is white whatever the exposure.
const LUT_MAX: f64 = 1.4;

pub fn develop(cv: Canvas, light: &Light, seed: u64) -> Result<Mat, VisionError> {
    let (w, h) = (cv.w as i32, cv.h as i32);
    let mut lin = Mat::new_rows_cols_with_default(h, w, CV_32FC3, Scalar::all(0.0))
        .during("making the frame")?;
    {
        let data = lin.data_typed_mut::<Vec3f>().during("filling the frame")?;
        for (d, s) in data.iter_mut().zip(cv.rgb.iter()) {
            // OpenCV's order is B, G, R.
            *d = Vec3f::from([s[2], s[1], s[0]]);
        }
    }
    let blur = light.blur_sigma;
    if blur.is_finite() && blur > 0.05 {
        let mut out = Mat::default();
        imgproc::gaussian_blur(
            &lin,
            &mut out,
            Size::new(0, 0),
            blur.min(20.0),
            blur.min(20.0),
            core::BORDER_REFLECT,
        )
        .during("blurring the frame")?;
        lin = out;
    }
    let gain = if light.gain.is_finite() {
        light.gain.clamp(0.0, 20.0)
    } else {
        1.0
    };
    let g = light.gradient.map(|x| if x.is_finite() { x } else { 0.0 });
    let vig = light.vignette.clamp(0.0, 1.0);
    let wb = light.white_balance.map(|x| {
        if x.is_finite() {
            x.clamp(0.0, 4.0)
        } else {
            1.0
        }
    });
    let wb = [wb[2], wb[1], wb[0]];
    let sigma = light.noise_sigma.clamp(0.0, 100.0);
    let nseed = mix64(seed ^ 0x5E45_0A15);
    let (cx, cy) = (cv.cx, cv.cy);
    let half_diag = (w as f64).hypot(h as f64) * 0.5;
    let mut bytes = vec![0u8; cv.w * cv.h * 3];
    let data = lin.data_typed::<Vec3f>().during("reading the frame")?;
    // The sRGB curve as a table over linear 0..LUT_MAX.
    let lut: Vec<f64> = (0..=LUT_N)
        .map(|i| linear_to_srgb(i as f64 * LUT_MAX / LUT_N as f64) * 255.0)
        .collect();
    let curve = |x: f64| -> f64 {
        let t = (x.max(0.0) * (LUT_N as f64 / LUT_MAX)).min(LUT_N as f64 - 1e-9);
        let i = t as usize;
        lut[i] + (lut[i + 1] - lut[i]) * (t - i as f64)
    };
    for v in 0..cv.h {
        let dv = v as f64 - cy;
        for u in 0..cv.w {
            let du = u as f64 - cx;
            let i = v * cv.w + u;
            let rn2 = (du * du + dv * dv) / (half_diag * half_diag);
            let f = gain
                * (1.0 + g[0] * du / 1000.0 + g[1] * dv / 1000.0).max(0.0)
                * (1.0 - vig * rn2).max(0.0);
            let px = data[i];
            for k in 0..3 {
                let s = curve(px[k] as f64 * f * wb[k]);
                let n = gauss_hash(mix64(nseed ^ (i * 3 + k) as u64));
                let val = s + n * sigma * ((s + 16.0) / 144.0).sqrt();
                bytes[i * 3 + k] = (val.clamp(0.0, 255.0) + 0.5) as u8;
            }
        }
    }
    let mut img = Mat::new_rows_cols_with_default(h, w, CV_8UC3, Scalar::all(0.0))
        .during("making the frame")?;
    img.data_bytes_mut()
        .during("writing the frame")?
        .copy_from_slice(&bytes);
    if let Some(q) = light.jpeg_quality {
        let mut buf = Vector::<u8>::new();
        let params =
            Vector::<i32>::from_slice(&[imgcodecs::IMWRITE_JPEG_QUALITY, q.clamp(1, 100) as i32]);
        imgcodecs::imencode(".jpg", &img, &mut buf, &params).during("encoding JPEG")?;
        img = imgcodecs::imdecode(&buf, imgcodecs::IMREAD_COLOR).during("decoding JPEG")?;
    }
    Ok(img)
}
