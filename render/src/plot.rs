//! Line plots (loss curves) on the canvas, with a tiny built-in 5x7 font for tick labels and
//! titles.

use crate::canvas::{Canvas, Rgb};

/// 5x7 glyphs, one u8 per row (low 5 bits, MSB left).
fn glyph(c: char) -> Option<[u8; 7]> {
    Some(match c {
        '0' => [14, 17, 19, 21, 25, 17, 14],
        '1' => [4, 12, 4, 4, 4, 4, 14],
        '2' => [14, 17, 1, 2, 4, 8, 31],
        '3' => [31, 2, 4, 2, 1, 17, 14],
        '4' => [2, 6, 10, 18, 31, 2, 2],
        '5' => [31, 16, 30, 1, 1, 17, 14],
        '6' => [6, 8, 16, 30, 17, 17, 14],
        '7' => [31, 1, 2, 4, 8, 8, 8],
        '8' => [14, 17, 17, 14, 17, 17, 14],
        '9' => [14, 17, 17, 15, 1, 2, 12],
        '.' => [0, 0, 0, 0, 0, 12, 12],
        '-' => [0, 0, 0, 31, 0, 0, 0],
        ' ' => [0; 7],
        '(' => [2, 4, 8, 8, 8, 4, 2],
        ')' => [8, 4, 2, 2, 2, 4, 8],
        ',' => [0, 0, 0, 0, 12, 4, 8],
        'a' => [0, 0, 14, 1, 15, 17, 15],
        'c' => [0, 0, 14, 16, 16, 17, 14],
        'd' => [1, 1, 13, 19, 17, 17, 15],
        'e' => [0, 0, 14, 17, 31, 16, 14],
        'i' => [4, 0, 12, 4, 4, 4, 14],
        'j' => [2, 0, 6, 2, 2, 18, 12],
        'k' => [16, 16, 18, 20, 24, 20, 18],
        'l' => [12, 4, 4, 4, 4, 4, 14],
        'm' => [0, 0, 26, 21, 21, 17, 17],
        'n' => [0, 0, 22, 25, 17, 17, 17],
        'o' => [0, 0, 14, 17, 17, 17, 14],
        'p' => [0, 0, 30, 17, 30, 16, 16],
        'r' => [0, 0, 22, 25, 16, 16, 16],
        's' => [0, 0, 14, 16, 14, 1, 30],
        't' => [8, 8, 28, 8, 8, 9, 6],
        'u' => [0, 0, 17, 17, 17, 19, 13],
        'v' => [0, 0, 17, 17, 17, 10, 4],
        'x' => [0, 0, 17, 10, 4, 10, 17],
        'y' => [0, 0, 17, 17, 15, 1, 14],
        'f' => [6, 9, 8, 28, 8, 8, 8],
        'g' => [0, 15, 17, 17, 15, 1, 14],
        'h' => [16, 16, 22, 25, 17, 17, 17],
        'b' => [16, 16, 22, 25, 17, 17, 30],
        'w' => [0, 0, 17, 17, 21, 21, 10],
        'z' => [0, 0, 31, 2, 4, 8, 31],
        'q' => [0, 0, 13, 19, 15, 1, 1],
        '/' => [1, 1, 2, 4, 8, 16, 16],
        ':' => [0, 12, 12, 0, 12, 12, 0],
        _ => return None,
    })
}

impl Canvas {
    /// Draws `text` (lower case, digits and a little punctuation; other characters are left
    /// blank) with its top-left corner at (x, y), `scale` pixels per font pixel.
    pub fn text(&mut self, x: f32, y: f32, text: &str, scale: usize, c: Rgb) {
        for (i, ch) in text.chars().enumerate() {
            let Some(g) = glyph(ch.to_ascii_lowercase()) else { continue };
            let gx = x as i64 + (i * 6 * scale) as i64;
            for (row, bits) in g.iter().enumerate() {
                for col in 0..5 {
                    if bits & (1 << (4 - col)) != 0 {
                        for dy in 0..scale {
                            for dx in 0..scale {
                                self.set(gx + (col * scale + dx) as i64, y as i64 + (row * scale + dy) as i64, c);
                            }
                        }
                    }
                }
            }
        }
    }
}

/// One curve of a plot.
pub struct Series<'a> {
    pub label: &'a str,
    pub colour: Rgb,
    pub points: &'a [(f64, f64)],
}

fn tick_label(v: f64) -> String {
    let a = v.abs();
    if a == 0.0 {
        "0".into()
    } else if a >= 10_000.0 {
        format!("{:.0}k", v / 1000.0)
    } else if a >= 100.0 {
        format!("{v:.0}")
    } else if a >= 1.0 {
        format!("{v:.1}")
    } else {
        format!("{v:.3}")
    }
}

/// A line plot of `series` with linear axes fitted to the data, a title and a legend.
pub fn line_plot(title: &str, x_label: &str, series: &[Series], width: usize, height: usize) -> Canvas {
    let mut c = Canvas::new(width, height, [255, 255, 255]);
    let (l, r, t, b) = (70.0, 20.0, 40.0, 40.0);
    let (pw, ph) = (width as f32 - l - r, height as f32 - t - b);
    let pts = series.iter().flat_map(|s| s.points.iter()).filter(|p| p.0.is_finite() && p.1.is_finite());
    let (mut x0, mut x1, mut y0, mut y1) = (f64::MAX, f64::MIN, f64::MAX, f64::MIN);
    for &(x, y) in pts {
        x0 = x0.min(x);
        x1 = x1.max(x);
        y0 = y0.min(y);
        y1 = y1.max(y);
    }
    if x0 > x1 {
        (x0, x1, y0, y1) = (0.0, 1.0, 0.0, 1.0);
    }
    y0 = y0.min(0.0);
    if x1 - x0 < 1e-12 {
        x1 = x0 + 1.0;
    }
    if y1 - y0 < 1e-12 {
        y1 = y0 + 1.0;
    }
    let px = |x: f64| l + ((x - x0) / (x1 - x0)) as f32 * pw;
    let py = |y: f64| t + ph - ((y - y0) / (y1 - y0)) as f32 * ph;
    let grey = [200, 200, 200];
    let dark = [40, 40, 40];
    for i in 0..=5 {
        let fy = y0 + (y1 - y0) * i as f64 / 5.0;
        let yy = py(fy);
        c.line(l, yy, l + pw, yy, 1.0, grey);
        c.text(4.0, yy - 4.0, &tick_label(fy), 1, dark);
        let fx = x0 + (x1 - x0) * i as f64 / 5.0;
        let xx = px(fx);
        c.line(xx, t, xx, t + ph, 1.0, grey);
        c.text(xx - 10.0, t + ph + 8.0, &tick_label(fx), 1, dark);
    }
    c.line(l, t + ph, l + pw, t + ph, 1.5, dark);
    c.line(l, t, l, t + ph, 1.5, dark);
    c.text(l, 10.0, title, 2, dark);
    c.text(l + pw / 2.0 - 20.0, t + ph + 24.0, x_label, 1, dark);
    for (i, s) in series.iter().enumerate() {
        for w in s.points.windows(2) {
            if [w[0].0, w[0].1, w[1].0, w[1].1].iter().all(|v| v.is_finite()) {
                c.line(px(w[0].0), py(w[0].1), px(w[1].0), py(w[1].1), 2.0, s.colour);
            }
        }
        if s.points.len() == 1 {
            c.disc(px(s.points[0].0), py(s.points[0].1), 3.0, s.colour);
        }
        let ly = t + 8.0 + 14.0 * i as f32;
        c.line(l + pw - 150.0, ly + 3.0, l + pw - 130.0, ly + 3.0, 3.0, s.colour);
        c.text(l + pw - 124.0, ly, s.label, 1, dark);
    }
    c
}

/// One bar of a bar chart: its label, its value (the bar's length) and the text after it.
pub struct Bar<'a> {
    pub label: &'a str,
    pub value: f64,
    pub note: String,
}

/// A horizontal bar chart, one bar per row, lengths proportional to the values (the largest
/// spans the plot), each bar's label on its left and its note on its right.
pub fn bar_chart(title: &str, bars: &[Bar], colour: Rgb, width: usize) -> Canvas {
    let (row, top) = (34.0f32, 44.0f32);
    let height = (top + row * bars.len() as f32 + 16.0) as usize;
    let mut c = Canvas::new(width, height, [255, 255, 255]);
    let dark = [40, 40, 40];
    c.text(10.0, 12.0, title, 2, dark);
    let label_w = 6.0 * bars.iter().map(|b| b.label.chars().count()).max().unwrap_or(0) as f32 + 20.0;
    let note_w = 6.0 * bars.iter().map(|b| b.note.chars().count()).max().unwrap_or(0) as f32 + 20.0;
    let (x0, span) = (label_w, (width as f32 - label_w - note_w).max(10.0));
    let max = bars.iter().map(|b| b.value).filter(|v| v.is_finite()).fold(0.0f64, f64::max);
    for (i, b) in bars.iter().enumerate() {
        let y = top + row * i as f32;
        c.text(10.0, y + 8.0, b.label, 1, dark);
        let len = if max > 0.0 && b.value.is_finite() { (b.value / max) as f32 * span } else { 0.0 };
        c.fill_rect(x0, y, x0 + len.max(1.0), y + row - 10.0, colour);
        c.text(x0 + len + 8.0, y + 8.0, &b.note, 1, dark);
    }
    c
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn plot_draws_each_series_and_the_text() {
        let a: Vec<(f64, f64)> = (0..50).map(|i| (i as f64, 10.0 / (1.0 + i as f64))).collect();
        let b = [(10.0, 3.0), (40.0, 1.0)];
        let c = line_plot(
            "loss",
            "step",
            &[Series { label: "train", colour: [0, 90, 200], points: &a }, Series { label: "val", colour: [220, 30, 30], points: &b }],
            600,
            360,
        );
        assert!(c.pixels.contains(&[0, 90, 200]));
        assert!(c.pixels.contains(&[220, 30, 30]));
        assert!(c.pixels.contains(&[40, 40, 40]));
        if let Ok(p) = std::env::var("POTR3D_PLOT_OUT") {
            std::fs::write(p, c.to_png()).unwrap();
        }
    }

    /// The run of bar-coloured pixels in the middle row of bar `i`.
    fn bar_length(c: &Canvas, i: usize, colour: Rgb) -> usize {
        let y = (44.0 + 34.0 * i as f32 + 12.0) as usize;
        c.pixels[y * c.width..(y + 1) * c.width].iter().filter(|&&p| p == colour).count()
    }

    #[test]
    fn bar_lengths_are_proportional_to_the_values() {
        let colour = [0, 120, 90];
        let bars = [Bar { label: "slow", value: 4.0, note: "4.0 s".into() }, Bar { label: "fast", value: 1.0, note: "1.0 s (4x)".into() }];
        let c = bar_chart("step", &bars, colour, 640);
        let (a, b) = (bar_length(&c, 0, colour), bar_length(&c, 1, colour));
        assert!(b > 0 && (a as f64 / b as f64 - 4.0).abs() < 0.1, "lengths {a} and {b}");
        assert!(c.pixels.contains(&[40, 40, 40]), "no text drawn");
        // Negative control: the measure tells equal bars from a 4:1 pair.
        let same = bar_chart(
            "step",
            &[Bar { label: "a", value: 1.0, note: String::new() }, Bar { label: "b", value: 1.0, note: String::new() }],
            colour,
            640,
        );
        assert_eq!(bar_length(&same, 0, colour), bar_length(&same, 1, colour));
    }
}
