//! A 3 x 5 pixel font (digits, the capital letters the pictures use, a few signs), drawn at an
//! integer scale: enough for panel titles, metre labels and person ids without a font file.

use crate::canvas::{Canvas, Rgb};

/// The rows of a glyph, top to bottom, 3 bits each (most significant = left); `None` for a
/// character the font does not have (drawn as a blank).
fn glyph(c: char) -> Option<[u8; 5]> {
    Some(match c.to_ascii_uppercase() {
        '0' => [7, 5, 5, 5, 7],
        '1' => [2, 6, 2, 2, 7],
        '2' => [7, 1, 7, 4, 7],
        '3' => [7, 1, 7, 1, 7],
        '4' => [5, 5, 7, 1, 1],
        '5' => [7, 4, 7, 1, 7],
        '6' => [7, 4, 7, 5, 7],
        '7' => [7, 1, 1, 1, 1],
        '8' => [7, 5, 7, 5, 7],
        '9' => [7, 5, 7, 1, 7],
        'A' => [2, 5, 7, 5, 5],
        'B' => [6, 5, 6, 5, 6],
        'C' => [7, 4, 4, 4, 7],
        'D' => [6, 5, 5, 5, 6],
        'E' => [7, 4, 6, 4, 7],
        'F' => [7, 4, 6, 4, 4],
        'G' => [7, 4, 5, 5, 7],
        'H' => [5, 5, 7, 5, 5],
        'I' => [7, 2, 2, 2, 7],
        'K' => [5, 5, 6, 5, 5],
        'L' => [4, 4, 4, 4, 7],
        'M' => [5, 7, 7, 5, 5],
        'N' => [6, 5, 5, 5, 5],
        'O' => [7, 5, 5, 5, 7],
        'P' => [6, 5, 6, 4, 4],
        'R' => [6, 5, 6, 5, 5],
        'S' => [7, 4, 7, 1, 7],
        'T' => [7, 2, 2, 2, 2],
        'U' => [5, 5, 5, 5, 7],
        'V' => [5, 5, 5, 5, 2],
        'W' => [5, 5, 7, 7, 5],
        'X' => [5, 5, 2, 5, 5],
        'Y' => [5, 5, 2, 2, 2],
        'Z' => [7, 1, 2, 4, 7],
        '-' => [0, 0, 7, 0, 0],
        '.' => [0, 0, 0, 0, 2],
        ':' => [0, 2, 0, 2, 0],
        '(' => [2, 4, 4, 4, 2],
        ')' => [2, 1, 1, 1, 2],
        '/' => [1, 1, 2, 4, 4],
        ' ' => [0; 5],
        _ => return None,
    })
}

/// The width in pixels of `text` at `scale`.
pub fn text_width(text: &str, scale: usize) -> usize {
    text.chars().count() * 4 * scale
}

/// Draws `text` with its top-left corner at (x, y).
pub fn draw_text(c: &mut Canvas, x: f32, y: f32, text: &str, scale: usize, colour: Rgb) {
    let s = scale as f32;
    for (i, ch) in text.chars().enumerate() {
        let Some(rows) = glyph(ch) else { continue };
        let x0 = x + (i * 4 * scale) as f32;
        for (r, bits) in rows.iter().enumerate() {
            for col in 0..3 {
                if bits & (4 >> col) != 0 {
                    let (px, py) = (x0 + col as f32 * s, y + r as f32 * s);
                    c.fill_rect(px, py, px + s - 1.0, py + s - 1.0, colour);
                }
            }
        }
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn glyphs_are_drawn_where_asked_and_blanks_are_blank() {
        let mut c = Canvas::new(40, 12, [255, 255, 255]);
        draw_text(&mut c, 0.0, 0.0, "1 M", 2, [0, 0, 0]);
        let ink = |x0: usize, x1: usize| (0..12).any(|y| (x0..x1).any(|x| c.pixels[y * 40 + x] == [0, 0, 0]));
        assert!(ink(0, 6), "the 1");
        assert!(!ink(8, 14), "the space");
        assert!(ink(16, 22), "the M");
        assert_eq!(text_width("1 M", 2), 24);
    }
}
