"""GNSS outages: how far off VO, VO+NHC, VO+GNSS and VO+NHC+GNSS are when GNSS returns (issue 17).

    python -m bench.gnss_outages [--sim-drives DRIVES ...] [--motions RUNS] [--kitti-root ROOT] [--out results/gnss]

Writes OUT/outages.md, OUT/outages.json and a figure per drive (OUT/<case>.png: horizontal error
against the time since each outage began, all outages of the drive overlaid). Each simulated case
is scored on the render it is given, with whatever image profile and size that render was made
with (its sim_meta.json: ``python -m sim ... --realism kitti --size 1242x375`` for KITTI-like
frames); the report names them. The cases:

- ``gnss_tunnel`` (scenarios/gnss_tunnel.toml, rendered into DRIVES/gnss_tunnel with ``python -m sim``;
  its gnss/ stream is the simulator's DGPS): 30 s and 60 s outages on a 1.4 km straight, 120 s through
  two turns and a roundabout, 30 s through a turn. The front end runs once; its motions are kept in
  RUNS/gnss_tunnel/motions.npz and reused.
- ``gnss_urban_canyon`` (scenarios/gnss_urban_canyon.toml): residential_1's route, so the cached
  residential_1 render serves (checked: every scenario field but name, description and [gnss]
  agrees); a linked copy of it gets the canyon's standard-receiver stream (sim.gnss.gnss_copy), and
  the motions are residential_1's from RUNS/residential_1/motions.npz (``stereovo bench --sim``).
- ``residential_2`` and ``residential_3`` (cached renders and motions as above) with a DGPS stream and
  60 s outages every 120 s, which all run through turns or roundabouts.
- ``raw 0039`` (KITTI, the shared extract): DGPS made from its OXTS record ([gnss] from_reference),
  one 10 s outage; outside it the estimators with GNSS are fed the reference plus noise, so only the
  outage scores them. Its motions: RUNS_KITTI/2011_09_26_drive_0039/motions.npz where present.

Motions are kept per front end: ``motions.npz`` for the default [tracking] and [motion], ``motions-<hash>.npz``
for a configuration that changes them (:func:`motions_name`).

Targets (the issue's): after 60 s and about 500 m without GNSS, VO+NHC(+GNSS) at most 0.5 % of the
distance driven in the outage, and at least 30 % below VO+GNSS, on mostly straight outages.
"""

from __future__ import annotations

import argparse
import hashlib
import json
import os
import sys
from copy import deepcopy
from dataclasses import asdict
from pathlib import Path


REPO = Path(__file__).resolve().parents[1]
sys.path.insert(0, str(REPO))

from sim.gnss import GNSSSpec, gnss_copy  # noqa: E402
from sim.scenario import load_scenario  # noqa: E402
from stereovo.bench import portable_path, write_text_atomic  # noqa: E402
from stereovo.config import Config  # noqa: E402
from stereovo.datasets import open_dataset  # noqa: E402
from stereovo.outages import outage_metrics, outage_table, plot_outage_errors  # noqa: E402
from stereovo.io import load_motions, save_motions  # noqa: E402
from stereovo.pipeline import run  # noqa: E402

#: targets of the issue: VO+NHC's error at the end of a 60 s outage as a share of the distance, and
#: its cut against VO+GNSS, on mostly straight outages (stereovo.outages.STRAIGHT_MAX_TURN_DEG)
TARGET_PCT, TARGET_CUT, LONG_OUTAGE_S = 0.5, 0.30, 55.0
DGPS_EVERY_120S = GNSSSpec(receiver="dgps", rate_hz=1.0, outages=tuple((t, t + 60.0) for t in (60.0, 180.0, 300.0, 420.0)))


def _drive_in(root: Path) -> Path:
    hits = sorted(root.glob("*/*_sync"))
    if len(hits) != 1:
        raise SystemExit(f"{root}: expected one drive <date>/<date>_drive_NNNN_sync, found {len(hits)}")
    return hits[0]


def same_route(a: Path, b: Path) -> None:
    """Refuse to stand in one scenario's render for another unless they differ only in name,
    description and [gnss] (the world, car and route are then the same, frame for frame)."""
    da, db = asdict(load_scenario(a)), asdict(load_scenario(b))
    diff = {k for k in da if da[k] != db[k]} - {"name", "description", "gnss", "source"}
    if diff:
        raise SystemExit(f"{a} and {b} differ in {sorted(diff)}: the cached render of one is not the other's")


def motions_name(config: Config) -> str:
    """The kept motions' file name for this configuration's front end: ``motions.npz`` for the default
    [tracking] and [motion], ``motions-<hash>.npz`` otherwise, so that a configuration which changes
    the front end (e.g. configs/gnss_tracking.toml) never reuses another front end's motions."""
    front = {k: asdict(getattr(config, k)) for k in ("tracking", "motion")}
    if front == {k: asdict(getattr(Config(), k)) for k in ("tracking", "motion")}:
        return "motions.npz"
    return f"motions-{hashlib.sha256(json.dumps(front, sort_keys=True, default=str).encode()).hexdigest()[:10]}.npz"


def run_case(name: str, drive: Path, motions_file: Path, config: Config, out: Path, allow_vo: bool, suffix: str = "") -> dict:
    ds = open_dataset(drive)
    motions = load_motions(motions_file) if motions_file.is_file() else None
    if motions is None and not allow_vo:
        raise SystemExit(f"{name}: no motions at {motions_file}; pass --allow-vo to run the front end")
    res = run(ds, config, progress=False, name=name, motions=motions)
    if motions is None:
        motions_file.parent.mkdir(parents=True, exist_ok=True)
        save_motions(motions_file, res.motions)
    estimates = {"vo": res.T_enu_vo, "vo_nhc": res.T_enu_vo_nhc, **res.extra["gnss"].T_enu}
    fixes = res.extra["gnss_fixes"]
    rows = outage_metrics(res.timestamps, ds.reference.T_enu_cam0, estimates, fixes.outages)
    plot_outage_errors(out / f"{name.replace(' ', '_')}{suffix}.png", res.timestamps, ds.reference.T_enu_cam0, estimates, fixes.outages,
                       f"{name}: horizontal error through the GNSS outages")  # fmt: skip
    return {"case": name, "images": image_profile(drive), "receiver": fixes.receiver, "fixes": len(fixes), "source": "from_reference" if config.gnss.from_reference else "gnss/",
            "rejected_by_gate": {k: v.rejected for k, v in res.extra["gnss"].logs.items()}, "outages": rows}  # fmt: skip


def image_profile(drive: Path) -> str:
    """What the drive's images are: the simulator's realism profile and size, or real frames."""
    meta = drive / "sim_meta.json"
    if not meta.is_file():
        return "real"
    m = json.loads(meta.read_text())
    return f"{(m.get('realism') or {}).get('profile', 'clean')} profile, {m['size'][0]}x{m['size'][1]}"


def verdicts(cases: list[dict]) -> list[str]:
    lines = []
    for c in cases:
        for o in c["outages"]:
            if o["duration_s"] < LONG_OUTAGE_S:
                continue
            e = o["estimators"]
            pct = e["vo_nhc_gnss"]["error_end_pct_of_distance"]
            cut = 1.0 - e["vo_nhc_gnss"]["error_end_m"] / e["vo_gnss"]["error_end_m"]
            kind = "mostly straight" if o["mostly_straight"] else f"through turns ({o['turning_deg']:.0f} deg)"
            ok_pct, ok_cut = pct <= TARGET_PCT, cut >= TARGET_CUT
            lines.append(f"- {c['case']} ({c['images']}) {o['window_s'][0]:.1f}-{o['window_s'][1]:.1f} s ({o['duration_s']:.0f} s, {o['distance_m']:.0f} m, {kind}): "
                         f"VO+NHC+GNSS {e['vo_nhc_gnss']['error_end_m']:.2f} m = {pct:.2f} % of the distance "
                         f"({'met' if ok_pct else 'NOT met'}, target <= {TARGET_PCT} %); {100 * cut:.0f} % below VO+GNSS "
                         f"({'met' if ok_cut else 'NOT met'}, target >= {100 * TARGET_CUT:.0f} %"
                         f"{'' if o['mostly_straight'] else '; the target is for mostly straight outages'})")  # fmt: skip
    return lines


def main(argv: list[str] | None = None) -> int:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--sim-drives", type=Path, nargs="+", default=[REPO / "drives"],
                    help="folders holding the residential_N/ and gnss_tunnel/ renders (the first that has one serves)")
    ap.add_argument("--motions", type=Path, default=REPO / "runs" / "bench-sim", help="RUNS/<drive>/motions.npz of the cached drives")
    ap.add_argument("--kitti-motions", type=Path, default=REPO / "runs" / "bench-kitti")
    ap.add_argument("--kitti-root", type=Path, default=Path(os.environ.get("STEREOVO_KITTI", REPO.parent / "shared" / "kitti")))
    ap.add_argument("--work", type=Path, default=REPO / "runs" / "bench-gnss", help="linked drive copies and the tunnel's motions")
    ap.add_argument("--out", type=Path, default=REPO / "results" / "gnss")
    ap.add_argument("--allow-vo", action="store_true", help="run the front end where no motions are kept (minutes a drive), keeping them there")
    ap.add_argument("--only", nargs="*", default=None, help="case names to run (default: all found)")
    ap.add_argument("--config", type=Path, default=None, help="a TOML configuration for the simulated cases (e.g. "
                    "configs/sim_rear_axle.toml), raw 0039's too with its [gnss] made from its OXTS record; [gnss] "
                    "enabled is set. A configuration that changes [tracking] or [motion] keeps its own motions")
    ap.add_argument("--stem", default="outages", help="OUT/STEM.md and OUT/STEM.json (default outages)")
    args = ap.parse_args(argv)
    args.out.mkdir(parents=True, exist_ok=True)
    cfg = Config.from_toml(args.config) if args.config else Config()
    cfg.gnss.enabled = True
    cases, skipped = [], []
    sfx = "" if args.stem == "outages" else f"_{args.stem}"
    config_name = portable_path(args.config) if args.config else "defaults"

    def want(name: str) -> bool:
        return args.only is None or name in args.only

    def render(name: str) -> Path:
        return next((d / name for d in args.sim_drives if (d / name).is_dir()), args.sim_drives[0] / name)

    tunnel = render("gnss_tunnel")
    if want("gnss_tunnel"):
        if tunnel.is_dir():
            cases.append(run_case("gnss_tunnel", _drive_in(tunnel), args.work / "gnss_tunnel" / motions_name(cfg), cfg, args.out, args.allow_vo, sfx))
        else:
            skipped.append(f"gnss_tunnel: not rendered ({tunnel}; python -m sim scenarios/gnss_tunnel.toml --out {tunnel})")
    canyon = load_scenario(REPO / "scenarios" / "gnss_urban_canyon.toml")
    sim_cases = [("gnss_urban_canyon", "residential_1", canyon.gnss, canyon.seed)]
    sim_cases += [(f"residential_{n}", f"residential_{n}", DGPS_EVERY_120S, 30 + n) for n in (2, 3)]
    for name, base, spec, seed in sim_cases:
        if not want(name):
            continue
        src = render(base)
        if not src.is_dir():
            skipped.append(f"{name}: no cached render {src}")
            continue
        if name == "gnss_urban_canyon":
            same_route(REPO / "scenarios" / "gnss_urban_canyon.toml", REPO / "scenarios" / "residential_1.toml")
        copy = gnss_copy(_drive_in(src), args.work / name, spec, seed)
        cases.append(run_case(name, copy, args.motions / base / motions_name(cfg), cfg, args.out, args.allow_vo, sfx))
    raw = args.kitti_root / "raw" / "2011_09_26" / "2011_09_26_drive_0039_sync"
    if want("raw 0039"):
        if raw.is_dir():
            kc = deepcopy(cfg)  # the simulated cases' configuration, GNSS from its OXTS record
            kc.gnss = Config.from_dict({"gnss": {"enabled": True, "from_reference": "dgps", "outages": [[6.0, 16.0]]}}).gnss
            cases.append(run_case("raw 0039", raw, args.kitti_motions / raw.name.removesuffix("_sync") / motions_name(kc), kc, args.out, args.allow_vo, sfx))
        else:
            skipped.append(f"raw 0039: no KITTI extract at {raw}")

    text = ["# GNSS outages (issue 17)", "",
            "`python -m bench.gnss_outages` (bench/gnss_outages.py). Images: "
            + "; ".join(f"{c['case']} **{c['images']}**" for c in cases) + ". Estimators: `vo` VO alone (accumulated motions, no GNSS), `vo_nhc` VO+NHC without GNSS, "
            "`vo_gnss` the filter with NHC disabled and GNSS, `vo_nhc_gnss` the filter with NHC and GNSS. Errors are "
            "horizontal, against the reference, at the last epoch before the first fix back (end) and the largest in "
            "the outage (max). raw 0039's GNSS is its own OXTS record plus DGPS noise: only its outage scores the "
            "estimators with GNSS.", "", f"Configuration: {config_name} (raw 0039: the same, its [gnss] made from its OXTS record).", "",
            "## Targets (outages of 60 s)", ""]  # fmt: skip
    text += verdicts(cases) or ["- no outage of 60 s in the cases run"]
    text += [""]
    for c in cases:
        text += [outage_table(c["outages"], f"{c['case']} ({c['images']}): {c['receiver']} at 1 Hz ({c['source']}), {c['fixes']} fixes, "
                                            f"rejected by the gate {c['rejected_by_gate']}")]  # fmt: skip
    if skipped:
        text += ["## Not run", ""] + [f"- {s}" for s in skipped] + [""]
    write_text_atomic(args.out / f"{args.stem}.json", json.dumps({"config": config_name, "cases": cases,
                                                                   "skipped": skipped}, indent=2))  # fmt: skip
    write_text_atomic(args.out / f"{args.stem}.md", "\n".join(text))
    print("\n".join(text))
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
