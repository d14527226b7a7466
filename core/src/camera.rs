//! The pinhole camera and the model's screen coordinates.
//!
//! Camera space: x right, y down, z forward, metres. Pixels: origin at the top-left corner.
//! Screen coordinates (the model's 2D input) follow VideoPose3D: pixels scaled by 2 / width so
//! that x spans [-1, 1] and y spans [-h/w, h/w] with the aspect ratio kept.

use serde::{Deserialize, Serialize};

#[derive(Debug, Clone, Copy, PartialEq, Serialize, Deserialize)]
pub struct ImageSize {
    pub width: f32,
    pub height: f32,
}

#[derive(Debug, Clone, Copy, PartialEq, Serialize, Deserialize)]
pub struct Intrinsics {
    pub fx: f32,
    pub fy: f32,
    pub cx: f32,
    pub cy: f32,
}

/// The focal length assumed for in-the-wild video when none is given (the paper's choice).
pub const DEFAULT_FOCAL_PX: f32 = 1500.0;

impl Intrinsics {
    /// `DEFAULT_FOCAL_PX` with the principal point at the image centre.
    pub fn default_for(image: ImageSize) -> Self {
        Intrinsics { fx: DEFAULT_FOCAL_PX, fy: DEFAULT_FOCAL_PX, cx: image.width / 2.0, cy: image.height / 2.0 }
    }

    /// Projects a camera-space point to pixels. `None` behind the camera.
    pub fn project(&self, p: [f32; 3]) -> Option<[f32; 2]> {
        if p[2] <= 0.0 {
            return None;
        }
        Some([self.fx * p[0] / p[2] + self.cx, self.fy * p[1] / p[2] + self.cy])
    }

    /// The camera-space point at pixel `uv` and depth `z`.
    pub fn unproject(&self, uv: [f32; 2], z: f32) -> [f32; 3] {
        [(uv[0] - self.cx) * z / self.fx, (uv[1] - self.cy) * z / self.fy, z]
    }
}

/// Pixel to screen coordinates.
pub fn pixel_to_screen(uv: [f32; 2], image: ImageSize) -> [f32; 2] {
    let s = 2.0 / image.width;
    [uv[0] * s - 1.0, uv[1] * s - image.height / image.width]
}

/// Screen to pixel coordinates (inverse of [`pixel_to_screen`]).
pub fn screen_to_pixel(xy: [f32; 2], image: ImageSize) -> [f32; 2] {
    let s = 2.0 / image.width;
    [(xy[0] + 1.0) / s, (xy[1] + image.height / image.width) / s]
}

/// The focal length in screen units, `fx * 2 / width`. The model's root depth target is
/// `z / focal_screen`: the ratio of metric size to screen size, which does not depend on the
/// image resolution.
pub fn focal_screen(intr: &Intrinsics, image: ImageSize) -> f32 {
    intr.fx * 2.0 / image.width
}

/// Decodes the model's raw root output `(x_screen, y_screen, z / focal_screen)` to a metric
/// camera-space point. This is the reference the exported graph is tested against.
pub fn decode_root(raw: [f32; 3], intr: &Intrinsics, image: ImageSize) -> [f32; 3] {
    let uv = screen_to_pixel([raw[0], raw[1]], image);
    let z = raw[2] * focal_screen(intr, image);
    intr.unproject(uv, z)
}

/// Encodes a metric root position as the model's raw root target (inverse of [`decode_root`]).
pub fn encode_root(p: [f32; 3], intr: &Intrinsics, image: ImageSize) -> Option<[f32; 3]> {
    let uv = intr.project(p)?;
    let xy = pixel_to_screen(uv, image);
    Some([xy[0], xy[1], p[2] / focal_screen(intr, image)])
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn root_encoding_round_trips() {
        let image = ImageSize { width: 1920.0, height: 1080.0 };
        let intr = Intrinsics { fx: 1400.0, fy: 1450.0, cx: 950.0, cy: 530.0 };
        let p = [0.7, -0.3, 5.5];
        let raw = encode_root(p, &intr, image).unwrap();
        let q = decode_root(raw, &intr, image);
        for i in 0..3 {
            assert!((p[i] - q[i]).abs() < 1e-5, "{p:?} vs {q:?}");
        }
        assert!(encode_root([0.0, 0.0, -1.0], &intr, image).is_none());
    }

    #[test]
    fn screen_coordinates_span_the_width() {
        let image = ImageSize { width: 1000.0, height: 500.0 };
        assert_eq!(pixel_to_screen([0.0, 0.0], image), [-1.0, -0.5]);
        assert_eq!(pixel_to_screen([1000.0, 500.0], image), [1.0, 0.5]);
        let back = screen_to_pixel([1.0, 0.5], image);
        assert!((back[0] - 1000.0).abs() < 1e-3 && (back[1] - 500.0).abs() < 1e-3, "{back:?}");
    }
}
