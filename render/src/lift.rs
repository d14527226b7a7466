//! Pictures of a lift: per frame, the 2D input over a blank frame beside front, side and top
//! views of the 3D skeletons, each person in the colour of its id everywhere. Written as an
//! animated GIF, or as a folder of PNGs.

use crate::canvas::{person_colour, Canvas, Rgb};
use crate::font::{draw_text, text_width};
use crate::{RenderError, Result};
use potr3d_core::formats::{write_atomic, Poses3dFile, Tracks2d};
use potr3d_core::BODY15;
use std::path::Path;

const PANEL: usize = 320;
/// The title row above the panels.
const TITLE: usize = 16;
const GAP: usize = 6;
const BACKGROUND: Rgb = [236, 236, 236];
const WHITE: Rgb = [255, 255, 255];
const GRID: Rgb = [210, 210, 210];
const DARK: Rgb = [60, 60, 60];

/// How many frames at most a render holds; longer inputs are subsampled evenly.
pub const MAX_RENDERED_FRAMES: usize = 300;

fn palette() -> Vec<Rgb> {
    let mut p = vec![BACKGROUND, WHITE, GRID, DARK];
    p.extend((0..8).map(person_colour));
    p
}

struct Bounds {
    lo: [f32; 3],
    size: f32,
}

fn bounds(poses: &Poses3dFile) -> Bounds {
    let (mut lo, mut hi) = ([f32::INFINITY; 3], [f32::NEG_INFINITY; 3]);
    for q in poses.frames.iter().flat_map(|f| f.people.iter().flat_map(|p| p.joints.iter())) {
        if q.iter().all(|v| v.is_finite()) {
            for i in 0..3 {
                lo[i] = lo[i].min(q[i]);
                hi[i] = hi[i].max(q[i]);
            }
        }
    }
    if !lo[0].is_finite() {
        return Bounds { lo: [-1.0, -1.0, 0.0], size: 2.0 };
    }
    let size = (0..3).map(|i| hi[i] - lo[i]).fold(0.5f32, f32::max) * 1.1;
    let centre = [(lo[0] + hi[0]) / 2.0, (lo[1] + hi[1]) / 2.0, (lo[2] + hi[2]) / 2.0];
    Bounds { lo: [centre[0] - size / 2.0, centre[1] - size / 2.0, centre[2] - size / 2.0], size }
}

fn draw_skeleton(c: &mut Canvas, pts: &[(f32, f32)], valid: &[bool], colour: Rgb) {
    for k in 1..pts.len().min(BODY15.len()) {
        let p = BODY15.parents[k] as usize;
        if valid[k] && valid[p] {
            c.line(pts[p].0, pts[p].1, pts[k].0, pts[k].1, 2.0, colour);
        }
    }
    for (k, &(x, y)) in pts.iter().enumerate() {
        if valid[k] {
            c.disc(x, y, 2.5, colour);
        }
    }
}

fn panel_frame(c: &mut Canvas, x0: usize, y0: usize) {
    c.fill_rect(x0 as f32, y0 as f32, (x0 + PANEL - 1) as f32, (y0 + PANEL - 1) as f32, WHITE);
}

/// The quarter lines of the 2D panel.
fn quarter_grid(c: &mut Canvas, x0: usize, y0: usize) {
    for i in 1..4 {
        let o = (i * PANEL / 4) as f32;
        c.line(x0 as f32 + o, y0 as f32, x0 as f32 + o, (y0 + PANEL) as f32, 1.0, GRID);
        c.line(x0 as f32, y0 as f32 + o, (x0 + PANEL) as f32, y0 as f32 + o, 1.0, GRID);
    }
}

/// A line at every whole metre of a 3D panel (`ha`, `va`: the camera axes across and down the
/// panel; `flip_v` when the panel's down is the axis' decrease, as in the top view), labelled
/// in metres along the panel's left and bottom edges, and a 1 m scale bar.
fn metre_grid(c: &mut Canvas, x0: usize, y0: usize, b: &Bounds, ha: usize, va: usize, flip_v: bool) {
    let px = |v: f32, axis: usize| (v - b.lo[axis]) / b.size * PANEL as f32;
    let (x0f, y0f, p) = (x0 as f32, y0 as f32, PANEL as f32);
    for m in b.lo[ha].ceil() as i64..=(b.lo[ha] + b.size).floor() as i64 {
        let x = x0f + px(m as f32, ha);
        c.line(x, y0f, x, y0f + p, 1.0, GRID);
        draw_text(c, x + 2.0, y0f + p - 9.0, &m.to_string(), 1, DARK);
    }
    for m in b.lo[va].ceil() as i64..=(b.lo[va] + b.size).floor() as i64 {
        let y = if flip_v { y0f + p - px(m as f32, va) } else { y0f + px(m as f32, va) };
        c.line(x0f, y, x0f + p, y, 1.0, GRID);
        draw_text(c, x0f + 2.0, y + 2.0, &m.to_string(), 1, DARK);
    }
    // The scale bar: 1 m at the panel's scale, bottom right.
    let len = p / b.size;
    let (bx, by) = (x0f + p - 12.0 - len, y0f + p - 14.0);
    c.line(bx, by, bx + len, by, 2.0, DARK);
    draw_text(c, bx + len / 2.0 - 6.0, by - 12.0, "1 M", 2, DARK);
}

/// The picture's size: four panels side by side under a title row.
const WIDTH: usize = 4 * PANEL + 5 * GAP;
const HEIGHT: usize = TITLE + PANEL + 2 * GAP;

/// One picture: [2D input | front (x, y) | side (z, y) | top (x, z)], titled, with a metre
/// grid, labels and a scale bar in the 3D views and every person's id in its colour.
fn draw(tracks: &Tracks2d, poses: &Poses3dFile, fi: usize, b: &Bounds, threshold: f32) -> Canvas {
    let mut c = Canvas::new(WIDTH, HEIGHT, BACKGROUND);
    let x_of = |i: usize| GAP + i * (PANEL + GAP);
    const TOP: usize = GAP + TITLE;
    let titles = ["2D INPUT", "FRONT: X RIGHT, Y DOWN", "SIDE: Z AWAY, Y DOWN", "TOP: X RIGHT, Z AWAY"];
    for i in 0..4 {
        panel_frame(&mut c, x_of(i), TOP);
        draw_text(&mut c, x_of(i) as f32, GAP as f32, titles[i], 2, DARK);
    }
    draw_text(
        &mut c,
        (WIDTH - GAP - text_width(&format!("FRAME {}", tracks.frames[fi].frame), 2)) as f32,
        GAP as f32,
        &format!("FRAME {}", tracks.frames[fi].frame),
        2,
        DARK,
    );
    quarter_grid(&mut c, x_of(0), TOP);
    metre_grid(&mut c, x_of(1), TOP, b, 0, 1, false);
    metre_grid(&mut c, x_of(2), TOP, b, 2, 1, false);
    metre_grid(&mut c, x_of(3), TOP, b, 0, 2, true);
    let clip_to =
        |c: &mut Canvas, i: usize| c.clip = Some((x_of(i) as i64, TOP as i64, (x_of(i) + PANEL - 1) as i64, (TOP + PANEL - 1) as i64));
    // 2D input, the image scaled into the panel.
    let s = PANEL as f32 / tracks.image.width.max(tracks.image.height);
    clip_to(&mut c, 0);
    for p in &tracks.frames[fi].people {
        let pts: Vec<(f32, f32)> = p.keypoints.iter().map(|k| (x_of(0) as f32 + k.x * s, TOP as f32 + k.y * s)).collect();
        let valid: Vec<bool> = p.keypoints.iter().map(|k| k.score >= threshold).collect();
        draw_skeleton(&mut c, &pts, &valid, person_colour(p.id));
        label_person(&mut c, &pts, &valid, p.id);
    }
    // 3D views, one scale for all of them and for the whole video.
    let to_px = |v: f32, axis: usize| (v - b.lo[axis]) / b.size * PANEL as f32;
    for p in &poses.frames[fi].people {
        let colour = person_colour(p.id);
        let valid = vec![true; p.joints.len()];
        type Projection<'a> = Box<dyn Fn(&[f32; 3]) -> (f32, f32) + 'a>;
        let views: [(usize, Projection); 3] = [
            (1, Box::new(|q| (to_px(q[0], 0), to_px(q[1], 1)))),
            (2, Box::new(|q| (to_px(q[2], 2), to_px(q[1], 1)))),
            (3, Box::new(|q| (to_px(q[0], 0), PANEL as f32 - to_px(q[2], 2)))),
        ];
        for (i, view) in views.iter() {
            clip_to(&mut c, *i);
            let pts: Vec<(f32, f32)> = p
                .joints
                .iter()
                .map(|q| {
                    let (x, y) = view(q);
                    (x_of(*i) as f32 + x, TOP as f32 + y)
                })
                .collect();
            draw_skeleton(&mut c, &pts, &valid, colour);
            label_person(&mut c, &pts, &valid, p.id);
        }
    }
    c.clip = None;
    c
}

/// "ID n" in the person's colour above its highest valid keypoint.
fn label_person(c: &mut Canvas, pts: &[(f32, f32)], valid: &[bool], id: i64) {
    let top = pts.iter().zip(valid).filter(|(_, v)| **v).map(|(p, _)| *p).min_by(|a, b| a.1.total_cmp(&b.1));
    if let Some((x, y)) = top {
        draw_text(c, x - 10.0, y - 14.0, &format!("ID {id}"), 2, person_colour(id));
    }
}

fn frames_to_render(n: usize) -> Vec<usize> {
    if n <= MAX_RENDERED_FRAMES {
        (0..n).collect()
    } else {
        (0..MAX_RENDERED_FRAMES).map(|i| i * n / MAX_RENDERED_FRAMES).collect()
    }
}

/// Renders to `out`: an animated GIF when it ends in `.gif`, otherwise a folder of PNGs.
pub fn render(tracks: &Tracks2d, poses: &Poses3dFile, out: &Path, threshold: f32) -> Result<usize> {
    if tracks.frames.len() != poses.frames.len() {
        return Err(RenderError::Mismatch(format!("{} input frames but {} output frames", tracks.frames.len(), poses.frames.len())));
    }
    let b = bounds(poses);
    let picks = frames_to_render(tracks.frames.len());
    let is_gif = out.extension().map(|e| e.eq_ignore_ascii_case("gif")).unwrap_or(false);
    if is_gif {
        let pal = palette();
        let flat: Vec<u8> = pal.iter().flatten().copied().collect();
        let (width, height) = (WIDTH, HEIGHT);
        let mut bytes = Vec::new();
        {
            let mut enc = gif::Encoder::new(&mut bytes, width as u16, height as u16, &flat).map_err(|e| RenderError::Gif(e.to_string()))?;
            enc.set_repeat(gif::Repeat::Infinite).map_err(|e| RenderError::Gif(e.to_string()))?;
            let step = if picks.len() > 1 { picks[1] - picks[0] } else { 1 };
            let delay = ((100.0 * step as f32 / tracks.fps).round() as u16).max(2);
            for &fi in &picks {
                let canvas = draw(tracks, poses, fi, &b, threshold);
                let idx: Vec<u8> = canvas.pixels.iter().map(|p| pal.iter().position(|q| q == p).unwrap_or(0) as u8).collect();
                let mut frame = gif::Frame::from_indexed_pixels(width as u16, height as u16, idx, None);
                frame.delay = delay;
                enc.write_frame(&frame).map_err(|e| RenderError::Gif(e.to_string()))?;
            }
        }
        write_atomic(out, &bytes).map_err(|e| RenderError::file(out, "cannot write", e))?;
    } else {
        std::fs::create_dir_all(out).map_err(|e| RenderError::file(out, "cannot create the folder", e))?;
        for &fi in &picks {
            let canvas = draw(tracks, poses, fi, &b, threshold);
            let path = out.join(format!("frame_{:06}.png", tracks.frames[fi].frame));
            write_atomic(&path, &canvas.to_png()).map_err(|e| RenderError::file(&path, "cannot write", e))?;
        }
    }
    Ok(picks.len())
}
