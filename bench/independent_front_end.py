"""Is VO's leftward yaw-rate drift on the real frames in its tracker? Our KLT front end against an
independent one, both feeding the same motion estimator, on the real KITTI extracts.

The independent front end detects SIFT keypoints (OpenCV; scale-space extrema, localised to a sub-pixel
in each image on its own) in all four images of an epoch and matches their descriptors in a circle,
as libviso2 matches its detected features (StereoScan, Geiger et al. 2011): previous left -> previous
right (stereo, same row within ``ROW_GATE``), previous left -> current left and previous right ->
current right (temporal, within a window), current left -> current right, and keeps a track only where
the circle closes. Matches are mutual nearest neighbours among the gated candidates with Lowe's ratio
test. No template is carried from frame to frame, so what KLT does to a patch (its deformation under
the image motion, the aperture problem of an edge under the pair's vertical offset) is not in these
tracks. Its tracks go through ``StereoOdometry.motion_from_tracks``: triangulation, the disparity
offset, RANSAC, the weighting and eq. 4 are the same for both.

Per extract and front end, with the default motion fit and with ``[motion] rotation_from = "centre"``
(libviso2's weighting for the rotation): the yaw-rate error against the OXTS gyros taken with the
record's delay (raw drives; odometry 00: its ground truth's pose increments), overall and split by the
reference's turn direction (``bench.vo_real.yaw_error_by_turn``), the paired KLT - SIFT difference
(the reference's noise cancels in it), the speed bias, and libviso2 on the same frames; then the
vertical disparity (right row - left row) of each front end's stereo matches fitted as
a + b x + c y + e x y over the normalised image coordinates: a field the two front ends measure
alike is the images' (the rectification's), not a tracker's.

Writes results/kitti/independent_front_end.md and .json.

    python -m bench.independent_front_end [--kitti-root ../shared/kitti] [--out results/kitti]
"""

from __future__ import annotations

import copy
import time

import cv2
import numpy as np

from bench.extracts import argument_parser, extracts_with_libviso2, write_results
from bench.fidelity import vertical_disparity_terms
from bench.vo_real import oxts_rates, yaw_error_by_turn
from stereovo.camera import StereoRig
from stereovo.config import Config
from stereovo.datasets import open_dataset
from stereovo.diagnostics import motion_error_statistics, motion_rates, pose_increment_rates
from stereovo.disparity_offset import stereo_observations
from stereovo.io import read_pose_file
from stereovo.motion import STEREO_ROWS, predict
from stereovo.odometry import StereoOdometry
from stereovo.tracking import StereoTracks

ROW_GATE = 1.5  # px: |right row - left row| of a stereo match (the tracker's max_row_difference)
MAX_DISPARITY = 200.0  # px
TEMPORAL_GATE = (120.0, 60.0)  # px: |du|, |dv| of a temporal match (0005's turns move the image ~10 px a frame)
RATIO = 0.8  # Lowe's ratio test
FIT_OPTIONS = {"default": {}, "centre rotation": {"rotation_from": "centre"}}


def _gated_matches(desc_a, desc_b, gate: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
    """Mutual nearest neighbours a <-> b among the pairs ``gate`` allows (n_a, n_b), each passing the
    ratio test against its second-best gated candidate: indices (ia, ib)."""
    if len(desc_a) < 2 or len(desc_b) < 2:
        return np.empty(0, int), np.empty(0, int)
    matcher = cv2.BFMatcher(cv2.NORM_L2)
    mask = gate.astype(np.uint8)

    def best(q, t, m):
        out = np.full(len(q), -1)
        for knn in matcher.knnMatch(q, t, k=2, mask=m):
            # the ratio test where there is a second gated candidate; a lone candidate is kept
            if len(knn) == 1 or (len(knn) == 2 and knn[0].distance < RATIO * knn[1].distance):
                out[knn[0].queryIdx] = knn[0].trainIdx
        return out

    ab, ba = best(desc_a, desc_b, mask), best(desc_b, desc_a, np.ascontiguousarray(mask.T))
    ia = np.flatnonzero(ab >= 0)
    mutual = ba[ab[ia]] == ia
    return ia[mutual], ab[ia[mutual]]


def stereo_gate(left: np.ndarray, right: np.ndarray) -> np.ndarray:
    """Pairs (left i, right j) on the same row within ROW_GATE with a disparity in [0.5, MAX_DISPARITY]."""
    d = left[:, None, 0] - right[None, :, 0]
    return (np.abs(left[:, None, 1] - right[None, :, 1]) <= ROW_GATE) & (d >= 0.5) & (d <= MAX_DISPARITY)


def temporal_gate(prev: np.ndarray, cur: np.ndarray) -> np.ndarray:
    du, dv = TEMPORAL_GATE
    return (np.abs(prev[:, None, 0] - cur[None, :, 0]) <= du) & (np.abs(prev[:, None, 1] - cur[None, :, 1]) <= dv)


class SiftFrontEnd:
    """SIFT keypoints matched in a circle; :meth:`process` gives each epoch's StereoTracks."""

    def __init__(self, features: int = 3000, contrast_threshold: float = 0.02):
        self.sift = cv2.SIFT_create(nfeatures=features, contrastThreshold=contrast_threshold)
        self.prev = None

    def _image(self, img: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
        kp, desc = self.sift.detectAndCompute(img, None)
        pts = np.float32([k.pt for k in kp]).reshape(-1, 2)
        return pts, (desc if desc is not None else np.empty((0, 128), np.float32))

    def process(self, left: np.ndarray, right: np.ndarray) -> StereoTracks:
        (pl, dl), (pr, dr) = self._image(left), self._image(right)
        il, ir = _gated_matches(dl, dr, stereo_gate(pl, pr))
        cur = (pl, dl, pr, dr, dict(zip(il.tolist(), ir.tolist())))
        tracks = StereoTracks(np.empty(0, np.int64), *(np.empty((0, 2), np.float32),) * 4)
        if self.prev is not None:
            ppl, pdl, ppr, pdr, pstereo = self.prev
            a, b = _gated_matches(pdl, dl, temporal_gate(ppl, pl))
            ar, br = _gated_matches(pdr, dr, temporal_gate(ppr, pr))
            right_next = dict(zip(ar.tolist(), br.tolist()))
            rows = [(i, pstereo[i], j, cur[4][j]) for i, j in zip(a.tolist(), b.tolist())
                    if i in pstereo and j in cur[4] and right_next.get(pstereo[i]) == cur[4][j]]  # fmt: skip
            r = np.array(rows, int).reshape(-1, 4)
            tracks = StereoTracks(np.arange(len(r), dtype=np.int64), ppl[r[:, 0]], ppr[r[:, 1]], pl[r[:, 2]], pr[r[:, 3]])
        self.prev = cur
        return tracks


def run_front_end(ds, cfg: Config, front_end: str, tracks_cache: list | None = None):
    """Motions of a drive with ``front_end`` "klt" (StereoOdometry.step) or "sift" (the tracks of
    SiftFrontEnd, or ``tracks_cache`` from an earlier pass, through motion_from_tracks); returns the
    motions, each epoch's tracks and the seconds taken."""
    vo = StereoOdometry(ds.rig, cfg, overlap=False)
    sift = SiftFrontEnd() if front_end == "sift" and tracks_cache is None else None
    motions, tracks, t0 = [], [], time.perf_counter()
    for k in range(len(ds)):
        if front_end == "klt":
            motions.append(vo.step(ds[k]))
            tracks.append(vo.last_tracks)
            continue
        if tracks_cache is not None:
            tr, t = tracks_cache[k], float(ds.timestamps[k])
        else:
            frame = ds[k]
            tr, t = sift.process(frame.left, frame.right), frame.t
        motions.append(vo.motion_from_tracks(tr, k, t))
        tracks.append(tr)
    vo.finish()
    return motions, tracks, time.perf_counter() - t0


def vertical_disparity_field(tracks: list, rig: StereoRig) -> dict[str, float]:
    """Right row - left row of the current stereo matches fitted as a + b x + c y + e x y (px), x, y
    the normalised image coordinates of the left point; with the fit's residual spread and count."""
    P = np.concatenate([np.column_stack([t.cur_left, t.cur_right]) for t in tracks if t is not None and len(t)])
    x, y, dv = (P[:, 0] - rig.u0) / rig.fx, (P[:, 1] - rig.v0) / rig.fy, P[:, 3] - P[:, 1]
    a, b, c, e = vertical_disparity_terms(x, y, dv)
    return {"a": float(a), "b_x": float(b), "c_y": float(c), "e_xy": float(e),
            "residual_sd": float(np.std(dv - (a + b * x + c * y + e * x * y))), "n": int(len(dv))}  # fmt: skip


FAR_M = (15.0, 80.0)  # m: the far points whose residuals the borders' row reports
BORDER_X = 0.5  # normalised column beyond which a point is at a border


def border_residuals(motions: list, tracks: list, rig: StereoRig) -> dict[str, float]:
    """The far points' (FAR_M) mean uL residual (px) at each epoch's fitted motion, among the points
    within 1 px of it, in the left border (x < -BORDER_X), the centre and the right border: positive
    to the right. A disparity too small at a border makes that border's far points move outward of
    the fit (their predicted expansion falls short); a rotation error moves both borders alike."""
    rows = STEREO_ROWS["left"]
    parts: dict[str, list] = {"left": [], "centre": [], "right": []}
    for m, tr in zip(motions, tracks):
        if not m.ok or tr is None or len(tr) == 0:
            continue
        X, obs, _ = stereo_observations(tr.prev_left, tr.prev_right[:, 0], tr.cur_left, tr.cur_right, rig, m.disparity_offset)
        r = obs[:, rows] - predict(np.r_[m.angles, m.T], X, rig, jacobian=False, rows=rows)[0]
        far = (np.hypot(r[:, 0], r[:, 1]) < 1.0) & (np.abs(r[:, 2]) < 1.0) & (X[:, 2] > FAR_M[0]) & (X[:, 2] < FAR_M[1])
        x = (obs[:, 0] - rig.u0) / rig.fx
        for name, sel in (("left", x < -BORDER_X), ("centre", np.abs(x) <= BORDER_X), ("right", x > BORDER_X)):
            parts[name].append(r[far & sel, 0])
    out = {}
    for name, chunks in parts.items():
        v = np.concatenate(chunks) if chunks else np.empty(0)
        out[name] = float(v.mean()) if len(v) else float("nan")
        out[f"{name}_n"] = int(len(v))
    return out


def reference_rates(ds) -> tuple[np.ndarray, str]:
    """Per-epoch rates of the drive's reference: the delayed OXTS rates on a raw drive, the ground
    truth's pose increments on an odometry sequence; and its name."""
    if getattr(ds, "oxts", None) is not None:
        return oxts_rates(ds), "OXTS gyros (with the record's delay)"
    return pose_increment_rates(ds.reference.T_enu_cam0, ds.reference_timestamps), "ground truth's pose increments"


def _yaw_summary(est: np.ndarray, ref: np.ndarray, cov=None) -> dict:
    st = motion_error_statistics(est, ref, cov)
    return {"yaw_mean": st["yaw_rate"]["mean"], "yaw_sem": st["yaw_rate"]["sem"], "yaw_sd": st["yaw_rate"]["std"],
            "speed_mean": st["forward_speed"]["mean"], "speed_sem": st["forward_speed"]["sem"], "n": st["n"],
            "by_turn": yaw_error_by_turn(est, ref)}  # fmt: skip


def measure(name: str, path, libviso2_path) -> dict:
    ds = open_dataset(path)
    ref, ref_name = reference_rates(ds)
    lib = pose_increment_rates(read_pose_file(libviso2_path)[0], np.asarray(ds.timestamps, float))
    out = {"reference": ref_name, "frames": len(ds), "libviso2": _yaw_summary(lib, ref), "runs": {}, "field": {}, "borders": {}}
    cache: dict[str, list] = {}
    rates = {}
    for option, keys in FIT_OPTIONS.items():
        cfg = copy.deepcopy(Config())
        for k, v in keys.items():
            setattr(cfg.motion, k, v)
        for fe in ("klt", "sift"):
            motions, tracks, seconds = run_front_end(ds, cfg, fe, cache.get(fe) if fe == "sift" else None)
            cache.setdefault(fe, tracks)
            est, cov = motion_rates(motions)
            rates[(option, fe)] = est
            ok = [m for m in motions[1:] if m.ok]
            if option == "default":
                out["borders"][fe] = border_residuals(motions, tracks, ds.rig)
            out["runs"][f"{fe}, {option}"] = _yaw_summary(est, ref, cov) | {
                "tracks": float(np.mean([m.tracks for m in motions[1:]])), "inliers": float(np.mean([m.inliers for m in ok])) if ok else 0.0,
                "failed": len(motions) - 1 - len(ok), "seconds": seconds}  # fmt: skip
            print(f"{name}: {fe}, {option}: yaw {1e3 * out['runs'][f'{fe}, {option}']['yaw_mean']:+.3f} mrad/s ({seconds:.0f} s)", flush=True)
    for fe in ("klt", "sift"):
        out["field"][fe] = vertical_disparity_field(cache[fe], ds.rig)
    for option in FIT_OPTIONS:  # paired: the reference's noise cancels (split by the reference's turns)
        d = rates[(option, "klt")] - rates[(option, "sift")]
        out["runs"][f"klt - sift, {option}"] = _yaw_summary(d + ref, ref)
    return out


def markdown(results: dict) -> str:
    lines = ["# VO's yaw-rate drift: our KLT front end against an independent (SIFT) one", "",
             "Written by `python -m bench.independent_front_end` (module docstring: method). Both front ends feed the same "
             "motion estimator (`StereoOdometry.motion_from_tracks`: triangulation, disparity offset, RANSAC, weighting, eq. 4). "
             "Yaw-rate error (mrad/s) against the reference named per extract: mean +- standard error, then by the reference's "
             "turn direction (left turns: its rate below -0.05 rad/s; right: above 0.05), epochs in brackets. `klt - sift`: "
             "the two front ends' paired difference, where the reference's noise cancels.", ""]  # fmt: skip

    def cell(m, s, k=1e3):
        return f"{k * m:+.2f} +- {k * s:.2f}" if m is not None else "n/a"

    for name, r in results.items():
        lines += [f"## {name} ({r['frames']} frames; against the {r['reference']})", "",
                  "| front end, motion fit | yaw-rate error | left turns | straights | right turns | speed error (mm/s) | tracks / inliers per epoch |",
                  "| --- | ---: | ---: | ---: | ---: | ---: | ---: |"]  # fmt: skip
        rows = dict(r["runs"]) | {"libviso2 (its poses)": r["libviso2"]}
        for label, s in rows.items():
            turns = [f"{cell(*s['by_turn'][t][:2])} ({s['by_turn'][t][2]})" for t in ("left", "straight", "right")]
            speed = cell(s["speed_mean"], s["speed_sem"])
            counts = f"{s['tracks']:.0f} / {s['inliers']:.0f}" if "tracks" in s else ""
            lines.append(f"| {label} | {cell(s['yaw_mean'], s['yaw_sem'])} | " + " | ".join(turns) + f" | {speed} | {counts} |")
        lines += ["", "Vertical disparity of the stereo matches (right row - left row, px) fitted as a + b x + c y + e x y "
                  "(x, y normalised image coordinates; the image's corners are at x = +-0.85, y = +-0.25):", "",
                  "| front end | a | b | c | e (x y) | residual sd | matches |", "| --- | ---: | ---: | ---: | ---: | ---: | ---: |"]  # fmt: skip
        for fe, f in r["field"].items():
            lines.append(f"| {fe} | {f['a']:+.2f} | {f['b_x']:+.2f} | {f['c_y']:+.2f} | {f['e_xy']:+.2f} | {f['residual_sd']:.2f} | {f['n']} |")
        lines += ["", f"The far inliers' ({FAR_M[0]:.0f}-{FAR_M[1]:.0f} m) mean uL residual at each epoch's fitted motion (px, + to the right; "
                  f"borders beyond x = +-{BORDER_X}; default motion fit), points in brackets:", "",
                  "| front end | left border | centre | right border |", "| --- | ---: | ---: | ---: |"]  # fmt: skip
        for fe, b in r["borders"].items():
            lines.append(f"| {fe} | {b['left']:+.3f} ({b['left_n']}) | {b['centre']:+.3f} ({b['centre_n']}) | {b['right']:+.3f} ({b['right_n']}) |")
        lines.append("")
    return "\n".join(lines)


def main() -> None:
    args = argument_parser(__doc__).parse_args()
    results = {name: measure(name, path, lib) for name, (path, lib) in extracts_with_libviso2(args.kitti_root).items()}
    write_results(args.out, "independent_front_end", {"written_by": "python -m bench.independent_front_end", "units": "SI: rad/s, m/s, px",
                                                       "extracts": results}, markdown(results))  # fmt: skip


if __name__ == "__main__":
    main()
