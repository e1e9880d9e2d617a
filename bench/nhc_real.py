"""NHC on the real KITTI extracts and on the simulated scenario drives: the paper's filter against ours.

The front end runs once per drive; the filter then runs with each configuration on the same motions:

- ``paper``: the paper's filter (``[filter] adaptive_model_error = false``): R_pnp as eq. 4 gives it;
- ``default``: with the model-error estimate from NHC's innovations (stereovo/model_error.py);
- ``no correlation``: R_pnp's translation-rotation block dropped (NHC then fixes only the lateral
  velocity; the ablation of the paper's mechanism);
- ``mount yaw``: the default with the camera mount yaw estimated (``[mount_yaw] estimate``);
- ``direction bias``: the default with VO's direction-of-travel bias learned on the straights and
  turned out of every motion (``[direction_bias] estimate``, stereovo/direction_bias.py);
- the gate at 0.05 rad/s instead of 0.02, NHC's sigma at 0.05 m/s instead of 0.01, and (KITTI only)
  NHC expressed at the car's OXTS unit through its lever arm, at mid-interval.

Per drive: VO's horizontal RMS / distance and each configuration's VO+NHC horizontal RMS over VO's
(below 1: NHC helps), the share of epochs NHC applied at, and the model-error estimate sigma_v at
the end (VO's lateral-velocity error beyond R_pnp). Real drives first (the result that counts), the
clean simulated scenario drives beside them (``$STEREOVO_CACHE`` or ~/.cache/stereovo, rendered by
the scenario suite; skipped where absent).

Writes results/kitti/nhc_real.md and nhc_real.json.

    python -m bench.nhc_real [--kitti-root ../shared/kitti]
"""

from __future__ import annotations

import copy
import os
from pathlib import Path

from bench.extracts import argument_parser, extract_paths, scenario_drives, sound_reference, turn_onto_velocity, write_results
from stereovo.config import Config
from stereovo.datasets import open_dataset
from stereovo.evaluation import drive_metrics
from stereovo.filter import VONHCFilter
from stereovo.geodesy import T_ecef_enu
from stereovo.pipeline import run, run_vo, start_state

#: camera 0 -> the OXTS unit of the KITTI car (calib_imu_to_velo, calib_velo_to_cam, R_rect_00 of
#: 2011_09_26, in camera 0's frame, m): where OXTS's own lateral velocity vl is ~0 on the straights
KITTI_IMU_LEVER_ARM = (-0.314, 0.720, -1.089)


def configurations(kitti: bool = True) -> dict[str, Config]:
    names = ["paper", "default", "no correlation", "mount yaw", "direction bias", "gate 0.05 rad/s", "NHC sigma 0.05 m/s",
             "lever arm to the IMU"]  # fmt: skip
    out = {n: Config() for n in names}
    out["paper"].filter.adaptive_model_error = False
    out["no correlation"].filter.use_pnp_correlation = False
    out["mount yaw"].mount_yaw.estimate = True
    out["direction bias"].direction_bias.estimate = True
    out["gate 0.05 rad/s"].nhc.yaw_rate_threshold = 0.05
    out["NHC sigma 0.05 m/s"].nhc.lateral_sigma = 0.05
    if kitti:  # the lever arm is the KITTI car's; the testbench car has its own (configs/sim_rear_axle.toml)
        out["lever arm to the IMU"].nhc.lever_arm = KITTI_IMU_LEVER_ARM
        out["lever arm to the IMU"].nhc.mid_interval = True
    else:
        del out["lever arm to the IMU"]
    return out


def final_sigma_v(motions, ds, config: Config) -> float:
    """The model-error estimate sigma_v (m/s) after the last epoch of a default filter run."""
    ref, v0, w0 = start_state(ds)
    flt = VONHCFilter(T_ecef_enu(ref.lla0) @ ref.T_enu_cam0[0], copy.deepcopy(config), v_c0=v0, omega0=w0)
    for m in motions[1:]:
        flt.step(m)
    return flt.model_error.lateral_velocity_sigma if flt.model_error is not None else float("nan")


def drive_row(path: Path, kitti: bool, sound: bool = False, turn: tuple[str, Path] | None = None) -> dict | None:
    """NHC's effect under each configuration; ``sound``: judged by the sounder reference
    (``bench.extracts.sound_reference``: OXTS rates dead-reckoned, or from the first measured frame);
    ``turn`` (extract name, KITTI root): that reference with its heading turned onto the record's own
    velocity (``bench.extracts.turn_onto_velocity``; None where the record cannot say)."""
    ds = open_dataset(path)
    motions, _ = run_vo(ds, Config(), progress=False)
    if sound:
        first = sound_reference(ds)
        if first:
            ds, motions = ds.limit(first), motions[first:]
        if turn is not None and not turn_onto_velocity(turn[0], ds, turn[1], first):
            return None
    ref = ds.reference.T_enu_cam0
    row = {}
    for name, cfg in configurations(kitti).items():
        r = run(ds, cfg, progress=False, motions=motions)
        vo, nhc = drive_metrics(r.T_enu_vo, ref), drive_metrics(r.T_enu_vo_nhc, ref)
        row["vo_pct"] = vo.relative_horizontal_error_pct
        row[name] = nhc.horizontal_rms_m / vo.horizontal_rms_m
        if name == "default":
            row["nhc_applied"] = float(r.nhc_applied[1:].mean())
    row["sigma_v"] = final_sigma_v(motions, ds, Config())
    return row


def twin_drives(kitti_root: Path) -> dict[str, Path]:
    """The digital twins of the real extracts (bench/fidelity.py's, rendered and cached there), clean
    and with the kitti realism profile: does the KITTI-like world reproduce what NHC does on the road?"""
    try:
        import sim.gl  # noqa: F401  (MuJoCo and an off-screen GL context)
    except ImportError:  # no MuJoCo: the real extracts and the cached scenario drives only
        return {}
    from bench.fidelity import DRIVES, render_twin

    cache = Path(os.environ.get("STEREOVO_CACHE", Path.home() / ".cache" / "stereovo")) / "fidelity"
    labels = {"raw0039": "raw 0039", "raw0005": "raw 0005", "odo00": "odometry 00 (frames 0-99)"}
    out = {}
    for key, (_, _, scenario) in DRIVES.items():
        for profile in ("clean", "kitti"):
            out[f"twin {labels[key]}, {profile}"] = render_twin(scenario, profile, kitti_root, cache)
    return out


def markdown(rows: dict[str, dict]) -> str:
    names = list(configurations())
    out = ["# NHC on real and simulated drives: VO+NHC horizontal RMS over VO's", "",
           "Written by `python -m bench.nhc_real` (module docstring: method). Below 1: NHC helps. A real extract's "
           "second row is judged by the sounder reference (raw: the OXTS rates dead-reckoned; odometry 00: from its "
           "first measured frame; `results/kitti/reference_error.md`); a third, where the OXTS record has 20 gentle "
           "packets, judges by that reference with its heading turned onto the record's own velocity (the record's "
           "heading error there taken out; `reference_error.md`, `oxts_lateral.md`).", "",
           "| drive | VO RMS / distance (%) | NHC on | " + " | ".join(names) + " | sigma_v at the end (m/s) |",
           "| --- | ---: | ---: | " + " | ".join("---:" for _ in names) + " | ---: |"]
    for drive, r in rows.items():
        out.append(f"| {drive} | {r['vo_pct']:.3f} | {100 * r['nhc_applied']:.0f} % | "
                   + " | ".join(f"{r[n]:.2f}" if n in r else "n/a" for n in names) + f" | {r['sigma_v']:.4f} |")
    return "\n".join(out) + "\n"


def main(argv: list[str] | None = None) -> None:
    args = argument_parser(__doc__).parse_args(argv)
    drives = extract_paths(args.kitti_root)
    if not drives:
        raise SystemExit(f"no KITTI extract under {args.kitti_root}")
    drives.update(twin_drives(args.kitti_root))
    drives.update(scenario_drives())
    rows = {}
    for name, path in drives.items():
        print(f"{name}: {path}")
        real = not name.startswith(("sim ", "twin "))
        rows[name] = drive_row(path, kitti=real)
        if real:
            rows[f"{name}, sounder reference"] = drive_row(path, kitti=True, sound=True)
            turned = drive_row(path, kitti=True, sound=True, turn=(name, args.kitti_root))
            if turned is not None:
                rows[f"{name}, sounder reference, heading on the record's velocity"] = turned
    write_results(args.out, "nhc_real", rows, markdown(rows))


if __name__ == "__main__":
    main()
