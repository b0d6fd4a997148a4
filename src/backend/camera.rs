//! Cameras: frames from image files, and a V4L2 device through OpenCV videoio.

use std::path::PathBuf;

use opencv::core::Mat;
use opencv::prelude::*;
use opencv::videoio;

use super::{BackendError, ErrorKind};

/// A camera gives one colour frame per capture.
pub trait Camera {
    fn capture(&mut self) -> Result<Mat, BackendError>;
}

/// Frames read from image files, in order, starting again after the last (for replaying a
/// run's captures, and for tests).
pub struct FileCamera {
    files: Vec<PathBuf>,
    next: usize,
}

impl FileCamera {
    pub fn new(files: Vec<PathBuf>) -> Self {
        FileCamera { files, next: 0 }
    }
}

impl Camera for FileCamera {
    fn capture(&mut self) -> Result<Mat, BackendError> {
        if self.files.is_empty() {
            return Err(BackendError::new(
                ErrorKind::Disconnected,
                "the file camera has no images",
            ));
        }
        let path = &self.files[self.next % self.files.len()];
        self.next += 1;
        let name = path.display().to_string();
        let img =
            opencv::imgcodecs::imread(&name, opencv::imgcodecs::IMREAD_COLOR).map_err(|e| {
                BackendError::new(
                    ErrorKind::Fault,
                    format!("cannot read {name}: {}", e.message),
                )
            })?;
        if img.empty() {
            return Err(BackendError::new(
                ErrorKind::Fault,
                format!("{name} is not an image"),
            ));
        }
        Ok(img)
    }
}

/// A V4L2 camera (`/dev/videoN`), opened at the machine's resolution.
pub struct DeviceCamera {
    device: String,
    cap: videoio::VideoCapture,
}

impl DeviceCamera {
    pub fn open(device: &str, width: u32, height: u32) -> Result<Self, BackendError> {
        let lost = |why: String| {
            BackendError::new(
                ErrorKind::Disconnected,
                format!("cannot open camera {device}: {why}"),
            )
        };
        let mut cap = videoio::VideoCapture::from_file(device, videoio::CAP_V4L2)
            .map_err(|e| lost(e.message))?;
        if !cap.is_opened().map_err(|e| lost(e.message))? {
            return Err(lost("no such device, or it is busy".into()));
        }
        // Not every camera takes every size; the frame is checked against the machine file
        // when vision reads it.
        let _ = cap.set(videoio::CAP_PROP_FRAME_WIDTH, width as f64);
        let _ = cap.set(videoio::CAP_PROP_FRAME_HEIGHT, height as f64);
        Ok(DeviceCamera {
            device: device.to_owned(),
            cap,
        })
    }
}

impl Camera for DeviceCamera {
    fn capture(&mut self) -> Result<Mat, BackendError> {
        let mut frame = Mat::default();
        // The first frames after a move can be stale in the driver's buffer: drop two.
        for _ in 0..3 {
            let ok = self.cap.read(&mut frame).map_err(|e| {
                BackendError::new(
                    ErrorKind::Disconnected,
                    format!("camera {}: {}", self.device, e.message),
                )
            })?;
            if !ok {
                return Err(BackendError::new(
                    ErrorKind::Disconnected,
                    format!("camera {} gave no frame", self.device),
                ));
            }
        }
        Ok(frame)
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn a_missing_device_is_a_lost_link_not_a_panic() {
        match DeviceCamera::open("/dev/video-labrun-none", 1280, 720) {
            Err(e) => assert_eq!(e.kind, ErrorKind::Disconnected),
            Ok(_) => panic!("opened a device that does not exist"),
        }
    }

    #[test]
    fn the_file_camera_cycles_and_refuses_non_images() {
        let root = std::path::Path::new(env!("CARGO_MANIFEST_DIR"));
        let mut cam = FileCamera::new(vec![
            root.join("tests/data/frames/clean.png"),
            root.join("Cargo.toml"),
        ]);
        assert_eq!(cam.capture().unwrap().cols(), 1280);
        assert_eq!(cam.capture().unwrap_err().kind, ErrorKind::Fault);
        assert_eq!(cam.capture().unwrap().rows(), 720);
        assert_eq!(
            FileCamera::new(vec![]).capture().unwrap_err().kind,
            ErrorKind::Disconnected
        );
    }
}
