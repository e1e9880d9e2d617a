"""The right image's column scale (``[motion] right_column_scale``) on the real KITTI extracts, their
kitti twins, and the same twins rendered with the right image magnified (``focal_error`` of the
kitti profile, sim/sensor.py: a known answer).

A rectified pair whose right image is magnified by m against the left carries a disparity error
that grows with the column; during forward motion the motion fit takes it up as a yaw rate, and no
residual shows it. Three things per drive:

1. **The sweep**: VO with the scale fixed at each of ``SCALES``: its yaw-rate and speed bias (raw
   drives: against the OXTS gyros and velocities taken with the record's delay; twins: exact truth),
   VO's and VO+NHC's horizontal RMS / distance against each reference (bench.extracts: the recorded
   poses, the sounder reference, that one with its heading turned onto the record's velocity) with
   libviso2 beside them.
2. **The gyro's scale**: the yaw-rate bias regressed on the scale over the sweep, and the scale where
   it is zero (its standard error: the bias's over the slope). On a twin the exact truth plays the
   gyro, which checks the method against the magnification the twin was rendered with.
3. **The images' own scale**: the two-view maximum-likelihood fit of every epoch's two stereo pairs
   (stereovo.disparity_offset.two_view_column_terms: motion and points free) with the offset and the
   scale free, and with a quadratic column term free beside them; information-weighted over the
   drive (the formal standard errors say how well each epoch's pixels fit, not how far the model is
   from the images).

Then the held-out check: the scale the gyro finds on raw 0005 (the turning drive, where the yaw rate
answers the scale most) applied to the other extracts (0039: the same calibration day; odometry 00:
another day's calibration of the same cameras).

Writes results/kitti/right_scale.md, .json and .png.

    python -m bench.right_scale [--kitti-root ../shared/kitti] [--out results/kitti]
"""

from __future__ import annotations

import numpy as np

from bench.extracts import argument_parser, extracts_with_libviso2, sound_reference, turn_onto_velocity, write_results
from bench.front_end_option import scores
from stereovo.config import Config
from stereovo.datasets import open_dataset
from stereovo.diagnostics import motion_error_statistics, motion_rates, pose_increment_rates
from stereovo.disparity_offset import column_terms_over_epochs
from stereovo.io import read_pose_file
from stereovo.odometry import StereoOdometry
from stereovo.pipeline import run_vo
from stereovo.right_scale import SCALES, zero_crossing

#: the twins' right image magnified by this (sim.sensor focal_error): the scale that undoes it is -m / (1 + m)
MAGNIFICATION = 6e-4
TWINS = {"twin of raw 0039": "twin_2011_09_26_drive_0039", "twin of raw 0005": "twin_2011_09_26_drive_0005"}
QUANTITIES = (("yaw_rate", 1e3, "mrad/s"), ("forward_speed", 1e3, "mm/s"), ("lateral_velocity", 1e3, "mm/s"))


def config(scale: float) -> Config:
    cfg = Config()
    cfg.motion.right_column_scale = scale
    return cfg


def biases(ds, motions, exact: bool) -> dict:
    """VO's yaw-rate, speed and lateral-velocity bias (mean, standard error) against the reference's rates."""
    if exact:
        ref = pose_increment_rates(ds.reference.T_enu_cam0, ds.reference_timestamps)
    elif ds.oxts is not None:
        from bench.vo_real import oxts_rates

        ref = oxts_rates(ds)
    else:
        return {}
    st = motion_error_statistics(motion_rates(motions)[0], ref)
    return {q: [k * st[q]["mean"], k * st[q]["sem"]] for q, k, _ in QUANTITIES}


def one_scale(path, scale: float, name: str, T_lib, kitti_root, exact: bool) -> dict:
    """VO at one fixed scale: its biases and its RMS against each reference."""
    ds = open_dataset(path)
    cfg = config(scale)
    motions, _ = run_vo(ds, cfg, progress=False)
    out = {"biases": biases(ds, motions, exact)}
    if exact:
        out["exact truth"] = scores(ds, motions, cfg, 0, None)
        return out
    out["recorded poses"] = scores(ds, motions, cfg, 0, T_lib)
    first = sound_reference(ds)
    out["sounder reference"] = scores(ds, motions, cfg, first, T_lib)
    turned = ds.limit(first)
    if turn_onto_velocity(name, turned, kitti_root, first):
        out["sounder, heading on the velocity"] = scores(turned, motions[first:], cfg, 0, T_lib[first:])
    return out


def gyro_scale(sweep: dict[float, dict]) -> dict | None:
    """The scale where the yaw-rate bias crosses zero (stereovo.right_scale.zero_crossing, the line
    ``stereovo calibrate`` fits), from the sweep's biases."""
    pts = [(s, r["biases"]["yaw_rate"]) for s, r in sweep.items() if r["biases"]]
    if len(pts) < 2:
        return None
    fit = zero_crossing([p[0] for p in pts], [1e-3 * p[1][0] for p in pts], [1e-3 * p[1][1] for p in pts])
    # slope in rad/s per unit of scale = mrad/s per 1e-3
    return {"scale": fit.scale, "sigma": fit.sigma, "slope_mrad_s_per_1e-3": fit.slope, "bias_at_0": 1e3 * fit.bias_at_zero,
            "resolved": fit.resolved}  # fmt: skip


def image_scales(path, term_sets: dict[str, tuple[str, ...]]) -> dict[str, dict]:
    """For each of ``term_sets`` (label -> terms), the offset and those terms from the two stereo pairs of
    every epoch of one default VO pass, information-weighted (stereovo.disparity_offset.column_terms_over_epochs)."""
    from bench.fidelity import record_offset_epochs
    from stereovo.datasets.base import stream

    ds = open_dataset(path)
    vo = StereoOdometry(ds.rig, Config(), overlap=False)
    epochs = record_offset_epochs(vo)
    for frame in stream(ds):
        vo.step(frame)
    vo.finish()
    out = {}
    for label, terms in term_sets.items():
        est, cov = column_terms_over_epochs(epochs, ds.rig, terms)
        sigma = np.sqrt(np.diag(cov))
        out[label] = {"offset_px": [float(est[0]), float(sigma[0])], "scale": [float(est[1]), float(sigma[1])],
                      **({"quadratic_px": [float(est[2]), float(sigma[2])]} if len(terms) > 1 else {})}  # fmt: skip
    return out


def drive(path, name: str, T_lib, kitti_root, exact: bool) -> dict:
    sweep = {s: one_scale(path, s, name, T_lib, kitti_root, exact) for s in SCALES}
    print(f"{name}: sweep done", flush=True)
    images = image_scales(path, {"images, offset and scale": ("scale",), "images, offset, scale and quadratic": ("scale", "quadratic")})
    return {"sweep": {f"{s:+.0e}": r for s, r in sweep.items()}, "gyro": gyro_scale(sweep), **images}


def markdown(rows: dict, chosen: float, held: dict) -> str:
    refs = ("sounder, heading on the velocity", "sounder reference", "recorded poses", "exact truth")
    lines = ["# The right image's column scale on the real extracts and their twins", "",
             "Written by `python -m bench.right_scale` (module docstring: method). `[motion] right_column_scale` = s: "
             "the right columns read as u0 + (1 + s) (u_R - u0). Biases: mean +- standard error over the epochs "
             "(raw drives against the OXTS record's gyros and velocities taken with its delay, twins against exact truth); "
             f"RMS: horizontal RMS / distance (%). The twins `magnified` have their right image rendered {MAGNIFICATION:.0e} "
             f"larger (the scale that undoes it: {-MAGNIFICATION / (1 + MAGNIFICATION):+.2e}).", "",
             "## Where the yaw-rate bias crosses zero, and what the images alone say", "",
             "| drive | yaw-rate bias at s = 0 (mrad/s) | its slope (mrad/s per 1e-3) | s where the bias is zero (gyro) | "
             "images: offset and scale | images: offset, scale and quadratic |",
             "| --- | ---: | ---: | ---: | ---: | ---: |"]  # fmt: skip
    for name, row in rows.items():
        g, a, b = row["gyro"], row["images, offset and scale"], row["images, offset, scale and quadratic"]
        gy = "n/a | n/a | n/a"
        if g:
            told = "" if g["resolved"] else " (not told)"
            gy = f"{g['bias_at_0']:+.2f} | {g['slope_mrad_s_per_1e-3']:+.2f} | {g['scale']:+.2e} +- {g['sigma']:.1e}{told}"
        lines.append(f"| {name} | {gy} | {a['scale'][0]:+.2e} +- {a['scale'][1]:.0e} (offset {a['offset_px'][0]:+.3f} px) | "
                     f"{b['scale'][0]:+.2e} +- {b['scale'][1]:.0e} (offset {b['offset_px'][0]:+.3f}, quadratic {b['quadratic_px'][0]:+.2f} px) |")  # fmt: skip
    lines += ["", "## The sweep", "",
              "| drive | s | yaw-rate bias (mrad/s) | speed bias (mm/s) | lateral bias (mm/s) | reference | VO | VO+NHC | libviso2 |",
              "| --- | ---: | ---: | ---: | ---: | --- | ---: | ---: | ---: |"]  # fmt: skip
    for name, row in rows.items():
        for s, r in row["sweep"].items():
            b = r["biases"]
            bs = " | ".join(f"{b[q][0]:+.2f} +- {b[q][1]:.2f}" if b else "n/a" for q, _, _ in QUANTITIES)
            for ref in refs:
                if ref in r:
                    lib = f"{r[ref]['libviso2']:.3f}" if "libviso2" in r[ref] else "n/a"
                    lines.append(f"| {name} | {s} | {bs} | {ref} | {r[ref]['VO']:.3f} | {r[ref]['VO+NHC']:.3f} | {lib} |")
                    bs = " | ".join([""] * 3)
    lines += ["", f"## Held out: the scale the gyro finds on raw 0005 ({chosen:+.2e}) on the other extracts", "",
              "| drive | reference | VO, s = 0 | VO, chosen s | ratio | VO+NHC, s = 0 | VO+NHC, chosen s | ratio | libviso2 | "
              "yaw-rate bias, s = 0 / chosen (mrad/s) | speed bias, s = 0 / chosen (mm/s) |",
              "| --- | --- | ---: | ---: | ---: | ---: | ---: | ---: | ---: | ---: | ---: |"]  # fmt: skip
    for name, h in held.items():
        zero, on = rows[name]["sweep"][f"{0.0:+.0e}"], h
        bz, bo = zero["biases"], on["biases"]
        yb = f"{bz['yaw_rate'][0]:+.2f} / {bo['yaw_rate'][0]:+.2f}" if bz else "n/a"
        sb = f"{bz['forward_speed'][0]:+.1f} / {bo['forward_speed'][0]:+.1f}" if bz else "n/a"
        for ref in refs:
            if ref in on:
                a, b = zero[ref], on[ref]
                lib = f"{a['libviso2']:.3f}" if "libviso2" in a else "n/a"
                lines.append(f"| {name} | {ref} | {a['VO']:.3f} | {b['VO']:.3f} | {b['VO'] / a['VO']:.2f} | {a['VO+NHC']:.3f} | "
                             f"{b['VO+NHC']:.3f} | {b['VO+NHC'] / a['VO+NHC']:.2f} | {lib} | {yb} | {sb} |")  # fmt: skip
                yb = sb = ""
    lines += ["", "![yaw-rate bias against the scale](right_scale.png)"]
    return "\n".join(lines) + "\n"


def figure(rows: dict, out) -> None:
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    fig, ax = plt.subplots(figsize=(7, 4.2))
    for name, row in rows.items():
        pts = [(float(s), r["biases"]["yaw_rate"]) for s, r in row["sweep"].items() if r["biases"]]
        if pts:
            s = np.array([p[0] for p in pts]) * 1e4
            ax.errorbar(s, [p[1][0] for p in pts], yerr=[p[1][1] for p in pts], marker="o", capsize=3, label=name)
    ax.axhline(0, color="k", lw=0.8)
    ax.set_xlabel("[motion] right_column_scale (1e-4)")
    ax.set_ylabel("VO yaw-rate bias (mrad/s)")
    ax.legend(fontsize=8)
    ax.grid(alpha=0.3)
    fig.tight_layout()
    from stereovo.io import write_atomic

    write_atomic(out / "right_scale.png", lambda tmp: fig.savefig(tmp, format="png", dpi=110))
    plt.close(fig)


def main(argv: list[str] | None = None) -> None:
    args = argument_parser(__doc__).parse_args(argv)
    from bench.fidelity import render_twin
    from stereovo.simulated import cache_root

    rows, paths, libs = {}, {}, {}
    for name, (path, lib_path) in extracts_with_libviso2(args.kitti_root).items():
        paths[name], libs[name] = path, read_pose_file(lib_path)[0]
        rows[name] = drive(path, name, libs[name], args.kitti_root, exact=False)
    for label, scenario in TWINS.items():
        for tag, over in (("kitti", {}), ("kitti, magnified", {"focal_error": MAGNIFICATION})):
            path = render_twin(scenario, "kitti", args.kitti_root, cache_root() / "fidelity", over)
            rows[f"{label}, {tag}"] = drive(path, label, None, args.kitti_root, exact=True)
    chosen = rows["raw 0005"]["gyro"]["scale"]
    held = {name: one_scale(paths[name], chosen, name, libs[name], args.kitti_root, exact=False) for name in paths if name != "raw 0005"}
    write_results(args.out, "right_scale", {"written_by": "python -m bench.right_scale", "chosen_on_raw_0005": chosen,
                                            "drives": rows, "held_out": held}, markdown(rows, chosen, held))  # fmt: skip
    figure(rows, args.out)


if __name__ == "__main__":
    main()
