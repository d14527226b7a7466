//! Test inputs shared by the readers' tests: a small valid tracks2d file, broken one way per test.

pub(super) fn body15_person(id: i64, score: f32) -> String {
    let kps: Vec<String> = (0..15).map(|k| format!("[{}, {}, {score}]", 100 + k, 200 + k)).collect();
    format!("{{\"id\": {id}, \"keypoints\": [{}]}}", kps.join(","))
}

pub(super) fn file(frames: &str) -> String {
    format!("{{\"format\":\"potr3d.tracks2d.v1\",\"image\":{{\"width\":640,\"height\":480}},\"layout\":\"body15\",\"frames\":[{frames}]}}")
}

pub(super) fn one_frame_with(person: &str) -> String {
    file(&format!("{{\"frame\":0,\"people\":[{person}]}}"))
}
