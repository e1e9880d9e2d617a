"""A front-end option off (the default) and on, on the real KITTI extracts, their rendered twins and
the clean scenario drives: ``--option regional_noise`` (stereovo/regional_noise.py),
``--option centre_rotation`` (``[motion] rotation_from = "centre"``, stereovo/motion.py),
``--option triangulation_weighting`` (``[motion] weighting = "triangulation"``, the default until
2026-12-22; ``results/kitti/tracking_weighting.md`` holds the same comparison from when "tracking"
was the option), ``--option tracking_sandwich`` (``covariance = "sandwich"`` with the default
weighting), ``--option klt_convergence`` (``[tracking] klt_epsilon = 0.001``,
``klt_iterations = 40``), ``--option track_residuals`` (``[motion] track_residual_weighting``,
stereovo/track_residuals.py), ``--option error_field`` (``[motion] error_field_share = 0.3``,
stereovo/error_field.py) or ``--option error_field_sandwich`` (that and ``covariance = "sandwich"``).

Per drive, VO and VO+NHC horizontal RMS / distance with the option off and on, and VO+NHC with
``[direction_bias] estimate`` beside them; on the real extracts against both references (the
recorded poses and the sounder one, ``bench.extracts.sound_reference``, and that one with its heading
turned onto the OXTS record's own velocity, ``bench.extracts.turn_onto_velocity``) with libviso2 beside them,
and VO's error split into its rotation and translation parts (``stereovo.evaluation.error_part``);
on the raw drives VO's yaw-rate bias against the OXTS gyros taken with the record's delay (mean +-
its standard error). The long routes are measured by ``stereovo bench --sim`` with ``--config``
(results/sim-kitti/OPTION, results/sim-clean-1242x375/OPTION).

Writes results/kitti/OPTION.md and OPTION.json.

    python -m bench.front_end_option --option centre_rotation [--kitti-root ../shared/kitti] [--out results/kitti]
"""

from __future__ import annotations

import copy
from pathlib import Path

import numpy as np

from bench.extracts import argument_parser, extracts_with_libviso2, scenario_drives, sound_reference, turn_onto_velocity, write_results
from stereovo.config import Config
from stereovo.datasets import open_dataset
from stereovo.diagnostics import motion_error_statistics, motion_rates
from stereovo.evaluation import drive_metrics, error_part
from stereovo.geometry import inv_T
from stereovo.io import read_pose_file
from stereovo.pipeline import run, run_vo

#: the rendered twins of the extracts, by the label the table gives them
TWINS = {"twin_2011_09_26_drive_0039": "twin of raw 0039", "twin_2011_09_26_drive_0005": "twin of raw 0005",
         "twin_odometry_00": "twin of odometry 00"}  # fmt: skip


#: option name -> (its title in the table, the [motion] keys and their values when on)
OPTIONS = {"regional_noise": ("regional noise weighting", {"regional_noise": True}),
           "centre_rotation": ("rotation from the centre-weighted fit", {"rotation_from": "centre"}),
           "triangulation_weighting": ("independent pixels (the earlier default) as the fit's weight instead of the tracking chain",
                                       {"weighting": "triangulation"}),
           "tracking_sandwich": ("tracking-chain weight with the sandwich covariance",
                                 {"weighting": "tracking", "covariance": "sandwich"}),
           "track_residuals": ("tracks whose residuals keep one sign weighted down", {"track_residual_weighting": True}),
           "error_field": ("a smooth error field shared by nearby points in the fit's weight (share 0.3)",
                           {"error_field_share": 0.3}),
           "error_field_sandwich": ("error field in the fit's weight with the sandwich covariance",
                                    {"error_field_share": 0.3, "covariance": "sandwich"}),
           # [tracking] keys are written "tracking.KEY"
           "klt_convergence": ("KLT run to a tenth of the default's stopping step (klt_epsilon 0.001 px, up to 40 iterations)",
                               {"tracking.klt_epsilon": 0.001, "tracking.klt_iterations": 40})}  # fmt: skip


def config(option: str, on: bool) -> Config:
    cfg = Config()
    if on:
        for key, value in OPTIONS[option][1].items():
            section, _, name = key.rpartition(".")
            setattr(getattr(cfg, section or "motion"), name, value)
    return cfg


def scores(ds, motions, cfg: Config, first: int, T_lib: np.ndarray | None) -> dict:
    part = ds.limit(first) if first else ds
    r = run(part, cfg, progress=False, motions=motions[first:])
    ref = part.reference.T_enu_cam0
    cfg_b = copy.deepcopy(cfg)
    cfg_b.direction_bias.estimate = True
    r_b = run(part, cfg_b, progress=False, motions=motions[first:])
    out = {"VO": drive_metrics(r.T_enu_vo, ref).relative_horizontal_error_pct,
           "VO+NHC": drive_metrics(r.T_enu_vo_nhc, ref).relative_horizontal_error_pct,
           "VO+NHC, direction bias": drive_metrics(r_b.T_enu_vo_nhc, ref).relative_horizontal_error_pct,
           "rotation part": drive_metrics(error_part(r.T_enu_vo, ref, "rotation"), ref).relative_horizontal_error_pct,
           "translation part": drive_metrics(error_part(r.T_enu_vo, ref, "translation"), ref).relative_horizontal_error_pct}  # fmt: skip
    if T_lib is not None:
        T_l = ref[0] @ inv_T(T_lib[first]) @ T_lib[first:]
        out["libviso2"] = drive_metrics(T_l, ref).relative_horizontal_error_pct
    return out


def drive_row(option: str, path: Path, T_lib: np.ndarray | None, name: str = "", kitti_root: Path | None = None) -> dict:
    row = {}
    for on in (False, True):
        ds = open_dataset(path)
        cfg = config(option, on)
        motions, _ = run_vo(ds, cfg, progress=False)
        entry = {"recorded poses" if T_lib is not None else "exact truth": scores(ds, motions, cfg, 0, T_lib)}
        if T_lib is not None:
            if ds.oxts is not None:
                from bench.vo_real import oxts_rates

                s = motion_error_statistics(motion_rates(motions)[0], oxts_rates(ds))["yaw_rate"]
                entry["yaw_rate_bias_mrad_s"] = [1e3 * s["mean"], 1e3 * s["sem"]]
            first = sound_reference(ds)
            entry["sounder reference"] = scores(ds, motions, cfg, first, T_lib)
            turned = ds.limit(first)  # that reference with its heading turned onto the record's velocity
            if kitti_root is not None and turn_onto_velocity(name, turned, kitti_root, first):
                entry["sounder, heading on the velocity"] = scores(turned, motions[first:], cfg, 0, T_lib[first:])
        row["on" if on else "off"] = entry
    return row


def markdown(option: str, rows: dict[str, dict]) -> str:
    lines = [f"# The front end's {OPTIONS[option][0]}, off (the default) and on", "",
             f"Written by `python -m bench.front_end_option --option {option}` (module docstring: method). Horizontal "
             "RMS / distance (%); `on / off` the ratio of the two; `+ dir. bias` VO+NHC with `[direction_bias] estimate`. "
             "VO's rotation and translation parts as in `error_sources.md`.", "",
             "| drive | reference | VO off | VO on | on / off | VO+NHC off | VO+NHC on | on / off | + dir. bias off / on | "
             "rotation part off / on | translation part off / on | libviso2 |",
             "| --- | --- | ---: | ---: | ---: | ---: | ---: | ---: | ---: | ---: | ---: | ---: |"]  # fmt: skip
    for drive, row in rows.items():
        for ref_name in row["off"]:
            if ref_name.endswith("_s"):
                continue
            a, b = row["off"][ref_name], row["on"][ref_name]
            lib = f"{a['libviso2']:.3f}" if "libviso2" in a else "n/a"
            lines.append(f"| {drive} | {ref_name} | {a['VO']:.3f} | {b['VO']:.3f} | {b['VO'] / a['VO']:.2f} | "
                         f"{a['VO+NHC']:.3f} | {b['VO+NHC']:.3f} | {b['VO+NHC'] / a['VO+NHC']:.2f} | "
                         f"{a['VO+NHC, direction bias']:.3f} / {b['VO+NHC, direction bias']:.3f} | "
                         f"{a['rotation part']:.3f} / {b['rotation part']:.3f} | "
                         f"{a['translation part']:.3f} / {b['translation part']:.3f} | {lib} |")  # fmt: skip
    lines += ["", "VO's yaw-rate bias against the OXTS gyros taken with the record's delay (mrad/s, mean +- its standard error):", "",
              "| drive | off | on |", "| --- | ---: | ---: |"]  # fmt: skip
    for drive, row in rows.items():
        if "yaw_rate_bias_mrad_s" in row["off"]:
            (m0, s0), (m1, s1) = row["off"]["yaw_rate_bias_mrad_s"], row["on"]["yaw_rate_bias_mrad_s"]
            lines.append(f"| {drive} | {m0:+.2f} +- {s0:.2f} | {m1:+.2f} +- {s1:.2f} |")
    return "\n".join(lines) + "\n"


def main(argv: list[str] | None = None, option: str | None = None) -> None:
    ap = argument_parser(__doc__)
    if option is None:
        ap.add_argument("--option", choices=sorted(OPTIONS), required=True)
    args = ap.parse_args(argv)
    option = option or args.option
    from bench.fidelity import render_twin
    from stereovo.simulated import cache_root

    rows = {}
    for name, (path, lib_path) in extracts_with_libviso2(args.kitti_root).items():
        rows[name] = drive_row(option, path, read_pose_file(lib_path)[0], name, args.kitti_root)
        print(f"{name}: done", flush=True)
    for scenario, label in TWINS.items():
        for profile in ("clean", "kitti"):
            path = render_twin(scenario, profile, args.kitti_root, cache_root() / "fidelity")
            rows[f"{label}, {profile}"] = drive_row(option, path, None)
    for name, path in scenario_drives().items():
        rows[name] = drive_row(option, path, None)
    write_results(args.out, option, {"written_by": f"python -m bench.front_end_option --option {option}", "drives": rows},
                  markdown(option, rows))


if __name__ == "__main__":
    main()
