//! Procedural BVH text for the CLI tests (included with `#[path]`).
#![allow(dead_code)]

/// A BVH file of the CMU MotionBuilder rig (the joint names `Rig::detect` knows) walking and
/// turning; `seed` varies speed and turn.
pub fn bvh_text(seed: usize) -> String {
    // (name, parent, offset, channels), parents first; "X/End" is the End Site of X.
    let nodes: [(&str, Option<&str>, [f32; 3], &str); 16] = [
        ("Hips", None, [0.0, 0.0, 0.0], "6 Xposition Yposition Zposition Zrotation Yrotation Xrotation"),
        ("LeftUpLeg", Some("Hips"), [1.0, -2.0, 0.0], "3 Zrotation Yrotation Xrotation"),
        ("LeftLeg", Some("LeftUpLeg"), [0.0, -7.0, 0.0], "3 Zrotation Yrotation Xrotation"),
        ("LeftFoot", Some("LeftLeg"), [0.0, -7.0, 0.0], "0"),
        ("RightUpLeg", Some("Hips"), [-1.0, -2.0, 0.0], "3 Zrotation Yrotation Xrotation"),
        ("RightLeg", Some("RightUpLeg"), [0.0, -7.0, 0.0], "3 Zrotation Yrotation Xrotation"),
        ("RightFoot", Some("RightLeg"), [0.0, -7.0, 0.0], "0"),
        ("Chest", Some("Hips"), [0.0, 4.0, 0.0], "0"),
        ("Head", Some("Chest"), [0.0, 4.0, 0.0], "0"),
        ("Head/End", Some("Head"), [0.0, 2.0, 0.0], ""),
        ("LeftArm", Some("Chest"), [3.0, 2.0, 0.0], "3 Zrotation Yrotation Xrotation"),
        ("LeftForeArm", Some("LeftArm"), [4.0, 0.0, 0.0], "0"),
        ("LeftHand", Some("LeftForeArm"), [3.0, 0.0, 0.0], "0"),
        ("RightArm", Some("Chest"), [-3.0, 2.0, 0.0], "3 Zrotation Yrotation Xrotation"),
        ("RightForeArm", Some("RightArm"), [-4.0, 0.0, 0.0], "0"),
        ("RightHand", Some("RightForeArm"), [-3.0, 0.0, 0.0], "0"),
    ];
    fn write(nodes: &[(&str, Option<&str>, [f32; 3], &str)], at: usize, depth: usize, out: &mut String) {
        let (name, _, off, ch) = nodes[at];
        let pad = "  ".repeat(depth);
        let head = if name.ends_with("/End") {
            "End Site".to_string()
        } else if depth == 0 {
            format!("ROOT {name}")
        } else {
            format!("JOINT {name}")
        };
        out.push_str(&format!("{pad}{head}\n{pad}{{\n{pad}  OFFSET {} {} {}\n", off[0], off[1], off[2]));
        if !name.ends_with("/End") {
            out.push_str(&format!("{pad}  CHANNELS {ch}\n"));
        }
        for (i, n) in nodes.iter().enumerate() {
            if n.1 == Some(name) {
                write(nodes, i, depth + 1, out);
            }
        }
        out.push_str(&format!("{pad}}}\n"));
    }
    let mut text = String::from("HIERARCHY\n");
    write(&nodes, 0, 0, &mut text);
    let frames = 61;
    text.push_str(&format!("MOTION\nFrames: {frames}\nFrame Time: 0.0333333\n"));
    let speed = 0.5 + 0.05 * seed as f32;
    for f in 0..frames {
        let t = f as f32 / 30.0;
        let swing = 30.0 * (6.0 * speed * t).sin();
        // Root: position (x forward, y height 17 units, z), rotation Z Y X; then per joint Z Y X.
        let mut v = vec![t * speed * 20.0, 17.0, 0.0, 0.0, seed as f32 * 20.0 + 10.0 * t, 0.0];
        v.extend([0.0, 0.0, swing, 0.0, 0.0, swing.abs() * 0.5]); // left hip, knee
        v.extend([0.0, 0.0, -swing, 0.0, 0.0, swing.abs() * 0.5]); // right hip, knee
        v.extend([70.0, 0.0, -swing * 0.5, -70.0, 0.0, swing * 0.5]); // arms
        text.push_str(&v.iter().map(|x| format!("{x:.3}")).collect::<Vec<_>>().join(" "));
        text.push('\n');
    }
    text
}
