"""The sign of the OXTS ``vl`` field in KITTI's records: measured, not taken from dataformat.txt.

KITTI's dataformat.txt calls ``vl`` the leftward velocity. Three checks on every OXTS record under the
KITTI folder (the raw extracts' and the whole drives' under reference/oxts), none of which trusts vl:

1. the leftward velocity that the same packet's ENU velocity (ve, vn) and heading give
   (``stereovo.reference.leftward_velocity_from_heading``) against vl as written: correlation and
   regression slope, and the RMS of their sum and of their difference (whichever is small says the sign);
2. the frame's axes: ``al`` (leftward acceleration) against the centripetal vf * wu, slope 1 when the
   frame's y axis is left as documented;
3. on the raw extracts with images: our VO's lateral velocity of camera 0, which owes OXTS nothing,
   against the record's rates carried into camera 0 (``bench.vo_real.oxts_rates``) with vl read with
   either sign (RMS and mean of the difference).

With vl so read, each record also says where the OXTS unit sits from the car's point of zero lateral
velocity (the rear axle, less the tyres' slip): the leftward velocity regressed on the yaw rate wu
over the epochs above 2 m/s with a lateral acceleration below 1 m/s^2 (v_left = x * wu + c, x the
unit's distance ahead of that point).

Writes results/kitti/oxts_lateral.md and .json. ``stereovo.reference.OXTS_VL_SIGN`` is set from it.

    python -m bench.oxts_lateral [--kitti-root ../shared/kitti] [--out results/kitti]
"""

from __future__ import annotations

from pathlib import Path

import numpy as np

from bench.extracts import argument_parser, write_results
from stereovo.config import Config
from stereovo.datasets import open_dataset
from stereovo.diagnostics import motion_rates
from stereovo.pipeline import run_vo
from stereovo.reference import (OXTS_FIELDS, OXTS_VL_SIGN, leftward_velocity_from_heading, read_oxts_folder,
                                velocity_heading_offset)  # fmt: skip

RAW = ("raw/2011_09_26/2011_09_26_drive_0039_sync", "raw/2011_09_26/2011_09_26_drive_0005_sync")


def record_row(packets: np.ndarray) -> dict:
    """Checks 1 and 2 on one record's packets."""
    f = {k: packets[:, OXTS_FIELDS.index(k)] for k in ("vl", "vf", "wu", "al")}
    from_heading = leftward_velocity_from_heading(packets)
    centripetal = f["vf"] * f["wu"]
    fit = velocity_heading_offset(packets)
    return {"packets": len(packets), "corr_vl_heading": float(np.corrcoef(f["vl"], from_heading)[0, 1]),
            "slope_vl_on_heading": float(np.polyfit(from_heading, f["vl"], 1)[0]),
            "rms_vl_plus_heading": float(np.sqrt(np.mean((f["vl"] + from_heading) ** 2))),
            "rms_vl_minus_heading": float(np.sqrt(np.mean((f["vl"] - from_heading) ** 2))),
            "slope_al_on_centripetal": float(np.polyfit(centripetal, f["al"], 1)[0]),
            "corr_al_centripetal": float(np.corrcoef(f["al"], centripetal)[0, 1]),
            "unit_ahead_of_zero_lateral_point_m": None if fit is None else fit[1],
            "velocity_from_heading_deg": None if fit is None else float(np.degrees(fit[0]))}  # fmt: skip


def vo_row(path: Path) -> dict:
    """Check 3: VO's camera-0 lateral velocity against the OXTS rates with vl read either way."""
    from bench.vo_real import oxts_rates

    ds = open_dataset(path)
    motions, _ = run_vo(ds, Config(), progress=False)
    ours = motion_rates(motions)[0]
    out = {}
    for label, sign in (("as dataformat.txt says (leftward)", 1.0), ("negated (rightward)", -1.0)):
        # oxts_rates reads vl through OXTS_VL_SIGN: undo it, then apply the sign tried
        d = ds.limit(0)
        d.oxts = ds.oxts.copy()
        d.oxts[:, OXTS_FIELDS.index("vl")] *= sign * OXTS_VL_SIGN
        diff = ours[1:, 0] - oxts_rates(d)[1:, 0]
        out[label] = {"mean_mps": float(np.mean(diff)), "rms_mps": float(np.sqrt(np.mean(diff**2)))}
    return out


def markdown(records: dict[str, dict], vo: dict[str, dict]) -> str:
    lines = ["# The sign of KITTI's OXTS `vl`", "",
             "Written by `python -m bench.oxts_lateral` (module docstring: the three checks). `from heading`: the "
             "leftward velocity the packet's own (ve, vn) and yaw give. A sign flip shows as a negative correlation "
             "and an RMS of the sum far below that of the difference.", "",
             "| record | packets | corr(vl, from heading) | slope | RMS vl + from heading (m/s) | RMS vl - from heading (m/s) | al on vf wu: slope, corr | unit ahead of the zero-lateral point (m) | velocity from heading (deg) |",
             "| --- | ---: | ---: | ---: | ---: | ---: | ---: | ---: | ---: |"]  # fmt: skip
    for name, r in records.items():
        lines.append(f"| {name} | {r['packets']} | {r['corr_vl_heading']:+.3f} | {r['slope_vl_on_heading']:+.2f} | "
                     f"{r['rms_vl_plus_heading']:.3f} | {r['rms_vl_minus_heading']:.3f} | "
                     f"{r['slope_al_on_centripetal']:+.2f}, {r['corr_al_centripetal']:+.3f} | "
                     + (f"{r['unit_ahead_of_zero_lateral_point_m']:+.2f} | {r['velocity_from_heading_deg']:+.3f} |"
                        if r["velocity_from_heading_deg"] is not None else "n/a | n/a |"))  # fmt: skip
    if vo:
        lines += ["", "Our VO's lateral velocity of camera 0 (x right) minus the OXTS rates' (bench.vo_real.oxts_rates, "
                  "calibration and lever arm included), vl read either way (mm/s):", "",
                  "| extract | vl read as | mean | RMS |", "| --- | --- | ---: | ---: |"]  # fmt: skip
        for name, rows in vo.items():
            for label, r in rows.items():
                lines.append(f"| {name} | {label} | {1e3 * r['mean_mps']:+.1f} | {1e3 * r['rms_mps']:.1f} |")
    neg = [n for n, r in records.items() if r["corr_vl_heading"] < 0]
    lines += ["", f"vl runs against the heading's leftward velocity on {len(neg)} of {len(records)} records"
              + (f"; the leftward acceleration al agrees with the centripetal one on all (slopes "
                 f"{min(r['slope_al_on_centripetal'] for r in records.values()):.2f}-"
                 f"{max(r['slope_al_on_centripetal'] for r in records.values()):.2f})." if records else "."),
              f"`stereovo.reference.OXTS_VL_SIGN` = {OXTS_VL_SIGN:+.0f}: KITTI's records carry vl positive to the right.",
              "", "Last two columns (vl so read; module docstring): the OXTS unit sits "
              f"{-np.nanmedian([r['unit_ahead_of_zero_lateral_point_m'] for r in records.values() if r['unit_ahead_of_zero_lateral_point_m'] is not None]):.2f} m "
              "behind the car's zero-lateral-velocity point (median over the records; with vl read as documented it "
              "would seem as far ahead); a record whose velocity points away from its heading carries that heading "
              "error into every reference built on it (`reference_error.md`).", ""]  # fmt: skip
    return "\n".join(lines)


def main(argv: list[str] | None = None) -> None:
    args = argument_parser(__doc__).parse_args(argv)
    folders = {Path(rel).name.removesuffix("_sync"): args.kitti_root / rel / "oxts" for rel in RAW}
    ref = args.kitti_root / "reference" / "oxts"
    if ref.is_dir():
        folders |= {d.name + " (whole drive)": d for d in sorted(ref.iterdir()) if (d / "data").is_dir()}
    folders = {k: v for k, v in folders.items() if (v / "data").is_dir()}
    if not folders:
        raise SystemExit(f"no OXTS record under {args.kitti_root} (raw/*/*_sync/oxts or reference/oxts/*)")
    records = {name: record_row(read_oxts_folder(d)) for name, d in folders.items()}
    vo = {Path(rel).name.removesuffix("_sync"): vo_row(args.kitti_root / rel) for rel in RAW if (args.kitti_root / rel).is_dir()}
    write_results(args.out, "oxts_lateral", {"written_by": "python -m bench.oxts_lateral", "OXTS_VL_SIGN": OXTS_VL_SIGN,
                                             "records": records, "vo_lateral_minus_oxts": vo}, markdown(records, vo))  # fmt: skip


if __name__ == "__main__":
    main()
