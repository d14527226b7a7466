//! A picture of generated clips: per clip, the 2D view of its middle frame (what the model
//! sees, occluded and dropped joints marked) beside a top view of the scene (camera, field of
//! view, fitted ground plane, every person's root path and middle-frame pose).

use crate::canvas::{person_colour, Canvas, Rgb};
use potr3d_augment::geometry::{add, scale};
use potr3d_augment::{Clip, Visibility, K};
use potr3d_core::BODY15;

const PANEL: f32 = 420.0;
const GAP: f32 = 12.0;
const GREY: Rgb = [150, 150, 150];
const DARK: Rgb = [40, 40, 40];

/// Renders up to `clips.len()` rows. Legend: filled dot = visible joint; ring in the person's
/// colour = self-occluded; black ring = occluded by another person; grey cross = dropped (confidence 0,
/// masked); thin grey line in the 2D view = the root's path over the clip.
pub fn render(clips: &[Clip]) -> Canvas {
    let rows = clips.len().max(1);
    let width = (2.0 * PANEL + 3.0 * GAP) as usize;
    let height = (rows as f32 * (PANEL + GAP) + GAP) as usize;
    let mut c = Canvas::new(width, height, [250, 250, 250]);
    for (row, clip) in clips.iter().enumerate() {
        let y0 = GAP + row as f32 * (PANEL + GAP);
        c.clip = Some((GAP as i64, y0 as i64, (GAP + PANEL) as i64, (y0 + PANEL) as i64));
        draw_view(&mut c, clip, GAP, y0);
        let x1 = 2.0 * GAP + PANEL;
        c.clip = Some((x1 as i64, y0 as i64, (x1 + PANEL) as i64, (y0 + PANEL) as i64));
        draw_top(&mut c, clip, x1, y0);
        c.clip = None;
    }
    c
}

fn draw_view(c: &mut Canvas, clip: &Clip, x0: f32, y0: f32) {
    let s = PANEL / clip.image.width.max(clip.image.height);
    let (w, h) = (clip.image.width * s, clip.image.height * s);
    c.fill_rect(x0, y0, x0 + w, y0 + h, [255, 255, 255]);
    for (a, b) in
        [(x0, y0), (x0 + w, y0), (x0 + w, y0 + h), (x0, y0 + h)].windows(2).map(|p| (p[0], p[1])).chain([((x0, y0 + h), (x0, y0))])
    {
        c.line(a.0, a.1, b.0, b.1, 1.0, DARK);
    }
    let tm = clip.t / 2;
    let at = |kp: [f32; 2]| (x0 + kp[0] * s, y0 + kp[1] * s);
    for n in 0..clip.persons {
        let colour = person_colour(n as i64 + 1);
        for t in 1..clip.t {
            let (a, b) = (at(clip.keypoint(t - 1, n, 0)), at(clip.keypoint(t, n, 0)));
            c.line(a.0, a.1, b.0, b.1, 1.0, GREY);
        }
        let valid = |k: usize| clip.confidence[clip.index_of(tm, n, k)] > 0.0;
        for k in 1..K {
            let p = BODY15.parents[k] as usize;
            if valid(k) && valid(p) {
                let (a, b) = (at(clip.keypoint(tm, n, p)), at(clip.keypoint(tm, n, k)));
                c.line(a.0, a.1, b.0, b.1, 2.0, colour);
            }
        }
        for k in 0..K {
            let (x, y) = at(clip.keypoint(tm, n, k));
            let i = clip.index_of(tm, n, k);
            if !valid(k) {
                c.line(x - 3.0, y - 3.0, x + 3.0, y + 3.0, 1.5, GREY);
                c.line(x - 3.0, y + 3.0, x + 3.0, y - 3.0, 1.5, GREY);
                continue;
            }
            match clip.visibility[i] {
                Visibility::Visible => c.disc(x, y, 2.5, colour),
                Visibility::SelfOccluded => c.ring(x, y, 4.0, 1.5, colour),
                Visibility::OccludedByOther => c.ring(x, y, 4.5, 1.8, [0, 0, 0]),
            }
        }
    }
}

fn draw_top(c: &mut Canvas, clip: &Clip, x0: f32, y0: f32) {
    c.fill_rect(x0, y0, x0 + PANEL, y0 + PANEL, [255, 255, 255]);
    // World window: x in [-span/2, span/2], z in [0, span], camera at the bottom centre.
    let mut span: f32 = 6.0;
    for t in 0..clip.t {
        for n in 0..clip.persons {
            let r = clip.joint(t, n, 0);
            span = span.max(r[2] * 1.15).max(2.3 * r[0].abs());
        }
    }
    let px = |p: [f32; 3]| (x0 + PANEL / 2.0 + p[0] / span * PANEL, y0 + PANEL - 8.0 - p[2] / span * (PANEL - 16.0));
    // Field of view.
    let half = (clip.intrinsics.cx.max(clip.image.width - clip.intrinsics.cx)) / clip.intrinsics.fx;
    let cam = px([0.0, 0.0, 0.0]);
    for sgn in [-1.0, 1.0] {
        let far = px([sgn * half * span, 0.0, span]);
        c.line(cam.0, cam.1, far.0, far.1, 1.0, GREY);
    }
    // The ground plane: a grid of lines along b1 and b2 through its centroid.
    let pl = clip.plane;
    for i in -10..=10 {
        let off = i as f32 * span / 10.0;
        for (dir, across) in [(pl.b1, pl.b2), (pl.b2, pl.b1)] {
            let centre = add(pl.centroid, scale(across, off));
            let (a, b) = (px(add(centre, scale(dir, -span))), px(add(centre, scale(dir, span))));
            c.line(a.0, a.1, b.0, b.1, 1.0, [200, 225, 200]);
        }
    }
    c.fill_rect(cam.0 - 5.0, cam.1 - 5.0, cam.0 + 5.0, cam.1 + 5.0, DARK);
    for n in 0..clip.persons {
        let colour = person_colour(n as i64 + 1);
        for t in 1..clip.t {
            let (a, b) = (px(clip.joint(t - 1, n, 0)), px(clip.joint(t, n, 0)));
            c.line(a.0, a.1, b.0, b.1, 1.5, GREY);
        }
        let tm = clip.t / 2;
        for k in 1..K {
            let p = BODY15.parents[k] as usize;
            let (a, b) = (px(clip.joint(tm, n, p)), px(clip.joint(tm, n, k)));
            c.line(a.0, a.1, b.0, b.1, 2.0, colour);
        }
    }
}
