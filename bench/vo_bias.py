"""Where VO's rotation-rate biases on real frames come from, and what VO's real per-epoch error is.

On each real KITTI extract the front end runs once; its tracks are kept, and the motion estimate is
re-run on them with each observation model (``motion.stereo_rows``), so the rows below differ in
that one choice and nothing else. Against the reference (the OXTS attitude of the raw drives and the
pose file of the odometry sequence; lateral displacement of the raw drives from the OXTS
velocities, whose frame-to-frame noise is far below that of differenced OXTS positions):

1. the residual vertical disparity of the rectified pairs (right row minus left row of every stereo
   match), its mean and its slope along the image columns;
2. per observation model, the mean rotation-rate error (pitch, yaw, roll about camera x, y, z) with its
   standard error: a bias that the model introduces shows here;
3. VO's real per-epoch error (yaw angle beta and lateral translation tx) against the sigmas R_pnp
   claims, and the measured correlation of the two against the one R_pnp claims (NHC reaches the
   heading only through it, docs/PAPER-NOTES.md note 6).

The clean simulated scenario drives the suite rendered (``$STEREOVO_CACHE`` or ~/.cache/stereovo)
are measured beside them where present, against their exact OXTS truth.

Writes results/kitti/vo_bias.md and vo_bias.json.

    python -m bench.vo_bias [--kitti-root ../shared/kitti] [--no-sim]
"""

from __future__ import annotations

from pathlib import Path

import numpy as np
from scipy.spatial.transform import Rotation

from bench.extracts import EXTRACTS, argument_parser, scenario_drives, write_results
from stereovo.config import Config
from stereovo.datasets import open_dataset
from stereovo.datasets.kitti_raw import read_T_cam0_imu
from stereovo.geometry import R_to_euler, euler_rotation, inv_T, relative_motion
from stereovo.motion import MotionEstimator
from stereovo.odometry import StereoOdometry
from stereovo.reference import interval_rates, read_oxts_folder

def oxts_camera_velocity(drive: Path) -> np.ndarray:
    """Camera-0 velocity (N, 3) in camera 0's frame from the OXTS velocities and gyros (lever arm included)."""
    packets = read_oxts_folder(drive / "oxts")
    T_cam_imu = read_T_cam0_imu(drive.parent)
    R_ci, r_cam_in_imu = T_cam_imu[:3, :3], inv_T(T_cam_imu)[:3, 3]
    out = []
    for p in packets:
        R_enu_imu = Rotation.from_euler("xyz", p[3:6]).as_matrix()  # Rz(yaw) Ry(pitch) Rx(roll)
        v_imu = R_enu_imu.T @ np.array([p[7], p[6], p[10]]) + np.cross(p[17:20], r_cam_in_imu)
        out.append(R_ci @ v_imu)
    return np.array(out)


def track_extract(path: Path) -> dict:
    """The front end's tracks of every epoch, and the reference's relative motions."""
    ds = open_dataset(path)
    vo = StereoOdometry(ds.rig, Config())
    ref = ds.reference.T_enu_cam0
    v_oxts = None
    if (path / "oxts").is_dir():  # each interval's mean lateral velocity, the record's delay undone
        v_oxts = interval_rates(oxts_camera_velocity(path)[:, 0], ds.oxts_timestamps, ds.oxts_rate_delay)
    epochs = []
    for i in range(len(ds)):
        m = vo.step(ds[i])
        if i == 0 or vo.last_tracks is None or not len(vo.last_tracks):
            continue
        rel = relative_motion(ref[i - 1], ref[i])  # T_c_p of the reference
        p_ref = np.concatenate([R_to_euler(rel[:3, :3]), rel[:3, 3]])
        if v_oxts is not None:  # lateral displacement from the OXTS velocity (T = -v dt, note 1)
            p_ref[3] = -v_oxts[i - 1] * m.dt
        epochs.append({"tracks": vo.last_tracks, "p_ref": p_ref, "rel": rel, "dt": m.dt})
    return {"rig": ds.rig, "epochs": epochs}


def vertical_disparity(data: dict) -> dict:
    rig = data["rig"]
    left = np.concatenate([e["tracks"].cur_left for e in data["epochs"]])
    right = np.concatenate([e["tracks"].cur_right for e in data["epochs"]])
    dv = right[:, 1] - left[:, 1]
    slope, offset = np.polyfit(left[:, 0] - rig.u0, dv, 1)
    return {"mean_px": float(dv.mean()), "median_px": float(np.median(dv)), "std_px": float(dv.std()),
            "slope_px_per_px": float(slope), "offset_at_u0_px": float(offset), "matches": int(len(dv))}


def reestimate(data: dict, stereo_rows: str) -> dict:
    """Motion of every epoch from the kept tracks with one observation model; errors against the reference."""
    cfg = Config()
    cfg.motion.stereo_rows = stereo_rows
    vo = StereoOdometry(data["rig"], cfg)
    est = MotionEstimator(data["rig"], cfg.motion)
    rate_err, p_err, sig, corr = [], [], [], []
    last = None
    for e in data["epochs"]:
        X_p, obs, prev, _ = vo.observations(e["tracks"])
        r = est.estimate(X_p, obs, last, prev)
        if isinstance(r, str):
            last = None
            continue
        last = r.params
        R_vo = euler_rotation(r.params[:3])
        # rotation rate of the camera (rad/s) about its own axes: -log(R_c_p) / dt
        w_vo = -Rotation.from_matrix(R_vo).as_rotvec() / e["dt"]
        w_ref = -Rotation.from_matrix(e["rel"][:3, :3]).as_rotvec() / e["dt"]
        rate_err.append(w_vo - w_ref)
        p_err.append(r.params - e["p_ref"])
        sig.append(np.sqrt(np.diag(r.R_pnp)))
        corr.append(r.R_pnp[1, 3] / np.sqrt(r.R_pnp[1, 1] * r.R_pnp[3, 3]))
    rate_err, p_err, sig = np.array(rate_err), np.array(p_err), np.array(sig)
    n = len(rate_err)
    return {
        "epochs": n,
        "rate_bias_mrad_s": (1e3 * rate_err.mean(0)).tolist(),
        "rate_bias_sem_mrad_s": (1e3 * rate_err.std(0) / np.sqrt(n)).tolist(),
        "beta_err_std_mrad": 1e3 * float(p_err[:, 1].std()),
        "beta_sigma_mrad": 1e3 * float(np.sqrt(np.mean(sig[:, 1] ** 2))),
        "tx_err_std_mm": 1e3 * float(p_err[:, 3].std()),
        "tx_sigma_mm": 1e3 * float(np.sqrt(np.mean(sig[:, 3] ** 2))),
        "tx_bias_mm": 1e3 * float(p_err[:, 3].mean()),
        "corr_beta_tx_measured": float(np.corrcoef(p_err[:, 1], p_err[:, 3])[0, 1]),
        "corr_beta_tx_claimed": float(np.mean(corr)),
    }


def markdown(results: dict) -> str:
    out = ["# VO's rotation-rate biases and real per-epoch error on the KITTI extracts (clean simulated drives beside them)", "",
           "Written by `python -m bench.vo_bias` (module docstring: method). The front end runs once per",
           "extract; each row re-estimates the motions from the same tracks with one observation model.", "",
           "## Residual vertical disparity of the rectified pairs (right row - left row)", "",
           "| extract | matches | mean (px) | median (px) | std (px) | slope along u (px/px) |",
           "| --- | ---: | ---: | ---: | ---: | ---: |"]
    for name, r in results.items():
        v = r["vertical_disparity"]
        out.append(f"| {name} | {v['matches']} | {v['mean_px']:+.3f} | {v['median_px']:+.3f} | {v['std_px']:.3f} | "
                   f"{v['slope_px_per_px']:+.2e} |")
    out += ["", "## Mean rotation-rate error (mrad/s, +- one standard error) by observation model", "",
            "Pitch, yaw, roll: rates about camera x (right), y (down), z (forward).", "",
            "| extract | stereo_rows | epochs | pitch | yaw | roll |", "| --- | --- | ---: | ---: | ---: | ---: |"]
    for name, r in results.items():
        for rows, m in r["models"].items():
            b, s = m["rate_bias_mrad_s"], m["rate_bias_sem_mrad_s"]
            out.append(f"| {name} | {rows} | {m['epochs']} | " + " | ".join(f"{b[k]:+.2f} +- {s[k]:.2f}" for k in range(3)) + " |")
    out += ["", "## Real per-epoch error against what R_pnp claims (default observation model)", "",
            "beta: the yaw angle of the epoch's motion; tx: its lateral translation (raw drives: against the",
            "OXTS velocities; odometry 00: against pose differences of its pose file, noisier).", "",
            "| extract | beta error std (mrad) | R_pnp sigma (mrad) | tx error std (mm) | R_pnp sigma (mm) | tx bias (mm) | "
            "corr(beta, tx) measured | claimed by R_pnp |", "| --- | ---: | ---: | ---: | ---: | ---: | ---: | ---: |"]
    for name, r in results.items():
        m = r["models"]["left"]
        out.append(f"| {name} | {m['beta_err_std_mrad']:.3f} | {m['beta_sigma_mrad']:.3f} | {m['tx_err_std_mm']:.2f} | "
                   f"{m['tx_sigma_mm']:.2f} | {m['tx_bias_mm']:+.2f} | {m['corr_beta_tx_measured']:+.2f} | "
                   f"{m['corr_beta_tx_claimed']:+.2f} |")
    return "\n".join(out) + "\n"


def main(argv: list[str] | None = None) -> None:
    ap = argument_parser(__doc__)
    ap.add_argument("--no-sim", action="store_true", help="leave out the cached clean scenario drives")
    args = ap.parse_args(argv)
    results = {}
    drives = {name: args.kitti_root / rel for name, rel in EXTRACTS.items()}
    if not args.no_sim:
        drives.update(scenario_drives())
    for name, path in drives.items():
        if not path.is_dir():
            print(f"{name}: {path} not found; skipped")
            continue
        print(f"{name}: tracking {path}")
        data = track_extract(path)
        results[name] = {"vertical_disparity": vertical_disparity(data),
                         "models": {rows: reestimate(data, rows) for rows in ("separate", "left")}}
    if not results:
        raise SystemExit(f"no KITTI extract under {args.kitti_root}")
    write_results(args.out, "vo_bias", results, markdown(results))


if __name__ == "__main__":
    main()
