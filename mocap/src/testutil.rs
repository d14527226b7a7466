//! Test helpers: BVH text for small skeletons built from a node list.

use crate::bvh::Bvh;

/// A test skeleton: (name, parent name, offset, CHANNELS line). A name "X/End" is the End
/// Site of X. Joints must be listed parents first.
pub type Node<'a> = (&'a str, Option<&'a str>, [f32; 3], &'a str);

fn write(nodes: &[Node], at: usize, depth: usize, out: &mut String) {
    let (name, _, off, ch) = nodes[at];
    let pad = "  ".repeat(depth);
    let head = match name.strip_suffix("/End") {
        Some(_) => "End Site".to_string(),
        None if depth == 0 => format!("ROOT {name}"),
        None => format!("JOINT {name}"),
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

pub fn bvh(nodes: &[Node], frames: &[&str]) -> Bvh {
    let mut text = String::from("HIERARCHY\n");
    write(nodes, 0, 0, &mut text);
    text.push_str(&format!("MOTION\nFrames: {}\nFrame Time: 0.0083333\n", frames.len()));
    for f in frames {
        text.push_str(f);
        text.push('\n');
    }
    Bvh::parse(&text, "rig.bvh").unwrap()
}

pub const NONE: &str = "0";

/// The needed joints of the CMU 3ds Max rig in a T-pose, in CMU units; `hip` is the name of
/// the left hip (to break detection).
pub fn cmu_max(hip: &str) -> Vec<Node<'_>> {
    vec![
        ("Hips", None, [0.0, 0.0, 0.0], "6 Xposition Yposition Zposition Zrotation Yrotation Xrotation"),
        (hip, Some("Hips"), [1.0, -2.0, 0.0], NONE),
        ("LeftKnee", Some(hip), [0.0, -7.0, 0.0], NONE),
        ("LeftAnkle", Some("LeftKnee"), [0.0, -7.0, 0.0], NONE),
        ("RightHip", Some("Hips"), [-1.0, -2.0, 0.0], NONE),
        ("RightKnee", Some("RightHip"), [0.0, -7.0, 0.0], NONE),
        ("RightAnkle", Some("RightKnee"), [0.0, -7.0, 0.0], NONE),
        ("Chest", Some("Hips"), [0.0, 4.0, 0.0], NONE),
        ("Head", Some("Chest"), [0.0, 4.0, 0.0], NONE),
        ("Head/End", Some("Head"), [0.0, 2.0, 0.0], NONE),
        ("LeftShoulder", Some("Chest"), [3.0, 2.0, 0.0], NONE),
        ("LeftElbow", Some("LeftShoulder"), [4.0, 0.0, 0.0], NONE),
        ("LeftWrist", Some("LeftElbow"), [3.0, 0.0, 0.0], NONE),
        ("RightShoulder", Some("Chest"), [-3.0, 2.0, 0.0], NONE),
        ("RightElbow", Some("RightShoulder"), [-4.0, 0.0, 0.0], NONE),
        ("RightWrist", Some("RightElbow"), [-3.0, 0.0, 0.0], NONE),
    ]
}

/// The CMU 3ds Max test skeleton with MotionBuilder names (`LeftUpLeg`, `LeftArm`, ...).
pub fn cmu_mb() -> Vec<Node<'static>> {
    const NAMES: [(&str, &str); 12] = [
        ("LeftHip", "LeftUpLeg"),
        ("LeftKnee", "LeftLeg"),
        ("LeftAnkle", "LeftFoot"),
        ("RightHip", "RightUpLeg"),
        ("RightKnee", "RightLeg"),
        ("RightAnkle", "RightFoot"),
        ("LeftShoulder", "LeftArm"),
        ("LeftElbow", "LeftForeArm"),
        ("LeftWrist", "LeftHand"),
        ("RightShoulder", "RightArm"),
        ("RightElbow", "RightForeArm"),
        ("RightWrist", "RightHand"),
    ];
    let rename = |n: &'static str| NAMES.iter().find(|(a, _)| *a == n).map(|(_, b)| *b).unwrap_or(n);
    cmu_max("LeftHip").into_iter().map(|(n, p, o, c)| (rename(n), p.map(rename), o, c)).collect()
}
