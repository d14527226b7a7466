//! A self-contained HTML viewer of lifted poses: one file, the poses and the script inlined, no
//! network. It plays the 3D skeletons on a canvas with a metre grid on the ground, orbit (drag),
//! zoom (wheel), a frame slider, play / pause, and person ids in their colours.
//!
//! The page keeps what it drew last in `<pre id="state">` (the frame, and each person's id and
//! projected pelvis and head in canvas pixels), so that a test driving a real browser can see
//! the skeletons move; `#frame=N` in the URL opens frame N.

use crate::canvas::person_colour;
use potr3d_core::formats::Poses3dFile;

/// The viewer page of `poses` (`title` shown at the top).
pub fn viewer_html(poses: &Poses3dFile, title: &str) -> String {
    let data = serde_json::json!({
        "joints": poses.joints,
        "parents": poses.parents,
        "fps": poses.fps,
        "model": poses.model.name,
        "frames": poses.frames.iter().map(|f| serde_json::json!({
            "frame": f.frame,
            "people": f.people.iter().map(|p| serde_json::json!({
                "id": p.id,
                "joints": p.joints.iter().map(|q| q.iter().map(|&v| (v as f64 * 1e4).round() / 1e4).collect::<Vec<f64>>()).collect::<Vec<_>>(),
            })).collect::<Vec<_>>(),
        })).collect::<Vec<_>>(),
    });
    let colours: Vec<String> = (0..8)
        .map(|i| {
            let [r, g, b] = person_colour(i);
            format!("\"rgb({r},{g},{b})\"")
        })
        .collect();
    // `</` never appears inside the inlined JSON's strings (joint and model names are ours), but
    // escape it anyway so no data can close the script element.
    let json = data.to_string().replace("</", "<\\/");
    TEMPLATE.replace("__TITLE__", &html_escape(title)).replace("__COLOURS__", &colours.join(",")).replace("__DATA__", &json)
}

fn html_escape(s: &str) -> String {
    s.replace('&', "&amp;").replace('<', "&lt;").replace('>', "&gt;").replace('"', "&quot;")
}

const TEMPLATE: &str = r###"<!DOCTYPE html>
<html><head><meta charset="utf-8"><title>potr3d: __TITLE__</title>
<style>
body { font: 14px sans-serif; margin: 0; background: #f4f4f4; }
#bar { padding: 8px; display: flex; gap: 12px; align-items: center; }
#slider { flex: 1; }
canvas { display: block; background: #fff; cursor: grab; }
#state { display: none; }
</style></head>
<body>
<div id="bar"><b>__TITLE__</b><button id="play">play</button><input id="slider" type="range" min="0" value="0"><span id="label"></span></div>
<canvas id="view" width="1280" height="720"></canvas>
<pre id="state"></pre>
<script>
const DATA = __DATA__;
const COLOURS = [__COLOURS__];
const canvas = document.getElementById("view"), ctx = canvas.getContext("2d");
const slider = document.getElementById("slider"), label = document.getElementById("label");
slider.max = Math.max(0, DATA.frames.length - 1);
// The camera looks at the people's centre; yaw and pitch orbit around it.
let yaw = 0.6, pitch = 0.35, dist = 8, fi = 0, playing = false;
const all = DATA.frames.flatMap(f => f.people.flatMap(p => p.joints)).filter(q => q.every(Number.isFinite));
const centre = [0, 1, 2].map(a => all.length ? all.reduce((s, q) => s + q[a], 0) / all.length : 0);
// Ground: the lowest joints (camera y points down, so the largest y).
const ground = all.length ? Math.max(...all.map(q => q[1])) : 1.7;
function colour(id) { return COLOURS[((id % COLOURS.length) + COLOURS.length) % COLOURS.length]; }
// World point (camera space, metres, y down) to canvas pixels, or null behind the eye.
function project(q) {
  const x = q[0] - centre[0], y = q[1] - centre[1], z = q[2] - centre[2];
  const cy = Math.cos(yaw), sy = Math.sin(yaw), cp = Math.cos(pitch), sp = Math.sin(pitch);
  const x1 = cy * x - sy * z, z1 = sy * x + cy * z;
  const y2 = cp * y - sp * z1, z2 = sp * y + cp * z1 + dist;
  if (z2 < 0.1) return null;
  const f = 0.9 * canvas.height;
  return [canvas.width / 2 + f * x1 / z2, canvas.height / 2 + f * y2 / z2];
}
function line(a, b, style, width) {
  const p = project(a), q = project(b);
  if (!p || !q) return;
  ctx.strokeStyle = style; ctx.lineWidth = width;
  ctx.beginPath(); ctx.moveTo(p[0], p[1]); ctx.lineTo(q[0], q[1]); ctx.stroke();
}
function draw() {
  ctx.clearRect(0, 0, canvas.width, canvas.height);
  // A metre grid on the ground, 10 m across, and the axes at its centre.
  const g0 = [Math.round(centre[0]), Math.round(centre[2])];
  for (let i = -5; i <= 5; i++) {
    line([g0[0] + i, ground, g0[1] - 5], [g0[0] + i, ground, g0[1] + 5], "#ddd", 1);
    line([g0[0] - 5, ground, g0[1] + i], [g0[0] + 5, ground, g0[1] + i], "#ddd", 1);
  }
  const o = [g0[0], ground, g0[1]];
  line(o, [o[0] + 1, o[1], o[2]], "#c00", 2);
  line(o, [o[0], o[1] - 1, o[2]], "#0a0", 2);
  line(o, [o[0], o[1], o[2] + 1], "#00c", 2);
  ctx.fillStyle = "#666"; ctx.font = "13px sans-serif";
  const lx = project([o[0] + 1.05, o[1], o[2]]); if (lx) ctx.fillText("x 1 m", lx[0], lx[1]);
  const lz = project([o[0], o[1], o[2] + 1.05]); if (lz) ctx.fillText("z 1 m (away from the camera)", lz[0], lz[1]);
  const f = DATA.frames[fi];
  const state = { frame: f ? f.frame : null, people: [] };
  if (f) {
    for (const p of f.people) {
      const c = colour(p.id);
      DATA.parents.forEach((par, j) => { if (par >= 0) line(p.joints[par], p.joints[j], c, 3); });
      const head = project(p.joints[DATA.joints.indexOf("head")] || p.joints[0]);
      const pelvis = project(p.joints[0]);
      if (head) { ctx.fillStyle = c; ctx.font = "bold 15px sans-serif"; ctx.fillText("id " + p.id, head[0] + 6, head[1] - 6); }
      state.people.push({ id: p.id, pelvis: pelvis, head: head });
    }
  }
  label.textContent = "frame " + (f ? f.frame : "-") + " (" + (fi + 1) + "/" + DATA.frames.length + "), model " + DATA.model + ", drag to orbit, wheel to zoom";
  document.getElementById("state").textContent = JSON.stringify(state);
}
function go(i) { fi = Math.max(0, Math.min(DATA.frames.length - 1, i)); slider.value = fi; draw(); }
slider.addEventListener("input", () => go(+slider.value));
document.getElementById("play").addEventListener("click", e => { playing = !playing; e.target.textContent = playing ? "pause" : "play"; });
setInterval(() => { if (playing) go(fi + 1 < DATA.frames.length ? fi + 1 : 0); }, 1000 / (DATA.fps || 30));
let drag = null;
canvas.addEventListener("mousedown", e => { drag = [e.clientX, e.clientY]; });
window.addEventListener("mouseup", () => { drag = null; });
window.addEventListener("mousemove", e => {
  if (!drag) return;
  yaw += (e.clientX - drag[0]) * 0.01; pitch = Math.max(-1.5, Math.min(1.5, pitch + (e.clientY - drag[1]) * 0.01));
  drag = [e.clientX, e.clientY]; draw();
});
canvas.addEventListener("wheel", e => { e.preventDefault(); dist = Math.max(1, dist * (e.deltaY > 0 ? 1.1 : 0.9)); draw(); });
const m = /frame=(\d+)/.exec(location.hash);
go(m ? +m[1] : 0);
</script></body></html>
"###;

#[cfg(test)]
mod tests {
    use super::*;
    use potr3d_core::formats::{CameraRecord, Frame3d, ModelRecord, Person3d};

    #[test]
    fn the_page_holds_the_poses_and_no_network_reference() {
        let poses = Poses3dFile {
            format: "potr3d.poses3d.v1".into(),
            joints: vec!["pelvis".into(), "head".into()],
            parents: vec![-1, 0],
            units: "m".into(),
            axes: "camera: x right, y down, z forward".into(),
            camera: CameraRecord { fx: 1.0, fy: 1.0, cx: 0.0, cy: 0.0, width: 2.0, height: 2.0, source: "input".into() },
            fps: 30.0,
            model: ModelRecord { name: "m</script>".into(), sha256: "0".into() },
            frames: vec![Frame3d { frame: 7, people: vec![Person3d { id: 3, joints: vec![[0.1, 0.2, 3.0], [0.1, -0.5, 3.0]] }] }],
        };
        let html = viewer_html(&poses, "a <test>");
        assert!(html.contains("\"frame\":7") && html.contains("[0.1,-0.5,3.0]"), "the poses are inlined");
        assert!(html.contains("potr3d: a &lt;test&gt;"));
        assert_eq!(html.matches("</script>").count(), 1, "inlined data cannot close the script");
        for net in ["http://", "https://", "src=", "href="] {
            assert!(!html.contains(net), "{net}: the page loads nothing");
        }
    }
}
