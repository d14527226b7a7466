//! A tiny RGB raster with lines and discs, and a PNG encoder, for skeleton renders and previews
//! without an image library.

#[derive(Debug, Clone)]
pub struct Canvas {
    pub width: usize,
    pub height: usize,
    pub pixels: Vec<[u8; 3]>,
    /// Drawing is limited to this rectangle (x0, y0, x1, y1) when set.
    pub clip: Option<(i64, i64, i64, i64)>,
}

pub type Rgb = [u8; 3];

/// Distinct colours for person ids (the same id always gets the same colour).
pub fn person_colour(id: i64) -> Rgb {
    const PALETTE: [Rgb; 8] =
        [[230, 25, 75], [60, 180, 75], [0, 130, 200], [245, 130, 48], [145, 30, 180], [70, 200, 200], [240, 50, 230], [128, 128, 0]];
    PALETTE[id.rem_euclid(PALETTE.len() as i64) as usize]
}

impl Canvas {
    pub fn new(width: usize, height: usize, background: Rgb) -> Self {
        Canvas { width, height, pixels: vec![background; width * height], clip: None }
    }

    pub fn set(&mut self, x: i64, y: i64, c: Rgb) {
        if let Some((x0, y0, x1, y1)) = self.clip {
            if x < x0 || y < y0 || x > x1 || y > y1 {
                return;
            }
        }
        if x >= 0 && y >= 0 && (x as usize) < self.width && (y as usize) < self.height {
            self.pixels[y as usize * self.width + x as usize] = c;
        }
    }

    pub fn fill_rect(&mut self, x0: f32, y0: f32, x1: f32, y1: f32, c: Rgb) {
        for y in y0.max(0.0) as i64..=y1.min(self.height as f32 - 1.0) as i64 {
            for x in x0.max(0.0) as i64..=x1.min(self.width as f32 - 1.0) as i64 {
                self.set(x, y, c);
            }
        }
    }

    pub fn disc(&mut self, cx: f32, cy: f32, r: f32, c: Rgb) {
        if !(cx.is_finite() && cy.is_finite() && r.is_finite()) {
            return;
        }
        let r = r.min(4096.0);
        for y in (cy - r).floor() as i64..=(cy + r).ceil() as i64 {
            for x in (cx - r).floor() as i64..=(cx + r).ceil() as i64 {
                let (dx, dy) = (x as f32 - cx, y as f32 - cy);
                if dx * dx + dy * dy <= r * r {
                    self.set(x, y, c);
                }
            }
        }
    }

    pub fn ring(&mut self, cx: f32, cy: f32, r: f32, thickness: f32, c: Rgb) {
        if !(cx.is_finite() && cy.is_finite() && r.is_finite()) {
            return;
        }
        let r = r.min(4096.0);
        let outer = r + thickness / 2.0;
        let inner = (r - thickness / 2.0).max(0.0);
        for y in (cy - outer).floor() as i64..=(cy + outer).ceil() as i64 {
            for x in (cx - outer).floor() as i64..=(cx + outer).ceil() as i64 {
                let d2 = (x as f32 - cx).powi(2) + (y as f32 - cy).powi(2);
                if d2 <= outer * outer && d2 >= inner * inner {
                    self.set(x, y, c);
                }
            }
        }
    }

    /// A line of the given width (a row of discs along it).
    pub fn line(&mut self, x0: f32, y0: f32, x1: f32, y1: f32, width: f32, c: Rgb) {
        if ![x0, y0, x1, y1].iter().all(|v| v.is_finite()) {
            return;
        }
        let len = ((x1 - x0).powi(2) + (y1 - y0).powi(2)).sqrt().min(20_000.0);
        let steps = (len.ceil() as usize).max(1);
        for i in 0..=steps {
            let t = i as f32 / steps as f32;
            self.disc(x0 + t * (x1 - x0), y0 + t * (y1 - y0), width / 2.0, c);
        }
    }

    /// Encodes as PNG (8-bit RGB, zlib-compressed rows without filtering).
    pub fn to_png(&self) -> Vec<u8> {
        let mut raw = Vec::with_capacity(self.height * (1 + 3 * self.width));
        for row in self.pixels.chunks(self.width) {
            raw.push(0); // filter: none
            for p in row {
                raw.extend_from_slice(p);
            }
        }
        let zlib = miniz_oxide::deflate::compress_to_vec_zlib(&raw, 6);
        let mut png = vec![0x89, b'P', b'N', b'G', 0x0d, 0x0a, 0x1a, 0x0a];
        let mut ihdr = Vec::with_capacity(13);
        ihdr.extend_from_slice(&(self.width as u32).to_be_bytes());
        ihdr.extend_from_slice(&(self.height as u32).to_be_bytes());
        ihdr.extend_from_slice(&[8, 2, 0, 0, 0]); // 8-bit, RGB, deflate, no filter method, no interlace
        chunk(&mut png, b"IHDR", &ihdr);
        chunk(&mut png, b"IDAT", &zlib);
        chunk(&mut png, b"IEND", &[]);
        png
    }
}

fn chunk(out: &mut Vec<u8>, kind: &[u8; 4], data: &[u8]) {
    out.extend_from_slice(&(data.len() as u32).to_be_bytes());
    let start = out.len();
    out.extend_from_slice(kind);
    out.extend_from_slice(data);
    let crc = crc32(&out[start..]);
    out.extend_from_slice(&crc.to_be_bytes());
}

fn crc32(data: &[u8]) -> u32 {
    let mut crc = 0xffff_ffffu32;
    for &b in data {
        crc ^= b as u32;
        for _ in 0..8 {
            crc = if crc & 1 != 0 { (crc >> 1) ^ 0xedb8_8320 } else { crc >> 1 };
        }
    }
    !crc
}

#[cfg(test)]
fn adler32(data: &[u8]) -> u32 {
    let (mut a, mut b) = (1u32, 0u32);
    for chunk in data.chunks(5552) {
        for &x in chunk {
            a += x as u32;
            b += a;
        }
        a %= 65_521;
        b %= 65_521;
    }
    (b << 16) | a
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn checksums_match_known_values() {
        assert_eq!(crc32(b"123456789"), 0xcbf4_3926);
        assert_eq!(adler32(b"Wikipedia"), 0x11e6_0398);
    }

    #[test]
    fn png_has_the_right_structure() {
        let mut c = Canvas::new(300, 200, [255, 255, 255]);
        c.line(0.0, 0.0, 299.0, 199.0, 3.0, [255, 0, 0]);
        let png = c.to_png();
        assert_eq!(&png[1..4], b"PNG");
        assert_eq!(u32::from_be_bytes(png[16..20].try_into().unwrap()), 300);
        assert!(png.ends_with(&[0xae, 0x42, 0x60, 0x82])); // the IEND CRC
        assert_eq!(c.pixels[100 * 300 + 150], [255, 0, 0]);
    }
}

#[cfg(test)]
mod zlib_tests {
    #[test]
    fn the_zlib_stream_decodes_to_the_rows() {
        let mut c = super::Canvas::new(40, 30, [1, 2, 3]);
        c.disc(20.0, 15.0, 5.0, [200, 0, 0]);
        let png = c.to_png();
        // IDAT starts after the signature (8) and IHDR (25), then length (4) and type (4).
        let len = u32::from_be_bytes(png[33..37].try_into().unwrap()) as usize;
        let rows = miniz_oxide::inflate::decompress_to_vec_zlib(&png[41..41 + len]).unwrap();
        assert_eq!(rows.len(), 30 * (1 + 40 * 3));
        assert_eq!(super::adler32(&rows), u32::from_be_bytes(png[41 + len - 4..41 + len].try_into().unwrap()));
        assert_eq!(&rows[15 * 121 + 1 + 20 * 3..15 * 121 + 1 + 20 * 3 + 3], &[200, 0, 0]);
    }
}
