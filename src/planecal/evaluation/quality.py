"""Quality of the measurements (tracking, line candidates, wire points).

Without ground truth: drops, candidates per frame, RANSAC inliers. With the ground truth of
a simulated dataset (evaluation only): marker pose errors, whether a candidate lies on the
true plane echo, wrong candidates per frame, and wire-centre errors.
"""

from __future__ import annotations

import numpy as np

from planecal.geometry import rotation_angle_deg

LINE_TOL_PX = 2.0  # a candidate "on" the plane echo: RMS distance to the true echo line


def segment_rms_to_echo(segment, echo_uv):
    """RMS distance (px) of the true echo points within the candidate's extent to its line,
    and the fraction of the candidate's length the true echo covers."""
    seg = np.asarray(segment, float)
    e = np.asarray(echo_uv, float)
    d = seg[1] - seg[0]
    L = np.linalg.norm(d)
    if L < 1e-9 or len(e) < 2:
        return np.inf, 0.0
    t = (e - seg[0]) @ d / L**2
    inside = (t >= 0) & (t <= 1)
    if inside.sum() < 2:
        return np.inf, 0.0
    nrm = np.array([-d[1], d[0]]) / L
    dist = (e[inside] - seg[0]) @ nrm
    cover = float(np.ptp(t[inside]))
    return float(np.sqrt(np.mean(dist**2))), cover


def pose_errors(tracked_poses, true_poses):
    """Rotation (deg) and translation (mm) errors of (F, 4, 4) poses."""
    A = np.asarray(tracked_poses, float)
    B = np.asarray(true_poses, float)
    rot = rotation_angle_deg(A[:, :3, :3], B[:, :3, :3])
    trans = np.linalg.norm(A[:, :3, 3] - B[:, :3, 3], axis=1)
    return rot, trans


def _stats(x):
    x = np.asarray(x, float)
    x = x[np.isfinite(x)]
    if not len(x):
        return {"n": 0, "median": float("nan"), "p95": float("nan"), "max": float("nan")}
    return {"n": int(len(x)), "median": float(np.median(x)), "p95": float(np.percentile(x, 95)), "max": float(x.max())}


def tracking_quality(tracking, ground_truth: dict | None) -> dict:
    """Per sequence: frames kept and dropped, board RMS, and pose errors against the truth;
    ``"phantoms"``: the phantom pose errors."""
    out = {}
    gt_seq = (ground_truth or {}).get("sequences", {})
    for name, st in tracking.sequences.items():
        row = {"kept": len(st.frames), "dropped": [[int(i), str(r)] for i, r in st.dropped],
               "board_rms_px": _stats(st.rms_px)}
        if name in gt_seq:
            truth = {int(f["id"]): np.asarray(f["camera_from_marker"], float) for f in gt_seq[name]["frames"]}
            ids = [i for i in st.ids if i in truth]
            if ids:
                rot, trans = pose_errors(np.array([st.frame(i).camera_from_marker for i in ids]), np.array([truth[i] for i in ids]))
                row["pose_rotation_deg"] = _stats(rot)
                row["pose_translation_mm"] = _stats(trans)
        out[name] = row
    if ground_truth and "phantoms" in ground_truth:
        ph = {}
        for name, pp in tracking.phantoms.items():
            g = ground_truth["phantoms"].get(name)
            if g is not None:
                rot, trans = pose_errors(pp.camera_from_phantom[None], np.asarray(g["camera_from_phantom"], float)[None])
                ph[name] = {"rotation_deg": float(rot[0]), "translation_mm": float(trans[0])}
        out["phantoms"] = ph
    return out


def _candidate_rms(cands, echoes) -> list:
    """Per candidate: RMS distance (px) to the nearest true echo (inf if it covers none)."""
    return [min((segment_rms_to_echo(c["segment"], e) for e in echoes), default=(np.inf, 0.0), key=lambda x: x[0])[0]
            for c in cands]


def _prior_counts(meas_seq: dict, gt_frames: dict | None) -> dict:
    """What the physics prior demoted in one sequence of measurements.json, and (with the
    ground truth) how many of the demoted candidates were on the true echo."""
    demoted = frames_hit = on_truth = 0
    for f in meas_seq.get("frames", []):
        flags = [c.get("shadowed_by", -1) >= 0 for c in f["candidates"]]
        demoted += sum(flags)
        frames_hit += any(flags)
        if gt_frames is not None and any(flags):
            g = gt_frames.get(int(f["id"]), {})
            echoes = [np.asarray(e, float) for e in (g.get("echo") or []) if e is not None and len(e) >= 2]
            rms = _candidate_rms(f["candidates"], echoes)
            on_truth += sum(fl and r <= LINE_TOL_PX for fl, r in zip(flags, rms))
    applied = any("shadowed_by" in c for f in meas_seq.get("frames", []) for c in f["candidates"])
    row = {"applied": applied, "demoted": demoted, "frames_with_demoted": frames_hit}
    if gt_frames is not None:
        row["demoted_on_true_echo"] = on_truth
    return row


def segmentation_quality(segments: dict, calibration_all: dict | None, ground_truth: dict | None,
                         measurements: dict | None = None) -> dict:
    """Per sequence: candidates per frame, RANSAC inlier frames, the physics prior's demotions
    (from measurements.json), and recall / wrong candidates against the true echo."""
    out = {}
    gt_seq = (ground_truth or {}).get("sequences", {})
    meas_seq = (measurements or {}).get("sequences", {})
    for name, frames in segments.get("sequences", {}).items():
        n_c = [len(c) for c in frames.values()]
        row = {"frames": len(frames), "candidates_per_frame": float(np.mean(n_c)) if n_c else 0.0,
               "frames_without_candidate": int(sum(k == 0 for k in n_c))}
        if calibration_all and name in calibration_all.get("sequences", {}):
            res = calibration_all["sequences"][name]
            row["ransac_inlier_frames"] = len(res["inlier_frames"])
            row["ransac_frames"] = len(res["frames_used"])
            comp = res.get("diagnostics", {}).get("competing_models", {})
            if comp.get("found"):
                row["competing_model_frames"] = [len(m["inlier_frames"]) for m in comp["models"]]
        if name in meas_seq:
            gt_frames = {int(f["id"]): f for f in gt_seq[name]["frames"]} if name in gt_seq else None
            row["prior"] = _prior_counts(meas_seq[name], gt_frames)
        if name in gt_seq:
            visible = found = wrong = brightest_wrong = 0
            for f in gt_seq[name]["frames"]:
                cands = frames.get(str(f["id"]))
                if cands is None:
                    continue
                echoes = [np.asarray(e, float) for e in (f.get("echo") or []) if e is not None and len(e) >= 2]
                best_rms = _candidate_rms(cands, echoes)
                on = [r <= LINE_TOL_PX for r in best_rms]
                wrong += sum(r > 2.5 * LINE_TOL_PX for r in best_rms)
                if echoes:
                    visible += 1
                    found += any(on)
                    brightest_wrong += (not on[0]) if on else 1
            row["frames_plane_visible"] = visible
            row["frames_with_candidate_on_plane"] = found
            row["recall"] = found / visible if visible else float("nan")
            row["wrong_candidates_per_frame"] = wrong / max(len(gt_seq[name]["frames"]), 1)
            row["best_candidate_wrong_fraction"] = brightest_wrong / visible if visible else float("nan")
        out[name] = row
    return out


def wire_quality(wires: dict, ground_truth: dict | None) -> dict:
    """Blobs and wire matches; against the truth: centre errors, wrong assignments, recall."""
    frames = wires.get("frames", {})
    matched = sum(len(f["matches"]) for f in frames.values())
    row = {"frames": len(frames), "matched": matched, "blobs": sum(len(f["blobs"]) for f in frames.values())}
    gt_val = {int(f["id"]): f for f in (ground_truth or {}).get("validation", {}).get("frames", [])}
    if gt_val:
        err, wrong_id, total_truth = [], 0, 0
        for fid_s, f in frames.items():
            g = gt_val.get(int(fid_s))
            if g is None:
                continue
            truth = {str(w["id"]): np.asarray(w["uv"], float) for w in g["wires"]}
            total_truth += len(truth)
            for m in f["matches"]:
                uv = np.asarray(m["uv"], float)
                if m["wire"] in truth:
                    e = float(np.linalg.norm(uv - truth[m["wire"]]))
                    nearest = min(truth, key=lambda k: np.linalg.norm(uv - truth[k]))
                    if nearest != m["wire"]:
                        wrong_id += 1
                    else:
                        err.append(e)
        row["centre_error_px"] = _stats(err)
        row["wrong_assignments"] = wrong_id
        row["true_crossings"] = total_truth
        row["recall"] = len(err) / total_truth if total_truth else float("nan")
    return row


def measurement_quality(tracking, segments: dict, wires: dict, calibration_all: dict | None, ground_truth: dict | None,
                        measurements: dict | None = None) -> dict:
    """All figures as a nested dict (see :func:`quality_markdown` for their meaning);
    ``measurements`` is measurements.json as loaded (for the physics prior's counts)."""
    return {
        "tracking": tracking_quality(tracking, ground_truth),
        "segmentation": segmentation_quality(segments, calibration_all, ground_truth, measurements),
        "wires": wire_quality(wires, ground_truth),
    }


def quality_markdown(q: dict, dataset: str) -> str:
    """The figures of :func:`measurement_quality` as a Markdown page."""
    L = [f"# Measurement quality: {dataset}", ""]
    L += ["## Tracking (checkerboard poses)", "", "| sequence | kept | dropped | board RMS median (px) | rotation error median / p95 (deg) | translation error median / p95 (mm) |", "|---|---|---|---|---|---|"]
    for name, r in q["tracking"].items():
        if name == "phantoms":
            continue
        rot = r.get("pose_rotation_deg")
        tr = r.get("pose_translation_mm")
        L.append(f"| {name} | {r['kept']} | {len(r['dropped'])} | {r['board_rms_px']['median']:.3f} | "
                 + (f"{rot['median']:.3f} / {rot['p95']:.3f}" if rot else "n/a") + " | "
                 + (f"{tr['median']:.3f} / {tr['p95']:.3f}" if tr else "n/a") + " |")
    for name, r in q["tracking"].items():
        if name != "phantoms":
            for fid, why in r["dropped"]:
                L.append(f"- {name} frame {fid} dropped: {why}")
    if q["tracking"].get("phantoms"):
        L += ["", "Phantom poses against ground truth: " + "; ".join(
            f"{k} {v['rotation_deg']:.3f} deg, {v['translation_mm']:.3f} mm" for k, v in q["tracking"]["phantoms"].items())]
    L += ["", "## Line candidates (segmentation)", ""]
    has_gt = any("recall" in r for r in q["segmentation"].values())
    head = "| sequence | frames | candidates per frame | frames without candidate | RANSAC inlier frames |"
    sep = "|---|---|---|---|---|"
    if has_gt:
        head += f" plane visible | candidate within {LINE_TOL_PX:g} px of the true echo | wrong candidates per frame | best-scored candidate wrong |"
        sep += "---|---|---|---|"
    L += [head, sep]
    for name, r in q["segmentation"].items():
        line = (f"| {name} | {r['frames']} | {r['candidates_per_frame']:.2f} | {r['frames_without_candidate']} | "
                f"{r.get('ransac_inlier_frames', 'n/a')}/{r.get('ransac_frames', 'n/a')} |")
        if has_gt:
            line += (f" {r['frames_plane_visible']} | {r['frames_with_candidate_on_plane']} ({100 * r['recall']:.0f} %) | "
                     f"{r['wrong_candidates_per_frame']:.2f} | {100 * r['best_candidate_wrong_fraction']:.0f} % |")
        L.append(line)
    prior_rows = {k: r["prior"] for k, r in q["segmentation"].items() if "prior" in r}
    if prior_rows:
        L += ["", "Physics prior (candidates behind a near-parallel candidate on the same scan lines, demoted "
              "from RANSAC's samples):", ""]
        for name, pr in prior_rows.items():
            if not pr["applied"]:
                L.append(f"- {name}: not applied")
                continue
            txt = f"- {name}: {pr['demoted']} candidates demoted in {pr['frames_with_demoted']} frames"
            if "demoted_on_true_echo" in pr:
                txt += f"; {pr['demoted_on_true_echo']} of them on the true echo (within {LINE_TOL_PX:g} px)"
            L.append(txt)
    for name, r in q["segmentation"].items():
        if "competing_model_frames" in r:
            a, b = r["competing_model_frames"]
            L.append(f"- {name}: a competing consistent model was found (inlier frames {a} and {b}); see the "
                     "calibration's diagnostics.competing_models")
    w = q["wires"]
    L += ["", "## Wire points (validation)", "", f"{w['frames']} frames, {w['blobs']} blobs, {w['matched']} matched to wires."]
    if "centre_error_px" in w:
        c = w["centre_error_px"]
        L.append(f"Against ground truth: {c['n']} of {w['true_crossings']} true crossings found ({100 * w['recall']:.0f} %), "
                 f"centre error median {c['median']:.2f} px, p95 {c['p95']:.2f} px; {w['wrong_assignments']} wrong wire assignments.")
    return "\n".join(L) + "\n"
