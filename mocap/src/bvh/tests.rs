//! The reader's tests: valid files in the shapes met in practice, and one test per error.

use super::*;

/// A valid two-joint file; the error tests break one thing in it at a time, so each of them
/// has this parse as its negative control.
const SMALL: &str = "HIERARCHY
ROOT Hips
{
  OFFSET 0 0 0
  CHANNELS 6 Xposition Yposition Zposition Zrotation Xrotation Yrotation
  JOINT Chest
  {
    OFFSET 0 10 0
    CHANNELS 3 Yrotation Xrotation Zrotation
    End Site
    {
      OFFSET 0 5 0
    }
  }
}
MOTION
Frames: 2
Frame Time: 0.0333333
1 2 3 0 0 0 0 0 0
4 5 6 10 20 30 40 50 60
";

fn parse_err(text: &str) -> MocapError {
    Bvh::parse(text, "t.bvh").expect_err("must not parse")
}

#[test]
fn parses_hierarchy_channels_and_frames() {
    let b = Bvh::parse(SMALL, "t.bvh").unwrap();
    let names: Vec<&str> = b.joints().iter().map(|j| j.name.as_str()).collect();
    assert_eq!(names, ["Hips", "Chest", "End Site"]);
    assert_eq!(b.joints()[1].parent, Some(0));
    assert_eq!(b.joints()[2].parent, Some(1));
    assert!(b.joints()[2].end_site && !b.joints()[1].end_site);
    assert_eq!(b.joints()[1].offset, [0.0, 10.0, 0.0]);
    assert_eq!(b.joints()[1].channels, [Channel::Yrotation, Channel::Xrotation, Channel::Zrotation]);
    assert_eq!(b.joints()[1].first_channel, 6);
    assert_eq!(b.channel_count(), 9);
    assert_eq!(b.frame_count(), 2);
    assert_eq!(b.frame(1), &[4.0, 5.0, 6.0, 10.0, 20.0, 30.0, 40.0, 50.0, 60.0]);
    assert!((b.fps() - 30.0).abs() < 1e-3);
    assert_eq!(b.find("Chest"), Some(1));
    assert_eq!(b.find("End Site"), None);
    assert_eq!(b.end_site_of(1), Some(2));
    assert_eq!(b.end_site_of(0), None);
    assert_eq!(b.joints()[1].line, 6);
}

#[test]
fn tolerates_crlf_tabs_spacing_and_brace_placement() {
    let text = "HIERARCHY\r\nROOT\tMy Root {\r\n\tOFFSET\t0.5  0\t-1e1\r\n  CHANNELS 3 zrotation XROTATION Yrotation   \r\n\tEnd Site {\r\n OFFSET 1 2 3 } }\r\nMOTION\r\nFrames:2\r\nFrame Time:\t0.008333\r\n\r\n 1\t2  3 \r\n4 5 6\r\n\r\n";
    let b = Bvh::parse(text, "crlf.bvh").unwrap();
    assert_eq!(b.joints()[0].name, "My Root");
    assert_eq!(b.joints()[0].offset, [0.5, 0.0, -10.0]);
    assert_eq!(b.joints()[0].channels, [Channel::Zrotation, Channel::Xrotation, Channel::Yrotation]);
    assert_eq!(b.joints()[1].offset, [1.0, 2.0, 3.0]);
    assert_eq!(b.frame_count(), 2);
    assert_eq!(b.frame(0), &[1.0, 2.0, 3.0]);
    assert!((b.fps() - 120.0).abs() < 0.01);
}

#[test]
fn byte_order_mark_is_skipped() {
    let b = Bvh::parse(&format!("\u{feff}{SMALL}"), "bom.bvh").unwrap();
    assert_eq!(b.frame_count(), 2);
}

#[test]
fn multiple_roots_and_channel_free_joints() {
    let text = "HIERARCHY\nROOT A\n{\nOFFSET 0 0 0\nCHANNELS 0\n}\nROOT B\n{\nOFFSET 1 0 0\nCHANNELS 1 Xposition\n}\nMOTION\nFrames: 1\nFrame Time: 0.1\n7\n";
    let b = Bvh::parse(text, "t.bvh").unwrap();
    assert_eq!(b.joints().len(), 2);
    assert_eq!(b.joints()[1].parent, None);
    assert_eq!(b.joints()[1].first_channel, 0);
    assert_eq!(b.frame(0), &[7.0]);
}

fn assert_error_at(text: &str, line: usize, needle: &str) {
    let e = parse_err(text);
    let msg = e.to_string();
    assert_eq!(e.line(), Some(line), "{msg}");
    assert!(msg.starts_with(&format!("t.bvh:{line}: ")), "{msg}");
    assert!(msg.contains(needle), "`{msg}` lacks `{needle}`");
}

#[test]
fn wrong_value_count_names_the_frame_line() {
    let text = SMALL.replace("4 5 6 10 20 30 40 50 60", "4 5 6 10 20 30 40 50");
    assert_error_at(&text, 20, "expected 9 channel values, found 8");
    let text = SMALL.replace("4 5 6 10 20 30 40 50 60", "4 5 6 10 20 30 40 50 60 70");
    assert_error_at(&text, 20, "expected 9 channel values, found 10");
}

#[test]
fn truncated_motion_is_an_error() {
    let text = SMALL.replace("4 5 6 10 20 30 40 50 60\n", "");
    assert_error_at(&text, 19, "file ends after 1 of the 2 frames declared on line 17");
    let text = SMALL.replace("Frames: 2", "Frames: 3");
    assert_error_at(&text, 20, "file ends after 2 of the 3 frames");
    let text = SMALL.replace("Frames: 2", "Frames: 1");
    assert_error_at(&text, 20, "more frame lines than `Frames: 1` (line 17)");
    // Cut inside the hierarchy.
    let text: String = SMALL.lines().take(9).collect::<Vec<_>>().join("\n");
    assert_error_at(&text, 9, "file ends inside `Chest` (line 6)");
    let text: String = SMALL.lines().take(15).collect::<Vec<_>>().join("\n");
    assert_error_at(&text, 15, "file ends before `MOTION`");
    let text: String = SMALL.lines().take(16).collect::<Vec<_>>().join("\n");
    assert_error_at(&text, 16, "file ends after `MOTION`");
}

#[test]
fn bad_numbers_name_line_joint_and_channel() {
    let text = SMALL.replace("4 5 6 10 20 30 40 50 60", "4 5 6 10 20 30 4O 50 60");
    assert_error_at(&text, 20, "bad number `4O` (value 7 of 9, Yrotation of `Chest`)");
    let text = SMALL.replace("4 5 6 10 20 30 40 50 60", "4 5 6 10 NaN 30 40 50 60");
    assert_error_at(&text, 20, "bad number `NaN`");
    let text = SMALL.replace("OFFSET 0 10 0", "OFFSET 0 1x 0");
    assert_error_at(&text, 8, "bad number `1x` (OFFSET)");
    let text = SMALL.replace("OFFSET 0 10 0", "OFFSET 0 10");
    assert_error_at(&text, 8, "expected 3 numbers after `OFFSET`, found 2");
    let text = SMALL.replace("Frame Time: 0.0333333", "Frame Time: 0");
    assert_error_at(&text, 18, "bad frame time `0`");
    let text = SMALL.replace("Frame Time: 0.0333333", "Frame Time: 1e300");
    assert_error_at(&text, 18, "bad frame time `1e300`");
    let text = SMALL.replace("Frames: 2", "Frames: two");
    assert_error_at(&text, 17, "bad frame count `two`");
}

#[test]
fn structural_errors_name_the_line() {
    let text = SMALL.replace("    End Site", "    Ending Site");
    assert_error_at(&text, 10, "unknown keyword `Ending`");
    let text = SMALL.replace("CHANNELS 3 Yrotation", "CHANNELS 3 Wrotation");
    assert_error_at(&text, 9, "unknown channel `Wrotation`");
    let text = SMALL.replace("CHANNELS 3 Yrotation Xrotation", "CHANNELS 3 Xrotation Xrotation");
    assert_error_at(&text, 9, "channel `Xrotation` listed twice");
    let text = SMALL.replace("CHANNELS 3 Yrotation", "CHANNELS 4 Yrotation");
    assert_error_at(&text, 9, "`CHANNELS 4` lists 3 channel names");
    let text = SMALL.replace("CHANNELS 3 Yrotation", "CHANNELS 7 Yrotation");
    assert_error_at(&text, 9, "bad channel count `7`");
    let text = SMALL.replace("  JOINT Chest\n  {", "  JOINT Chest\n  OFFSET 1 1 1");
    assert_error_at(&text, 7, "expected `{` to open `Chest`, found `OFFSET`");
    let text = SMALL.replace("    OFFSET 0 10 0\n", "");
    assert_error_at(&text, 13, "`Chest` (line 6) has no `OFFSET`");
    let text = SMALL.replace("}\nMOTION", "MOTION");
    assert_error_at(&text, 15, "`MOTION` while `Hips` (line 2) is still open");
    let text = SMALL.replace("HIERARCHY", "HIERARCHIE");
    assert_error_at(&text, 1, "expected `HIERARCHY`");
    let text = SMALL.replace("      OFFSET 0 5 0", "      OFFSET 0 5 0\n      CHANNELS 1 Xrotation");
    assert_error_at(&text, 13, "`CHANNELS` in an `End Site`");
    assert_error_at("", 1, "empty file");
    assert_error_at("HIERARCHY\nMOTION\nFrames: 0\nFrame Time: 1\n", 2, "no `ROOT` before `MOTION`");
}

#[test]
fn refuses_absurd_sizes_before_allocating() {
    // 10^9 frames x 9 channels: refused from the header alone.
    let text = SMALL.replace("Frames: 2", "Frames: 1000000000");
    let e = parse_err(&text);
    assert!(matches!(e, MocapError::TooLarge { .. }), "{e}");
    assert!(e.to_string().contains("line 17"), "{e}");
    // Below the caps but far more than the text holds: an ordinary truncation error.
    let text = SMALL.replace("Frames: 2", "Frames: 9000000");
    assert_error_at(&text, 20, "2 of the 9000000 frames");
    // Deep nesting does not overflow the stack; the joint cap stops it.
    let mut deep = String::from("HIERARCHY\nROOT r\n{\nOFFSET 0 0 0\n");
    for _ in 0..(MAX_JOINTS + 10) {
        deep.push_str("JOINT j\n{\nOFFSET 0 0 0\n");
    }
    assert!(matches!(parse_err(&deep), MocapError::TooLarge { .. }));
}

#[test]
fn zero_frames_parse() {
    let text = SMALL.replace("Frames: 2", "Frames: 0").replace("1 2 3 0 0 0 0 0 0\n4 5 6 10 20 30 40 50 60\n", "");
    let b = Bvh::parse(&text, "t.bvh").unwrap();
    assert_eq!(b.frame_count(), 0);
}

#[test]
fn truncated_and_mangled_files_never_panic() {
    // Every prefix, and a few thousand single-byte corruptions (seeded, so reproducible):
    // each either parses (and then runs through forward kinematics) or is an error.
    let run = |text: &str| {
        if let Ok(b) = Bvh::parse(text, "m.bvh") {
            b.world_positions(crate::fk::OffsetMode::Replace);
        }
    };
    for i in 0..=SMALL.len() {
        run(&SMALL[..i]);
    }
    let alphabet = b" \t\n\r{}0123456789.-eE+xNaIfOFSETJiMR";
    let mut state = 0x2545_f491_4f6c_dd1du64;
    let mut next = move || {
        state ^= state << 13;
        state ^= state >> 7;
        state ^= state << 17;
        state
    };
    for _ in 0..5000 {
        let mut bytes = SMALL.as_bytes().to_vec();
        for _ in 0..1 + next() % 3 {
            let at = (next() % bytes.len() as u64) as usize;
            bytes[at] = alphabet[(next() % alphabet.len() as u64) as usize];
        }
        run(&String::from_utf8(bytes).unwrap());
    }
}

#[test]
fn read_names_the_path() {
    let e = Bvh::read("/nonexistent/dir/x.bvh").unwrap_err();
    assert!(matches!(e, MocapError::Io { .. }));
    assert!(e.to_string().starts_with("/nonexistent/dir/x.bvh: "), "{e}");
}
