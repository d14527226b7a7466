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

/// A camera given by the user, replacing the input's (or filling in one the input lacks).
#[derive(Debug, Clone, Copy, PartialEq)]
pub enum CameraOverride {
    /// One focal length in pixels (fx = fy); the principal point stays the input's.
    Focal(f32),
    /// The whole calibration, in pixels.
    Intrinsics(Intrinsics),
    /// The horizontal field of view in degrees: fx = fy = (width / 2) / tan(fov / 2); the
    /// principal point stays the input's.
    HorizontalFov(f32),
}

impl CameraOverride {
    /// The camera of an input of `image` size whose own camera is `current`.
    pub fn apply(&self, image: ImageSize, current: Intrinsics) -> Intrinsics {
        match *self {
            CameraOverride::Focal(f) => Intrinsics { fx: f, fy: f, ..current },
            CameraOverride::Intrinsics(k) => k,
            CameraOverride::HorizontalFov(deg) => {
                let f = 0.5 * image.width / (0.5 * deg.to_radians()).tan();
                Intrinsics { fx: f, fy: f, ..current }
            }
        }
    }

    /// What the user gave, for messages ("--focal", "--camera", "--fov").
    pub fn flag(&self) -> &'static str {
        match self {
            CameraOverride::Focal(_) => "--focal",
            CameraOverride::Intrinsics(_) => "--camera",
            CameraOverride::HorizontalFov(_) => "--fov",
        }
    }
}

/// Parses "1920x1080" (each side 1 to 100000 pixels).
pub fn parse_image_size(s: &str) -> Result<ImageSize, String> {
    let (w, h) = s.split_once(['x', 'X']).ok_or_else(|| format!("expected WIDTHxHEIGHT, found \"{s}\""))?;
    let parse = |v: &str| v.trim().parse::<f32>().ok().filter(|x| x.is_finite() && *x >= 1.0 && *x <= 100_000.0);
    match (parse(w), parse(h)) {
        (Some(width), Some(height)) => Ok(ImageSize { width, height }),
        _ => Err(format!("expected WIDTHxHEIGHT in pixels, found \"{s}\"")),
    }
}

/// Parses "fx,fy,cx,cy" in pixels (focal lengths positive, all finite).
pub fn parse_intrinsics(s: &str) -> Result<Intrinsics, String> {
    let v: Vec<f32> = s
        .split(',')
        .map(|x| x.trim().parse::<f32>())
        .collect::<Result<_, _>>()
        .map_err(|_| format!("expected fx,fy,cx,cy in pixels, found \"{s}\""))?;
    match v[..] {
        [fx, fy, cx, cy] if v.iter().all(|x| x.is_finite()) && fx > 0.0 && fy > 0.0 => Ok(Intrinsics { fx, fy, cx, cy }),
        _ => Err(format!("expected fx,fy,cx,cy in pixels (four finite numbers, focal lengths positive), found \"{s}\"")),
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

    #[test]
    fn camera_overrides_replace_what_they_name() {
        let image = ImageSize { width: 1000.0, height: 500.0 };
        let file = Intrinsics { fx: 800.0, fy: 810.0, cx: 480.0, cy: 260.0 };
        assert_eq!(CameraOverride::Focal(600.0).apply(image, file), Intrinsics { fx: 600.0, fy: 600.0, cx: 480.0, cy: 260.0 });
        let k = Intrinsics { fx: 1.0, fy: 2.0, cx: 3.0, cy: 4.0 };
        assert_eq!(CameraOverride::Intrinsics(k).apply(image, file), k);
        // 90 degrees across a 1000 px image: f = 500 / tan(45 deg) = 500 px.
        let fov = CameraOverride::HorizontalFov(90.0).apply(image, file);
        assert!((fov.fx - 500.0).abs() < 1e-3 && fov.fx == fov.fy && (fov.cx, fov.cy) == (480.0, 260.0), "{fov:?}");
    }

    #[test]
    fn intrinsics_parse_and_bad_ones_are_refused() {
        assert_eq!(parse_intrinsics("1400, 1450,950,530.5"), Ok(Intrinsics { fx: 1400.0, fy: 1450.0, cx: 950.0, cy: 530.5 }));
        for bad in ["1400,1450,950", "1400,1450,950,530,1", "0,1450,950,530", "a,b,c,d", "1400,inf,950,530", ""] {
            assert!(parse_intrinsics(bad).is_err(), "{bad}");
        }
    }
}
