#!/usr/bin/env python3
"""PA-MPJPE on real detections: potr3d's monocular 3D against a multi-view triangulation.

What it checks, and why: the project's other evaluations score the model on synthetic 2D
(motion capture projected, with a modelled detector noise). This one feeds it real OpenPose
BODY_25B output: the Pose2Sim demo's balancing trial, 4 calibrated portrait cameras, 100 frames
at 60 fps (tests/data/pose2sim-balancing), and scores each camera's monocular lift against a
reference triangulated from the other views of the same detections.

1. Calibration. Calib.qca.txt is read as Pose2Sim reads it (calibration.py `read_qca`,
   `calib_qca_fun`; common.py `world_to_camera_persp`, `rotate_cam`): focal lengths and principal
   point in 1/64 px, the principal point relative to the video's field of view; r_ij as written
   is world -> Qualisys camera, then a half turn about the camera's x axis gives OpenCV's axes
   (x right, y down, z forward); the camera centre x, y, z is in mm. Distortion is OpenCV's
   (k1, k2, p1, p2); `--distortion` picks how its coefficients are read (`pose2sim`: divided by
   64, as Pose2Sim does; `qualisys`: as written; `none`).
2. Reference. Per frame the participant is associated across views (the choice of one person per
   view whose triangulation reprojects best; a view whose person then reprojects worse than
   20 px is dropped). Cameras inconsistent with the rest are found from the median epipolar
   distance of the associated keypoints: a camera whose distance to the others is over 1.5 times
   that of the pairs without it is left out of the reference (`--reference-cams` overrides), and
   its extrinsics are refined on the reference (6-parameter reprojection fit) so the reference
   can still be put in its coordinates. Each COCO-17 point of BODY_25B is triangulated by
   confidence-weighted DLT of undistorted points from the reference views where its score is >=
   0.3 (at least 2; a view more than 15 px off is dropped while more than 2 remain). The median
   reprojection error per camera (px, raw image) is the calibration's sanity check. A frame
   whose reference has a bone (limbs, shoulder and hip width) more than 1.5 times longer or
   shorter than that bone's median over the track is a failed triangulation (a 3D bone keeps
   its length; one such frame put a forearm at 1.46 m, with a 2-view point: Pose2Sim would leave
   a point over 15 px out even then, which leaves this check 5 frames of 96) and is not scored;
   the frames left out are listed, and a control checks that a frame with one wrist moved 0.5 m
   is caught. Those frames are still lifted (the inputs keep them), only not scored.
3. Lifting. Each camera in turn is the monocular input of `potr3d lift CAMDIR --format
   openpose-body25b --camera fx,fy,cx,cy --image-size WxH --out ... --tracks-out ...`, in three
   variants: `as detected` (the folder as it is: potr3d's own tracker picks the persons),
   `participant ids` (a copy holding only the associated participant, person_id 0, so the
   tracker is bypassed; `potr3d lift` applies its bone fit to this detector input, and the
   variant `ids_own` lifts the same with `--bone-fit off`, `ids_one` with `--bone-passes one`) and `participant ids, 30 fps` (the same, every second frame, as potr3d
   assumes 30 fps for OpenPose input). The inputs are undistorted copies when distortion moves a
   detection by more than 1 px. The lifted track matching the participant (its 2D within 40 px of
   the reference's reprojection) is scored per frame on the 13 joints both rigs define alike
   (pelvis = mid-hips, hips, knees, ankles, shoulders, elbows, wrists; not thorax or head), in
   camera coordinates: PA-MPJPE (similarity Procrustes, no reflection), MPJPE after pelvis
   alignment, shoulder and hip width ratios (predicted / reference), and the pelvis' absolute
   error (3D, and depth signed in mm and %).
4. Flat baseline: eval/src/baselines.rs `flat_skeleton` ported (every tracked 2D keypoint
   back-projected at the depth where the 2D torso is 0.46 m, its root the 2D pelvis), on the very
   2D the model read (the `--tracks-out` file).
5. Controls. Must be worse: the prediction against the reference of the frame half the clip
   away, with left and right swapped, and with its joints shuffled. Must pass: the reference
   against itself (0); references triangulated from different pairs of views against each
   other (the reference's own noise); the flat baseline on the reference's exact projection (the depth-blind pose alone).

Usage: scripts/multiview_check.py POTR3D_BIN MODEL.onnx [--data tests/data/pose2sim-balancing]
       [--out DIR] [--distortion pose2sim|qualisys|none] [--reference-cams cam01_json,...]
       [--participant K]
A multi-participant trial (tests/data/pose2sim-participants: a child and an adult) is scored
one participant at a time (`--participant K`): per frame each person is associated in turn
among the detections the ones before it left, and linked from frame to frame by its
triangulated mid-hip.
Prints markdown tables; writes DIR/multiview_check.json and DIR/multiview_check.md (numpy only).
"""
import argparse, glob, itertools, json, os, re, shutil, subprocess, sys
import xml.etree.ElementTree as ET
import numpy as np

SCORE_MIN = 0.3          # likelihood_threshold_triangulation of the demo's Config.toml; also the model's mask threshold
ASSOC_MAX_PX = 20.0      # reproj_error_threshold_association of the demo's Config.toml
POINT_MAX_PX = 15.0      # reproj_error_threshold_triangulation of the demo's Config.toml
REF_BONE_RATIO_MAX = 1.5 # a reference bone this many times longer (or shorter) than its median: a failed triangulation
EPIPOLAR_RATIO = 1.5     # a camera this much less consistent than the pairs without it is left out of the reference
MATCH_MAX_PX = 40.0      # a 2D person is the participant when this close to the reference's reprojection
ZOOM_FOCAL_OVER_W = 1.2  # the focal length (x image width) the zoomed-out variant emulates
LINK_MAX_M = 0.3         # a participant's mid-hip moves less than this between frames (60 fps)
UNDISTORT_MIN_PX = 1.0   # lift undistorted copies when distortion moves a detection by more than this
TORSO_M, SPREAD_M = 0.46, 0.36   # eval/src/baselines.rs TYPICAL_TORSO_M, TYPICAL_SPREAD_M

LIMBS = list(range(5, 17))   # COCO-17 shoulders, elbows, wrists, hips, knees, ankles (left before right)
C_LSH, C_RSH, C_LEL, C_REL, C_LWR, C_RWR, C_LHIP, C_RHIP, C_LKN, C_RKN, C_LAN, C_RAN = LIMBS
B15 = ["pelvis", "r_hip", "r_knee", "r_ankle", "l_hip", "l_knee", "l_ankle", "thorax", "head",
       "l_shoulder", "l_elbow", "l_wrist", "r_shoulder", "r_elbow", "r_wrist"]
PELVIS, R_HIP, L_HIP, THORAX, HEAD, L_SH, R_SH = 0, 1, 4, 7, 8, 9, 12
CMP = [0, 1, 2, 3, 4, 5, 6, 9, 10, 11, 12, 13, 14]                 # body15 joints compared
COCO_OF_CMP = [None, C_RHIP, C_RKN, C_RAN, C_LHIP, C_LKN, C_LAN, C_LSH, C_LEL, C_LWR, C_RSH, C_REL, C_RWR]
B15_OF_COCO = {c: CMP[k] for k, c in enumerate(COCO_OF_CMP) if c is not None}
CMP_NAMES = [B15[j] for j in CMP]
MIRROR13 = [0, 4, 5, 6, 1, 2, 3, 10, 11, 12, 7, 8, 9]               # left <-> right, in CMP order
L13, R13 = {"hip": 4, "sh": 7}, {"hip": 1, "sh": 10}


# ---------------------------------------------------------------- calibration

def read_qca(path, distortion):
    """The cameras of a Qualisys .qca.txt, converted as Pose2Sim converts them."""
    root = ET.parse(path).getroot()
    cams = []
    for tag in root.findall("cameras/camera"):
        s = 1080 / (int(tag.get("video_resolution")[:-1]) if tag.get("video_resolution") else 1080)
        fov = tag.find("fov_video")
        left, top = float(fov.get("left")), float(fov.get("top"))
        size = ((float(fov.get("right")) - left + 1) / s, (float(fov.get("bottom")) - top + 1) / s)
        g = lambda k: float(tag.find("intrinsic").get(k))
        K = np.array([[g("focalLengthU") / 64 / s, 0, (g("centerPointU") / 64 - left) / s],
                      [0, g("focalLengthV") / 64 / s, (g("centerPointV") / 64 - top) / s],
                      [0, 0, 1]])
        d = np.array([g("radialDistortion1"), g("radialDistortion2"), g("tangentalDistortion1"), g("tangentalDistortion2")])
        d = {"pose2sim": d / 64, "qualisys": d, "none": np.zeros(4)}[distortion]
        tr = tag.find("transform")
        M = np.array([[float(tr.get(f"r{i}{j}")) for j in (1, 2, 3)] for i in (1, 2, 3)])
        centre = np.array([float(tr.get(k)) for k in "xyz"]) / 1000.0
        R = np.diag([1.0, -1.0, -1.0]) @ M
        cams.append(with_pose({"serial": tag.get("serial"), "K": K, "dist": d, "size": size}, R, -R @ centre))
    return cams


def with_pose(cam, R, t):
    return dict(cam, R=R, t=t, P=cam["K"] @ np.hstack([R, t[:, None]]))


def distort_norm(xy, d):
    k1, k2, p1, p2 = d
    x, y = xy[..., 0], xy[..., 1]
    r2 = x * x + y * y
    rad = 1 + k1 * r2 + k2 * r2 * r2
    return np.stack([x * rad + 2 * p1 * x * y + p2 * (r2 + 2 * x * x), y * rad + p1 * (r2 + 2 * y * y) + 2 * p2 * x * y], -1)


def undistort_px(uv, cam):
    """Raw pixels -> ideal (undistorted) pixels with the same K (fixed-point inversion)."""
    K = cam["K"]
    n = np.stack([(uv[..., 0] - K[0, 2]) / K[0, 0], (uv[..., 1] - K[1, 2]) / K[1, 1]], -1)
    x = n.copy()
    for _ in range(30):
        x = x + (n - distort_norm(x, cam["dist"]))
    return np.stack([x[..., 0] * K[0, 0] + K[0, 2], x[..., 1] * K[1, 1] + K[1, 2]], -1)


def project(X, cam, distort=True):
    """World points (..., 3) -> raw (or, distort=False, ideal) pixels (..., 2)."""
    Xc = X @ cam["R"].T + cam["t"]
    n = Xc[..., :2] / Xc[..., 2:3]
    if distort:
        n = distort_norm(n, cam["dist"])
    K = cam["K"]
    return np.stack([n[..., 0] * K[0, 0] + K[0, 2], n[..., 1] * K[1, 1] + K[1, 2]], -1)


def rodrigues(w):
    a = np.linalg.norm(w)
    if a < 1e-12:
        return np.eye(3)
    k = w / a
    Kx = np.array([[0, -k[2], k[1]], [k[2], 0, -k[0]], [-k[1], k[0], 0]])
    return np.eye(3) + np.sin(a) * Kx + (1 - np.cos(a)) * Kx @ Kx


def refine_pose(cam, X, uv):
    """The camera's R, t refitted to world points X (n, 3) seen at raw pixels uv (n, 2): damped
    Gauss-Newton on a rotation increment and the translation, the worst residuals (over 3x the
    median) trimmed. Returns the refined camera, the rotation change (deg) and centre shift (m)."""
    p = np.zeros(6)

    def residual(p, keep):
        c = with_pose(cam, rodrigues(p[:3]) @ cam["R"], cam["t"] + p[3:])
        return (project(X[keep], c) - uv[keep]).ravel()
    keep = np.ones(len(X), bool)
    for it in range(30):
        r = residual(p, keep)
        J = np.stack([(residual(p + e, keep) - r) / 1e-6 for e in np.eye(6) * 1e-6], 1)
        p = p - np.linalg.solve(J.T @ J + 1e-3 * np.diag(np.diag(J.T @ J)), J.T @ r)
        if it in (10, 20):
            e = np.linalg.norm(residual(p, np.ones(len(X), bool)).reshape(-1, 2), axis=1)
            keep = e < 3 * np.median(e)
    R = rodrigues(p[:3]) @ cam["R"]
    t = cam["t"] + p[3:]
    shift = np.linalg.norm(-R.T @ t + cam["R"].T @ cam["t"])
    return with_pose(cam, R, t), float(np.degrees(np.linalg.norm(p[:3]))), float(shift)


def fundamental(ca, cb):
    """F with x_b^T F x_a = 0 (ideal pixels)."""
    C = np.append(-ca["R"].T @ ca["t"], 1)
    e = cb["P"] @ C
    ex = np.array([[0, -e[2], e[1]], [e[2], 0, -e[0]], [-e[1], e[0], 0]])
    return ex @ cb["P"] @ np.linalg.pinv(ca["P"])


# ---------------------------------------------------------------- detections, association, triangulation

def frame_of(name):
    return int(re.findall(r"\d+", os.path.basename(name).split(".json")[0])[-1])


def read_openpose(folder):
    """{frame: [array (25, 3)]} of one camera's OpenPose folder; {frame: file}."""
    out, files = {}, {}
    for f in sorted(glob.glob(os.path.join(folder, "*.json"))):
        people = json.load(open(f))["people"]
        # A person with no keypoints (OpenPose writes some) stays, as 25 unseen points, so the
        # indices stay those of the file.
        out[frame_of(f)] = [np.array(p["pose_keypoints_2d"] or [0.0] * 75, float).reshape(-1, 3) for p in people]
        files[frame_of(f)] = f
    return out, files


def dlt(Ps, uv, w):
    A = []
    for P, (u, v), wi in zip(Ps, uv, w):
        A += [wi * (u * P[2] - P[0]), wi * (v * P[2] - P[1])]
    X = np.linalg.svd(np.array(A))[2][-1]
    return X[:3] / X[3]


def triangulate_person(cams, obs):
    """obs: per camera (17, 3) raw (x, y, score) or None. The 17 world points (nan with fewer than
    2 views), the views used per point, the reprojection error (raw px) per point and camera."""
    nc = len(cams)
    X, used, err = np.full((17, 3), np.nan), np.zeros((17, nc), bool), np.full((17, nc), np.nan)
    und = [None if o is None else undistort_px(o[:, :2], c) for o, c in zip(obs, cams)]
    for j in range(17):
        views = [c for c in range(nc) if obs[c] is not None and obs[c][j, 2] >= SCORE_MIN]
        while len(views) >= 2:
            p = dlt([cams[c]["P"] for c in views], [und[c][j] for c in views], [obs[c][j, 2] for c in views])
            e = {c: float(np.linalg.norm(project(p, cams[c]) - obs[c][j, :2])) for c in views}
            worst = max(e, key=e.get)
            if e[worst] > POINT_MAX_PX and len(views) > 2:
                views.remove(worst)
                continue
            X[j] = p
            for c in views:
                used[j, c], err[j, c] = True, e[c]
            break
    return X, used, err


# The reference's bones, in the compared joints (CMP order), whose lengths it reports and checks.
REF_BONES = {"shoulder width": (7, 10), "hip width": (1, 4), "r thigh": (1, 2), "r shin": (2, 3), "l thigh": (4, 5), "l shin": (5, 6),
             "l upper arm": (7, 8), "l forearm": (8, 9), "r upper arm": (10, 11), "r forearm": (11, 12)}


def implausible_frames(R13s, frames, bones=REF_BONES):
    """{frame: (ratio, bone)} for the frames whose reference has a bone more than
    REF_BONE_RATIO_MAX times longer or shorter than that bone's median over `frames`."""
    out = {}
    if not frames:
        return out
    for name, (i, j) in bones.items():
        L = np.array([np.linalg.norm(R13s[f][i] - R13s[f][j]) for f in frames])
        ratio = np.exp(np.abs(np.log(np.maximum(L, 1e-9) / np.median(L))))
        for f, r in zip(frames, ratio):
            if r > REF_BONE_RATIO_MAX and r > out.get(f, (0.0, ""))[0]:
                out[f] = (float(r), name)
    return out


def usable(p):
    return (p[:17, 2] >= SCORE_MIN).sum() >= 6


def best_combo(cams, dets, f, views, taken):
    """Frame f's index of one person in each of `views` (None where absent), skipping the
    detections in `taken` (a set per camera): the combination whose triangulation reprojects
    best, less the views then over ASSOC_MAX_PX. None when no combination has 2 views."""
    cands = [([i for i, p in enumerate(dets[c].get(f, [])) if usable(p) and i not in taken[c]] or [None]) if c in views else [None]
             for c in range(len(cams))]
    best = None
    for combo in itertools.product(*cands):
        obs = [None if i is None else dets[c][f][i][:17] for c, i in enumerate(combo)]
        if sum(o is not None for o in obs) < 2:
            continue
        X, used, err = triangulate_person(cams, obs)
        if used[LIMBS].any() and (best is None or np.nanmedian(err[LIMBS]) < best[0]):
            best = (np.nanmedian(err[LIMBS]), list(combo), err, used)
    if best is None:
        return None
    _, combo, err, used = best
    bad = [c for c in range(len(cams)) if combo[c] is not None
           and (not used[LIMBS, c].any() or np.nanmedian(err[LIMBS, c]) > ASSOC_MAX_PX)]
    if sum(i is not None for i in combo) - len(bad) >= 2:
        for c in bad:
            combo[c] = None
    return combo


def associate(cams, dets, frames, views):
    """Per frame, the participant's combination (`best_combo`): the one person of a single-participant trial."""
    chosen = {}
    for f in frames:
        combo = best_combo(cams, dets, f, views, [set() for _ in cams])
        if combo is not None:
            chosen[f] = combo
    return chosen


def associate_people(cams, dets, frames, views, people):
    """Participant tracks of a multi-participant trial, longest first: per frame up to `people`
    combinations (the best, then the best among the detections the others left), each linked to
    the track whose last triangulated mid-hip is nearest (within LINK_MAX_M), else a new track."""
    tracks, last = [], []
    for f in frames:
        taken, found = [set() for _ in cams], []
        for _ in range(people):
            combo = best_combo(cams, dets, f, views, taken)
            if combo is None:
                break
            for c, i in enumerate(combo):
                if i is not None:
                    taken[c].add(i)
            X, _, _ = triangulate_person(cams, [None if i is None else dets[c][f][i][:17] for c, i in enumerate(combo)])
            root = 0.5 * (X[C_LHIP] + X[C_RHIP])
            if np.isfinite(root).all():
                found.append((combo, root))
        free = set(range(len(tracks)))
        for combo, root in found:
            near = [(np.linalg.norm(last[t] - root), t) for t in free]
            d, t = min(near) if near else (np.inf, None)
            if d > LINK_MAX_M:
                tracks.append({})
                last.append(root)
                t = len(tracks) - 1
            tracks[t][f], last[t] = combo, root
            free.discard(t)
    return sorted(tracks, key=len, reverse=True)


def triangulate(cams, dets, chosen, views):
    """{frame: (17, 3) world points}, and per camera the reprojection errors (px) of the limb
    points it contributed."""
    ref, errs = {}, [[] for _ in cams]
    for f, combo in chosen.items():
        obs = [dets[c][f][i][:17] if (c in views and i is not None) else None for c, i in enumerate(combo)]
        if sum(o is not None for o in obs) < 2:
            continue
        X, used, err = triangulate_person(cams, obs)
        ref[f] = X
        for c in range(len(cams)):
            errs[c] += err[LIMBS, c][used[LIMBS, c]].tolist()
    return ref, errs


def epipolar_matrix(cams, dets, chosen):
    """Median symmetric-free (point-to-line in b) epipolar distance (px) of the associated limb
    points, per camera pair."""
    nc = len(cams)
    E = np.full((nc, nc), np.nan)
    for a, b in itertools.combinations(range(nc), 2):
        F, d = fundamental(cams[a], cams[b]), []
        for f, combo in chosen.items():
            if combo[a] is None or combo[b] is None:
                continue
            pa, pb = dets[a][f][combo[a]], dets[b][f][combo[b]]
            ua, ub = undistort_px(pa[:, :2], cams[a]), undistort_px(pb[:, :2], cams[b])
            for j in LIMBS:
                if pa[j, 2] >= SCORE_MIN and pb[j, 2] >= SCORE_MIN:
                    l = F @ np.append(ua[j], 1)
                    d.append(abs(np.append(ub[j], 1) @ l) / np.hypot(l[0], l[1]))
        E[a, b] = E[b, a] = np.median(d) if d else np.nan
    return E


def inconsistent_cams(E):
    nc = len(E)
    out = []
    for c in range(nc):
        mine = np.nanmedian([E[c, k] for k in range(nc) if k != c])
        rest = np.nanmedian([E[a, b] for a, b in itertools.combinations([k for k in range(nc) if k != c], 2)])
        if mine > EPIPOLAR_RATIO * rest:
            out.append(c)
    return out


def participant_in(cam, people, X, distort):
    """Index of the person among `people` (each (n, 2+) limb points in COCO LIMBS order, with
    scores) nearest the reference's reprojection, if within MATCH_MAX_PX (median over points)."""
    pr = project(X[LIMBS], cam, distort)
    best = None
    for i, p in people:
        ok = (p[:, 2] >= SCORE_MIN) & np.isfinite(pr).all(1)
        if ok.sum() >= 3:
            d = float(np.median(np.linalg.norm(p[ok, :2] - pr[ok], axis=1)))
            if best is None or d < best[0]:
                best = (d, i)
    return best[1] if best and best[0] < MATCH_MAX_PX else None


# ---------------------------------------------------------------- scoring

def ref13(X):
    """The 13 compared joints (CMP order) from COCO-17 points."""
    out = np.full((13, 3), np.nan)
    out[0] = 0.5 * (X[C_LHIP] + X[C_RHIP])
    for k, c in enumerate(COCO_OF_CMP[1:], 1):
        out[k] = X[c]
    return out


# The 13 compared joints as a tree from the pelvis, through a virtual mid-shoulder ("ms").
TREE = [("pelvis", "r_hip"), ("r_hip", "r_knee"), ("r_knee", "r_ankle"), ("pelvis", "l_hip"), ("l_hip", "l_knee"),
        ("l_knee", "l_ankle"), ("pelvis", "ms"), ("ms", "l_shoulder"), ("l_shoulder", "l_elbow"), ("l_elbow", "l_wrist"),
        ("ms", "r_shoulder"), ("r_shoulder", "r_elbow"), ("r_elbow", "r_wrist")]
IDX = {n: k for k, n in enumerate(CMP_NAMES)}


def joint(X, name):
    if name == "ms":
        return (X[..., IDX["l_shoulder"], :] + X[..., IDX["r_shoulder"], :]) / 2
    return X[..., IDX[name], :]


def retarget(X, lengths):
    """Pose X (13, 3) with every bone of TREE set to `lengths`, its directions kept."""
    pos = {"pelvis": X[IDX["pelvis"]]}
    for a, b in TREE:
        d = joint(X, b) - joint(X, a)
        pos[b] = pos[a] + d / np.linalg.norm(d) * lengths[(a, b)]
    return np.array([pos[n] for n in CMP_NAMES])


def bone_lengths(X):
    """Each bone of TREE's length in pose(s) X (..., 13, 3): the median over poses."""
    return {e: np.median(np.linalg.norm(joint(X, e[1]) - joint(X, e[0]), axis=-1)) for e in TREE}


def rig_coco(X, lengths):
    """A reference's COCO-17 points X (world) with its 13 compared joints redrawn on `lengths`
    (retarget), the face points moved with the mid-shoulder, and the 13 joints as scored (the
    pelvis the redrawn hips' midpoint, as the lifter's root)."""
    R = ref13(X)
    T = retarget(R, lengths)
    T[0] = 0.5 * (T[IDX["r_hip"]] + T[IDX["l_hip"]])
    out = X[:17].copy()
    for k, c in enumerate(COCO_OF_CMP[1:], 1):
        out[c] = T[k]
    out[:5] += joint(T, "ms") - joint(R, "ms")
    return out, T


def procrustes(P, T):
    """P aligned to T by the least-squares similarity (rotation, scale, translation; no reflection)."""
    mp, mt = P.mean(0), T.mean(0)
    p, t = P - mp, T - mt
    U, S, Vt = np.linalg.svd(p.T @ t)
    D = np.diag([1.0, 1.0, np.sign(np.linalg.det(U @ Vt))])
    s = (S * np.diag(D)).sum() / (p ** 2).sum()
    return s * p @ (U @ D @ Vt) + mt


def scores(P, T):
    """One frame's figures of a prediction P (13, 3) against a reference T, camera coordinates (m)."""
    width = lambda X, k: np.linalg.norm(X[L13[k]] - X[R13[k]])
    pa = np.linalg.norm(procrustes(P, T) - T, axis=1) * 1000
    return {"pa_mpjpe_mm": pa.mean(), **{f"pa_{CMP_NAMES[k]}_mm": pa[k] for k in range(13)},
            "mpjpe_rel_mm": np.linalg.norm((P - P[0]) - (T - T[0]), axis=1).mean() * 1000,
            "shoulder_ratio": width(P, "sh") / width(T, "sh"), "hip_ratio": width(P, "hip") / width(T, "hip"),
            "root_err_mm": np.linalg.norm(P[0] - T[0]) * 1000,
            "depth_err_mm": (P[0, 2] - T[0, 2]) * 1000, "depth_err_pct": (P[0, 2] - T[0, 2]) / T[0, 2] * 100,
            "abs_depth_err_pct": abs(P[0, 2] - T[0, 2]) / T[0, 2] * 100,
            "depth_extent_ratio": np.ptp(P[:, 2]) / max(np.ptp(T[:, 2]), 1e-6)}


def summary(rows):
    out = {"frames": len(rows)}
    for k in (rows[0] if rows else []):
        v = np.array([r[k] for r in rows])
        out[k] = {"mean": float(v.mean()), "median": float(np.median(v))}
    return out


# ---------------------------------------------------------------- flat baseline (port of eval/src/baselines.rs)

def _mean(pts):
    return np.mean(pts, 0) if len(pts) else None


def _root_2d(kp, v):
    if v[PELVIS]:
        return kp[PELVIS]
    m = _mean([kp[j] for j in (R_HIP, L_HIP) if v[j]])
    return m if m is not None else _mean([kp[j] for j in range(15) if v[j]])


def _torso_px(kp, v):
    bottom = kp[PELVIS] if v[PELVIS] else (0.5 * (kp[R_HIP] + kp[L_HIP]) if v[R_HIP] and v[L_HIP] else None)
    top = kp[THORAX] if v[THORAX] else (0.5 * (kp[L_SH] + kp[R_SH]) if v[L_SH] and v[R_SH] else None)
    if bottom is None or top is None:
        return None
    d = float(np.linalg.norm(bottom - top))
    return d if d > 1.0 else None


def _spread_px(kp, v):
    pts = np.array([kp[j] for j in range(15) if v[j]])
    if not len(pts):
        return None
    s = float(np.sqrt(((pts - pts.mean(0)) ** 2).sum(1).mean()))
    return s if s > 1.0 else None


def flat_skeleton(kps, valid, fx, fy, cx, cy):
    """`flat_skeleton` of one track: per frame (15, 3) camera-space joints (m), or None."""
    med = lambda v: sorted(v)[len(v) // 2] if v else None
    torso_depth = med([fx * TORSO_M / t for t in (_torso_px(k, v) for k, v in zip(kps, valid)) if t])

    def spread_depth(min_valid):
        return med([fx * SPREAD_M / s for k, v in zip(kps, valid) if v.sum() >= min_valid for s in [_spread_px(k, v)] if s])
    track = torso_depth if torso_depth is not None else spread_depth(4)
    track = track if track is not None else spread_depth(1)
    out = []
    for kp, v in zip(kps, valid):
        root = _root_2d(kp, v)
        if root is None:
            out.append(None)
            continue
        t = _torso_px(kp, v)
        z = min(max(fx * TORSO_M / t if t else (track if track is not None else fx * SPREAD_M), 0.5), 50.0)
        pts = np.array([kp[j] if v[j] else root for j in range(15)])
        pts[PELVIS] = root
        out.append(np.stack([(pts[:, 0] - cx) * z / fx, (pts[:, 1] - cy) * z / fy, np.full(15, z)], -1))
    return out


# ---------------------------------------------------------------- lifting

def write_input(files, dst, cam, undistort, keep=None, renumber=None, replace=None, zoom=1.0):
    """Copies of OpenPose files into `dst`: undistorted points (scores kept) if `undistort`; with
    `keep` ({frame: person index}), only that person, as person_id 0, and only those frames;
    with `renumber` ({frame: new frame}), the files named by their new frame numbers; with
    `replace` ({frame: (17, 2) raw px}, needs `keep`), the kept person's COCO-17 points replaced
    by the finite rows, at score 1; with `zoom`, every point scaled by it about the principal
    point (the same camera with its focal length times `zoom`)."""
    # A fresh folder: files left by an earlier run (another participant or trial, written to
    # the same --out) would be lifted with this one's.
    shutil.rmtree(dst, ignore_errors=True)
    os.makedirs(dst)
    for f, path in files.items():
        if keep is not None and f not in keep:
            continue
        name = os.path.basename(path) if renumber is None else f"frame.{renumber[f]:04d}.json"
        doc = json.load(open(path))
        people = doc["people"] if keep is None else ([dict(doc["people"][keep[f]], person_id=[0])] if keep[f] is not None else [])
        for p in people:
            a = np.array(p["pose_keypoints_2d"], float).reshape(-1, 3)
            if replace is not None and replace.get(f) is not None:
                ok = np.isfinite(replace[f]).all(1)
                a[:17][ok] = np.concatenate([replace[f][ok], np.ones((ok.sum(), 1))], 1)
            seen = a[:, 2] > 0
            if undistort:
                a[seen, :2] = undistort_px(a[seen, :2], cam)
            if zoom != 1.0:
                c = cam["K"][:2, 2]
                a[seen, :2] = c + zoom * (a[seen, :2] - c)
            p["pose_keypoints_2d"] = [round(float(x), 3) for x in a.reshape(-1)]
        doc["people"] = people
        json.dump(doc, open(os.path.join(dst, name), "w"))


def lift(binary, model, folder, cam, out_dir, tag, extra=()):
    """Runs `potr3d lift`; returns ({frame: {id: (15, 3)}}, {frame: {id: (15, 3) 2D}}, command,
    error text or None)."""
    K, (w, h) = cam["K"], cam["size"]
    poses, tracks = os.path.join(out_dir, f"{tag}.poses3d.json"), os.path.join(out_dir, f"{tag}.tracks2d.json")
    cmd = [binary, "lift", folder, "--format", "openpose-body25b", "--model", model,
           "--camera", f"{K[0,0]:.3f},{K[1,1]:.3f},{K[0,2]:.3f},{K[1,2]:.3f}", "--image-size", f"{int(w)}x{int(h)}",
           "--out", poses, "--tracks-out", tracks, *extra]
    print("$ " + " ".join(cmd), file=sys.stderr)
    run = subprocess.run(cmd, capture_output=True, text=True)
    print(run.stdout + run.stderr, file=sys.stderr)
    if run.returncode != 0:
        return {}, {}, cmd, (run.stderr.strip().splitlines() or ["failed"])[-1]
    P, T = json.load(open(poses)), json.load(open(tracks))
    assert P["format"] == "potr3d.poses3d.v1" and P["joints"] == B15 and P["units"] == "m", "unexpected poses3d"
    assert T["format"] == "potr3d.tracks2d.v1" and T["layout"] == "body15", "unexpected tracks2d"
    pred = {fr["frame"]: {p["id"]: np.array(p["joints"], float) for p in fr["people"]} for fr in P["frames"]}
    trk = {fr["frame"]: {p["id"]: np.array(p["keypoints"], float) for p in fr["people"]} for fr in T["frames"]}
    return pred, trk, cmd, None


def score_camera(pred, trk, cam, ref, refc, complete, distort):
    """Rows of figures for the model, the flat baseline and the controls, over the frames where a
    lifted track is the participant."""
    K = cam["K"]
    fx, fy, cx, cy = K[0, 0], K[1, 1], K[0, 2], K[1, 2]
    coco_of = [b for c, b in sorted(B15_OF_COCO.items())]       # body15 index of each LIMBS point
    ids = {}
    for f in complete:
        people = [(i, kp[coco_of]) for i, kp in trk.get(f, {}).items() if i in pred.get(f, {})]
        i = participant_in(cam, people, ref[f], distort)
        if i is not None:
            ids[f] = i
    flat = {}
    for i in sorted(set(ids.values())):
        fr = sorted(f for f in trk if i in trk[f])
        out = flat_skeleton([trk[f][i][:, :2] for f in fr], [trk[f][i][:, 2] >= SCORE_MIN for f in fr], fx, fy, cx, cy)
        flat.update({(f, i): o for f, o in zip(fr, out)})
    rows = {k: [] for k in ["model", "flat", "neg_time_shift", "neg_left_right_swap", "neg_joint_shuffle"]}
    shuffle = np.random.default_rng(0).permutation(13)
    for f in complete:
        if f not in ids:
            continue
        T, P = refc[f], pred[f][ids[f]][CMP]
        rows["model"].append(scores(P, T))
        if flat.get((f, ids[f])) is not None:
            rows["flat"].append(scores(flat[(f, ids[f])][CMP], T))
        rows["neg_time_shift"].append(scores(P, refc[complete[(complete.index(f) + len(complete) // 2) % len(complete)]]))
        rows["neg_left_right_swap"].append(scores(P, T[MIRROR13]))
        rows["neg_joint_shuffle"].append(scores(P, T[shuffle]))
    return rows, sorted(set(ids.values()))


def reference_controls(cam, refc, complete, pair_refs):
    """Rows of the controls that must pass, in one camera's coordinates."""
    K = cam["K"]
    fx, fy, cx, cy = K[0, 0], K[1, 1], K[0, 2], K[1, 2]
    b15 = []
    for f in complete:
        X = refc[f]
        b = np.zeros((15, 2))
        b[CMP] = np.stack([X[:, 0] / X[:, 2] * fx + cx, X[:, 1] / X[:, 2] * fy + cy], -1)
        b[THORAX] = b[HEAD] = 0.5 * (b[L_SH] + b[R_SH])   # thorax as the model's input mapping makes it; head not compared
        b15.append(b)
    flat = flat_skeleton(b15, [np.ones(15, bool)] * len(b15), fx, fy, cx, cy)
    rows = {"reference_vs_itself": [], "flat_on_reference_2d": [], "two_view_reference": []}
    in_cam = lambda X: ref13(X) @ cam["R"].T + cam["t"]
    for f, fl in zip(complete, flat):
        rows["reference_vs_itself"].append(scores(refc[f], refc[f]))
        rows["flat_on_reference_2d"].append(scores(fl[CMP], refc[f]))
        for pa, pb in itertools.combinations(pair_refs, 2):
            if f in pa and f in pb and np.isfinite(ref13(pa[f])).all() and np.isfinite(ref13(pb[f])).all():
                rows["two_view_reference"].append(scores(in_cam(pa[f]), in_cam(pb[f])))
    return rows


# ---------------------------------------------------------------- report

ROWS = [("model", "model"), ("flat", "flat baseline"),
        ("neg_time_shift", "control, must be worse: model vs reference 1/2 clip away"),
        ("neg_left_right_swap", "control, must be worse: model vs reference left/right swapped"),
        ("neg_joint_shuffle", "control, must be worse: model vs reference joints shuffled"),
        ("reference_vs_itself", "control, must be 0: reference vs itself"),
        ("two_view_reference", "control, reference noise: 2-view references vs each other"),
        ("flat_on_reference_2d", "control: flat baseline on the reference's exact 2D")]
COLS = [("pa_mpjpe_mm", 1), ("mpjpe_rel_mm", 1), ("shoulder_ratio", 2), ("hip_ratio", 2),
        ("root_err_mm", 0), ("depth_err_mm", 0), ("depth_err_pct", 1), ("abs_depth_err_pct", 1)]


def table(title, summ, keys=ROWS):
    lines = [f"#### {title}", "", "| scored | frames | PA-MPJPE mm | MPJPE rel mm | shoulder ratio | hip ratio | root err mm | depth err mm | depth err % | abs depth err % |",
             "|---|---|---|---|---|---|---|---|---|---|"]
    for k, name in keys:
        s = summ.get(k, {"frames": 0})
        cells = ["-" if c not in s else f"{s[c]['mean']:.{p}f} / {s[c]['median']:.{p}f}" for c, p in COLS]
        lines.append(f"| {name} | {s['frames']} | " + " | ".join(cells) + " |")
    return "\n".join(lines + ["", "(each cell: mean / median over frames)", ""])


def main():
    ap = argparse.ArgumentParser(description=__doc__.split("\n")[0])
    ap.add_argument("binary")
    ap.add_argument("model")
    ap.add_argument("--data", default="tests/data/pose2sim-balancing")
    ap.add_argument("--out", default="out/multiview_check")
    ap.add_argument("--distortion", choices=["pose2sim", "qualisys", "none"], default="pose2sim")
    ap.add_argument("--reference-cams", help="comma-separated camera folders to triangulate from (default: the consistent ones)")
    ap.add_argument("--participant", type=int, help="in a multi-participant trial, score participant K (0: the longest track, 1: the next)")
    a = ap.parse_args()
    os.makedirs(a.out, exist_ok=True)

    cams = read_qca(os.path.join(a.data, "Calib.qca.txt"), a.distortion)
    cam_dirs = sorted(glob.glob(os.path.join(a.data, "cam*_json")))
    names = [os.path.basename(d) for d in cam_dirs]
    assert len(cam_dirs) == len(cams), (names, [c["serial"] for c in cams])
    read = [read_openpose(d) for d in cam_dirs]
    dets, files = [r[0] for r in read], [r[1] for r in read]
    frames = sorted(set().union(*[d.keys() for d in dets]))
    nc = len(cams)

    # Reference: association, consistency, triangulation.
    if a.participant is None:
        chosen_all = associate(cams, dets, frames, set(range(nc)))
    else:
        tracks = associate_people(cams, dets, frames, set(range(nc)), max(2, a.participant + 1))
        print(f"participant tracks (frames): {[len(t) for t in tracks]}", file=sys.stderr)
        chosen_all = tracks[a.participant]
    E = epipolar_matrix(cams, dets, chosen_all)
    _, errs_all = triangulate(cams, dets, chosen_all, set(range(nc)))
    if a.reference_cams:
        views = {names.index(n) for n in a.reference_cams.split(",")}
    else:
        views = set(range(nc)) - set(inconsistent_cams(E))
    if a.participant is None:
        chosen = associate(cams, dets, frames, views) if views != set(range(nc)) else chosen_all
    else:   # the same person's detections, less the views left out
        chosen = {f: [i if c in views else None for c, i in enumerate(combo)] for f, combo in chosen_all.items()}
    ref, errs = triangulate(cams, dets, chosen, views)
    refined = {}
    for c in sorted(set(range(nc)) - views):
        original = cams[c]
        for _ in range(2):   # the second pass finds the participant with the refined pose (more points)
            X, uv = [], []
            for f in ref:
                i = participant_in(cams[c], [(i, p[LIMBS]) for i, p in enumerate(dets[c].get(f, []))], ref[f], True)
                if i is not None:
                    p = dets[c][f][i]
                    ok = (p[LIMBS, 2] >= SCORE_MIN) & np.isfinite(ref[f][LIMBS]).all(1)
                    X.append(ref[f][LIMBS][ok])
                    uv.append(p[LIMBS][ok, :2])
            X, uv = np.concatenate(X), np.concatenate(uv)
            cams[c], _, _ = refine_pose(original, X, uv)
        _, deg, shift = refine_pose(original, X, uv)
        before = np.median(np.linalg.norm(project(X, original) - uv, axis=1))
        after = np.median(np.linalg.norm(project(X, cams[c]) - uv, axis=1))
        refined[names[c]] = {"points": int(len(X)), "reproj_median_px_before": float(before), "reproj_median_px_after": float(after),
                             "rotation_change_deg": deg, "centre_shift_m": shift}
    # Each participant view's reprojection against the reference (refined extrinsics for the left-out cameras).
    reproj = [[] for _ in cams]
    for f, X in ref.items():
        for c in range(nc):
            i = participant_in(cams[c], [(i, p[LIMBS]) for i, p in enumerate(dets[c].get(f, []))], X, True)
            if i is not None:
                p = dets[c][f][i]
                ok = (p[LIMBS, 2] >= SCORE_MIN) & np.isfinite(X[LIMBS]).all(1)
                reproj[c] += np.linalg.norm(project(X[LIMBS][ok], cams[c]) - p[LIMBS][ok, :2], axis=1).tolist()
    pair_refs = [triangulate(cams, dets, chosen, set(pv))[0] for pv in itertools.combinations(sorted(views), 2)] if len(views) > 2 else []

    R13s = {f: ref13(X) for f, X in ref.items()}
    complete = [f for f in sorted(R13s) if np.isfinite(R13s[f]).all()]
    implausible = implausible_frames(R13s, complete)
    # The control: the same reference with one frame's left wrist moved 0.5 m out along its
    # forearm must be caught.
    probe = complete[len(complete) // 2] if complete else None
    caught = None
    if probe is not None:
        X = R13s[probe].copy()
        X[9] += 0.5 * (X[9] - X[8]) / np.linalg.norm(X[9] - X[8])
        caught = probe in implausible_frames({**R13s, probe: X}, complete)
    # Every complete frame is still lifted (the participant's input keeps its frames, so the
    # lift does not change); the implausible ones are not scored.
    scored = [f for f in complete if f not in implausible]
    lengths = {k: float(np.median([np.linalg.norm(R13s[f][i] - R13s[f][j]) for f in scored])) for k, (i, j) in REF_BONES.items()}
    lengths["torso"] = float(np.median([np.linalg.norm(0.5 * (R13s[f][7] + R13s[f][10]) - R13s[f][0]) for f in scored]))

    who = "" if a.participant is None else f", participant {a.participant} ({len(chosen_all)} frames)"
    md = [f"### Multi-view check: {a.model} on {a.data}{who} (distortion read as `{a.distortion}`)", "",
          "#### Calibration and reference", "",
          "Median epipolar distance of the associated limb keypoints, px (rows, columns: " + ", ".join(names) + "):", ""]
    md += ["| | " + " | ".join(names) + " |", "|---" * (nc + 1) + "|"]
    md += [f"| {names[r]} | " + " | ".join("-" if r == c else f"{E[r, c]:.1f}" for c in range(nc)) + " |" for r in range(nc)]
    md += ["", f"Reference triangulated from: {', '.join(names[c] for c in sorted(views))}"
           + (f"; left out as inconsistent (extrinsics refined on the reference): "
              + "; ".join(f"{n} ({r['points']} points, median reprojection {r['reproj_median_px_before']:.1f} -> "
                          f"{r['reproj_median_px_after']:.1f} px, rotation changed {r['rotation_change_deg']:.2f} deg, "
                          f"centre moved {r['centre_shift_m'] * 1000:.0f} mm)" for n, r in refined.items()) if refined else "") + ".", "",
           "Reprojection error of the limb keypoints (score >= 0.3), px, median (points): (a) triangulating from all "
           "views, points used; (b) the reference, points used; (c) the reference against every confident detection of the "
           "participant, outliers included (the left-out camera with its refined extrinsics), and its 90th percentile.", "",
           "| camera | image | fx, fy, cx, cy px | (a) all views, used | (b) reference, used | (c) reference, all | (c) p90 |",
           "|---|---|---|---|---|---|---|"]
    cam_out = []
    for c, cam in enumerate(cams):
        K, e, e4, er = cam["K"], np.array(reproj[c]), np.array(errs_all[c]), np.array(errs[c])
        role = "reference" if c in views else "left out"
        med = lambda x: f"{np.median(x):.2f} ({len(x)})" if len(x) else "-"
        md.append(f"| {names[c]} ({cam['serial']}, {role}) | {int(cam['size'][0])}x{int(cam['size'][1])} | {K[0,0]:.1f}, {K[1,1]:.1f}, "
                  f"{K[0,2]:.1f}, {K[1,2]:.1f} | {med(e4)} | {med(er)} | {med(e)} | {np.percentile(e, 90):.1f} |")
        cam_out.append({"camera": names[c], "serial": cam["serial"], "in_reference": c in views, "K": K.tolist(), "dist": cam["dist"].tolist(),
                        "R": cam["R"].tolist(), "t": cam["t"].tolist(), "image_size": list(cam["size"]),
                        "reproj_median_px_all_views": float(np.median(e4)), "points_all_views": len(e4),
                        "reproj_median_px_reference_used": float(np.median(er)) if len(er) else None, "points_reference_used": len(er),
                        "reproj_median_px": float(np.median(e)), "reproj_p90_px": float(np.percentile(e, 90)), "points": len(e)})
    md += ["", f"Frames: {len(frames)}; triangulated: {len(ref)}; with all 13 compared joints: {len(complete)}, of which scored (plausible bones): {len(scored)}. "
           f"Left out as failed triangulations (a bone over {REF_BONE_RATIO_MAX} times longer or shorter than its median): "
           + (", ".join(f"frame {f} ({r:.2f} x, {b})" for f, (r, b) in sorted(implausible.items())) or "none")
           + f"; control, must be caught: a frame with its left wrist moved 0.5 m: {'caught' if caught else 'NOT CAUGHT'}. Reference median "
           "lengths (m): " + ", ".join(f"{k} {v:.3f}" for k, v in lengths.items()) + ".", ""]
    results = {"model": a.model, "data": a.data, "participant": a.participant, "distortion": a.distortion, "frames": len(frames), "frames_triangulated": len(ref),
               "frames_complete": len(complete), "frames_scored": len(scored),
               "frames_implausible": {str(f): {"ratio": r, "bone": b} for f, (r, b) in sorted(implausible.items())},
               "control_moved_wrist_caught": caught, "reference_cameras": [names[c] for c in sorted(views)], "refined_cameras": refined,
               "epipolar_median_px": {names[r]: {names[c]: (None if r == c else float(E[r, c])) for c in range(nc)} for r in range(nc)},
               "reference_lengths_m": lengths, "cameras": cam_out, "variants": {}, "commands": []}

    # Per camera, per input variant.
    # "ids_zoom" scales the detections about the principal point to the focal length the data
    # engine's range holds (the camera's focal is 1.54 x the width, beyond its 0.6 to 1.3).
    # "ref2d" feeds the reference's own projection (the triangulated COCO-17 points, detections
    # where a point was not triangulated): what is left of the gap without the detector's noise.
    # "ids_own" is "ids" lifted with --bone-fit off: the lifter's own bone lengths, without the
    # bone fit `potr3d lift` applies to a detector's input (core/src/bones.rs); "ids_one" is
    # "ids" with the fit's single pass through the network instead of its default two.
    # "rig2d" redraws the reference on the bone lengths the lifter draws (its medians on the
    # "ids_own" variant of that camera), feeds that pose's exact projection and scores against it: what is
    # left without the detector's noise and without its joint definitions (hips 1.7 x apart, a
    # longer torso), i.e. the pose alone. It is lifted with --keep-detector-joints: its 2D is
    # already on the rigs' joints, so the reader's map must not move them again.
    variants = [("as detected", "as_detected"), ("participant ids", "ids"),
                ("participant ids, the lifter's own bone lengths (--bone-fit off)", "ids_own"),
                ("participant ids, the bone fit's one pass (--bone-passes one)", "ids_one"), ("participant ids, 30 fps", "ids_30fps"),
                ("participant ids, the reference's exact 2D", "ref2d"),
                ("participant ids, the reference redrawn on the model's skeleton, its exact 2D", "rig2d"),
                (f"participant ids, zoomed out to a focal length of {ZOOM_FOCAL_OVER_W} x width", "ids_zoom")]
    pooled = {v: {} for _, v in variants}
    tables = {v: [] for _, v in variants}
    for c, cam in enumerate(cams):
        moved = [float(np.linalg.norm(undistort_px(p[p[:, 2] > 0, :2], cam) - p[p[:, 2] > 0, :2], axis=1).max())
                 for ps in dets[c].values() for p in ps if (p[:, 2] > 0).any()]
        undistort = max(moved) > UNDISTORT_MIN_PX
        refc = {f: R13s[f] @ cam["R"].T + cam["t"] for f in complete}
        keep = {f: participant_in(cam, [(i, p[LIMBS]) for i, p in enumerate(dets[c].get(f, []))], ref[f], True) for f in ref}
        controls = reference_controls(cam, refc, scored, pair_refs)
        for title, v in variants:
            if v == "as_detected":
                folder = os.path.join(a.out, "inputs", v, names[c]) if undistort else cam_dirs[c]
                if undistort:
                    write_input(files[c], folder, cam, True)
                fr = complete
            else:
                # 30 fps: every second frame, renumbered so that the lifter sees no gaps.
                fr = [f for f in complete if f % 2 == 0] if v == "ids_30fps" else complete
                renumber = {f: f // 2 for f in fr} if v == "ids_30fps" else None
                replace = {f: project(ref[f][:17], cam) for f in fr} if v == "ref2d" else None
                if v == "rig2d":   # model_lengths: from this camera's "ids_own" variant, lifted before it
                    rig = {f: rig_coco(ref[f], model_lengths) for f in fr}
                    replace = {f: project(rig[f][0], cam) for f in fr}
                zoom = ZOOM_FOCAL_OVER_W * cam["size"][0] / cam["K"][0, 0] if v == "ids_zoom" else 1.0
                folder = os.path.join(a.out, "inputs", v, names[c])
                write_input(files[c], folder, cam, undistort, {f: keep.get(f) for f in fr}, renumber, replace, zoom)
            seen_by = cam if v != "ids_zoom" else dict(cam, K=cam["K"] @ np.diag([zoom, zoom, 1.0]))
            extra = {"rig2d": ["--keep-detector-joints"], "ids_own": ["--bone-fit", "off"], "ids_one": ["--bone-passes", "one"]}.get(v, [])
            pred, trk, cmd, error = lift(a.binary, a.model, folder, seen_by, a.out, f"{v}.{names[c]}", extra)
            if v == "ids_30fps":
                back = {n: f for f, n in renumber.items()}
                pred = {back[n]: p for n, p in pred.items() if n in back}   # frames the lifter reports for gaps are left out
                trk = {back[n]: t for n, t in trk.items() if n in back}
            results["commands"].append(" ".join(cmd))
            if v == "rig2d":
                rig_world = {f: rig[f][0] for f in fr}
                rig_cam = {f: rig[f][1] @ cam["R"].T + cam["t"] for f in fr}
                rows, track_ids = score_camera(pred, trk, seen_by, rig_world, rig_cam, [f for f in fr if f not in implausible], not undistort)
            else:
                rows, track_ids = score_camera(pred, trk, seen_by, ref, refc, [f for f in fr if f not in implausible], not undistort)
            if v == "ids":
                rows.update(controls)
            if v == "ids_own":
                model_lengths = bone_lengths(np.array([P[CMP] for ps in pred.values() for P in ps.values()]))
            for k, r in rows.items():
                pooled[v].setdefault(k, []).extend(r)
            summ = {k: summary(r) for k, r in rows.items()}
            results["variants"].setdefault(v, {})[names[c]] = {
                "undistorted_input": undistort, "max_distortion_shift_px": max(moved), "lift_error": error,
                "frames_lifted": len(pred), "person_frames_lifted": sum(len(p) for p in pred.values()),
                "participant_track_ids": track_ids, "scores": summ}
            note = f"lift failed: `{error}`" if error else (f"{summ['model']['frames']} of {len(fr)} frames scored, "
                                                            f"{len(pred)} frames lifted, participant track ids {track_ids}")
            tables[v].append(table(f"{names[c]}, {title} ({note}; input {'undistorted' if undistort else 'as detected'}, "
                                   f"distortion moves points by up to {max(moved):.2f} px)", summ,
                                   ROWS if v == "ids" else ROWS[:5]))
    for title, v in variants:
        summ = {k: summary(r) for k, r in pooled[v].items()}
        results["variants"][v]["pooled"] = summ
        md += [f"#### Input: {title}", "", table(f"All cameras pooled, input {title}", summ, ROWS if v == "ids" else ROWS[:5])] + tables[v]
    head = results["variants"]["ids"]["pooled"]
    md += ["#### Per joint, participant ids, all cameras pooled: PA error (mm, mean over frames) and depth extent", "",
           "| scored | " + " | ".join(CMP_NAMES) + " | depth extent ratio (median) |", "|---" * 15 + "|"]
    exact, rig = results["variants"]["ref2d"]["pooled"], results["variants"]["rig2d"]["pooled"]
    own = results["variants"]["ids_own"]["pooled"]
    for name, h in [(n, head.get(k, {})) for k, n in ROWS[:2] + ROWS[6:8]] + [
            ("model, the lifter's own bone lengths (--bone-fit off)", own.get("model", {})),
            ("model on the reference's exact 2D", exact.get("model", {})),
            ("model on the reference redrawn on its skeleton, exact 2D", rig.get("model", {})),
            ("flat baseline on the same", rig.get("flat", {}))]:
        if h.get("frames"):
            md.append(f"| {name} | " + " | ".join(f"{h[f'pa_{j}_mm']['mean']:.0f}" for j in CMP_NAMES)
                      + f" | {h['depth_extent_ratio']['median']:.2f} |")
    md.append("")
    pa, pa_flat = head["model"]["pa_mpjpe_mm"]["mean"], head["flat"]["pa_mpjpe_mm"]["mean"]
    md.append(f"**PA-MPJPE on real detections (participant ids, all cameras pooled, mean over frames): {pa:.1f} mm** "
              f"(target <= 80 mm: {'met' if pa <= 80 else 'not met'}); flat baseline {pa_flat:.1f} mm.")
    results["pa_mpjpe_mm_mean"] = pa
    text = "\n".join(md)
    print(text)
    open(os.path.join(a.out, "multiview_check.md"), "w").write(text + "\n")
    json.dump(results, open(os.path.join(a.out, "multiview_check.json"), "w"), indent=1)


if __name__ == "__main__":
    main()
