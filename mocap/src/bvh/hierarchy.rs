//! The `HIERARCHY` section: the joint tree, read with an explicit stack.

use super::{Channel, Joint, MAX_JOINTS};
use crate::error::MocapError;

fn parse_number(tok: &str, file: &str, line: usize, what: &str) -> Result<f32, MocapError> {
    match tok.parse::<f32>() {
        Ok(v) if v.is_finite() => Ok(v),
        _ => Err(MocapError::parse(file, line, format!("bad number `{tok}` ({what})"))),
    }
}

/// Parses everything before `MOTION`. Returns the joints and the index of the `MOTION` line.
pub(super) fn parse_hierarchy(lines: &[&str], file: &str) -> Result<(Vec<Joint>, usize), MocapError> {
    let mut joints: Vec<Pending> = Vec::new();
    // Open joints, innermost last.
    let mut stack: Vec<usize> = Vec::new();
    // A ROOT/JOINT/End Site whose `{` has not been seen yet.
    let mut pending_open: Option<usize> = None;
    let mut seen_header = false;

    for (idx, raw) in lines.iter().enumerate() {
        let line = idx + 1;
        let toks: Vec<&str> = raw.split_ascii_whitespace().collect();
        let mut i = 0;
        while i < toks.len() {
            let tok = toks[i];
            i += 1;
            if !seen_header {
                if tok != "HIERARCHY" {
                    return Err(MocapError::parse(file, line, format!("expected `HIERARCHY`, found `{tok}`")));
                }
                seen_header = true;
                continue;
            }
            if let Some(j) = pending_open {
                if tok != "{" {
                    return Err(MocapError::parse(file, line, format!("expected `{{` to open `{}`, found `{tok}`", joints[j].joint.name)));
                }
                pending_open = None;
                stack.push(j);
                continue;
            }
            let current = stack.last().copied();
            match tok {
                "ROOT" | "JOINT" => {
                    if tok == "ROOT" && current.is_some() {
                        return Err(MocapError::parse(file, line, "`ROOT` inside another joint (missing `}`?)"));
                    }
                    if tok == "JOINT" {
                        match current {
                            None => return Err(MocapError::parse(file, line, "`JOINT` outside any `ROOT`")),
                            Some(c) if joints[c].joint.end_site => {
                                return Err(MocapError::parse(file, line, "`JOINT` inside an `End Site`"))
                            }
                            _ => {}
                        }
                    }
                    // The name is the rest of the line up to an optional `{`.
                    let mut name_toks = Vec::new();
                    let mut opened = false;
                    while i < toks.len() {
                        let t = toks[i];
                        i += 1;
                        if t == "{" {
                            opened = true;
                            break;
                        }
                        name_toks.push(t);
                    }
                    if name_toks.is_empty() {
                        return Err(MocapError::parse(file, line, format!("`{tok}` without a joint name")));
                    }
                    let j = push_joint(&mut joints, file, line, name_toks.join(" "), current, false)?;
                    if opened {
                        stack.push(j);
                    } else {
                        pending_open = Some(j);
                    }
                }
                "End" => {
                    if toks.get(i) != Some(&"Site") {
                        return Err(MocapError::parse(file, line, "expected `End Site`"));
                    }
                    i += 1;
                    let parent = match current {
                        None => return Err(MocapError::parse(file, line, "`End Site` outside any joint")),
                        Some(c) if joints[c].joint.end_site => {
                            return Err(MocapError::parse(file, line, "`End Site` inside an `End Site`"))
                        }
                        Some(c) => c,
                    };
                    let j = push_joint(&mut joints, file, line, "End Site".to_string(), Some(parent), true)?;
                    if toks.get(i) == Some(&"{") {
                        i += 1;
                        stack.push(j);
                    } else {
                        pending_open = Some(j);
                    }
                }
                "OFFSET" => {
                    let Some(c) = current else {
                        return Err(MocapError::parse(file, line, "`OFFSET` outside any joint"));
                    };
                    if joints[c].line_of_offset.is_some() {
                        return Err(MocapError::parse(file, line, format!("second `OFFSET` for `{}`", joints[c].joint.name)));
                    }
                    let args = &toks[i..];
                    if args.len() < 3 {
                        return Err(MocapError::parse(file, line, format!("expected 3 numbers after `OFFSET`, found {}", args.len())));
                    }
                    let mut offset = [0f32; 3];
                    for (k, o) in offset.iter_mut().enumerate() {
                        *o = parse_number(args[k], file, line, "OFFSET")?;
                    }
                    i += 3;
                    joints[c].joint.offset = offset;
                    joints[c].line_of_offset = Some(line);
                }
                "CHANNELS" => {
                    let Some(c) = current else {
                        return Err(MocapError::parse(file, line, "`CHANNELS` outside any joint"));
                    };
                    if joints[c].joint.end_site {
                        return Err(MocapError::parse(file, line, "`CHANNELS` in an `End Site`"));
                    }
                    if joints[c].has_channels {
                        return Err(MocapError::parse(file, line, format!("second `CHANNELS` for `{}`", joints[c].joint.name)));
                    }
                    let Some(count_tok) = toks.get(i) else {
                        return Err(MocapError::parse(file, line, "`CHANNELS` without a count"));
                    };
                    i += 1;
                    let count: usize = match count_tok.parse() {
                        Ok(n) if n <= 6 => n,
                        _ => return Err(MocapError::parse(file, line, format!("bad channel count `{count_tok}` (expected 0 to 6)"))),
                    };
                    let names = &toks[i..];
                    if names.len() < count {
                        return Err(MocapError::parse(file, line, format!("`CHANNELS {count}` lists {} channel names", names.len())));
                    }
                    let mut channels = Vec::with_capacity(count);
                    for name in &names[..count] {
                        let ch =
                            Channel::from_name(name).ok_or_else(|| MocapError::parse(file, line, format!("unknown channel `{name}`")))?;
                        if channels.contains(&ch) {
                            return Err(MocapError::parse(file, line, format!("channel `{name}` listed twice")));
                        }
                        channels.push(ch);
                    }
                    i += count;
                    joints[c].joint.channels = channels;
                    joints[c].has_channels = true;
                }
                "}" => {
                    let Some(c) = stack.pop() else {
                        return Err(MocapError::parse(file, line, "`}` without a matching `{`"));
                    };
                    if joints[c].line_of_offset.is_none() {
                        return Err(MocapError::parse(
                            file,
                            line,
                            format!("`{}` (line {}) has no `OFFSET`", joints[c].joint.name, joints[c].joint.line),
                        ));
                    }
                }
                "MOTION" => {
                    if let Some(&c) = stack.last() {
                        return Err(MocapError::parse(
                            file,
                            line,
                            format!(
                                "`MOTION` while `{}` (line {}) is still open (missing `}}`)",
                                joints[c].joint.name, joints[c].joint.line
                            ),
                        ));
                    }
                    if i < toks.len() {
                        return Err(MocapError::parse(file, line, format!("unexpected `{}` after `MOTION`", toks[i])));
                    }
                    if joints.is_empty() {
                        return Err(MocapError::parse(file, line, "no `ROOT` before `MOTION`"));
                    }
                    let mut out: Vec<Joint> = joints.into_iter().map(|p| p.joint).collect();
                    let mut next = 0;
                    for j in &mut out {
                        j.first_channel = next;
                        next += j.channels.len();
                    }
                    return Ok((out, idx));
                }
                other => {
                    return Err(MocapError::parse(
                        file,
                        line,
                        format!("unknown keyword `{other}` (expected ROOT, JOINT, End Site, OFFSET, CHANNELS, braces or MOTION)"),
                    ));
                }
            }
        }
    }
    let last = if lines.last().is_some_and(|l| l.is_empty()) { lines.len() - 1 } else { lines.len() }.max(1);
    if !seen_header {
        return Err(MocapError::parse(file, last, "empty file (expected `HIERARCHY`)"));
    }
    match stack.last().or(pending_open.as_ref()) {
        Some(&c) => {
            Err(MocapError::parse(file, last, format!("file ends inside `{}` (line {})", joints[c].joint.name, joints[c].joint.line)))
        }
        None => Err(MocapError::parse(file, last, "file ends before `MOTION`")),
    }
}

/// A joint while its body is being read.
struct Pending {
    joint: Joint,
    line_of_offset: Option<usize>,
    has_channels: bool,
}

fn push_joint(
    joints: &mut Vec<Pending>,
    file: &str,
    line: usize,
    name: String,
    parent: Option<usize>,
    end_site: bool,
) -> Result<usize, MocapError> {
    if joints.len() >= MAX_JOINTS {
        return Err(MocapError::TooLarge { file: file.to_string(), message: format!("more than {MAX_JOINTS} joints") });
    }
    joints.push(Pending {
        joint: Joint { name, parent, offset: [0.0; 3], channels: Vec::new(), first_channel: 0, end_site, line },
        line_of_offset: None,
        has_channels: false,
    });
    Ok(joints.len() - 1)
}
