"""What the real-data benchmarks share: the KITTI extracts by name, the cached clean scenario drives
beside them, their command-line options and how their tables are written (whole, never half).

Used by ``bench.vo_bias``, ``bench.nhc_real``, ``bench.sweep_vo_real``, ``bench.two_view`` and
``bench.peak_locking``.
"""

from __future__ import annotations

import argparse
import json
import os
from pathlib import Path

from stereovo.io import write_text_atomic

REPO = Path(__file__).resolve().parents[1]
#: the shared extracts, by the name the tables use -> path under the KITTI root
EXTRACTS = {
    "raw 0039": "raw/2011_09_26/2011_09_26_drive_0039_sync",
    "raw 0005": "raw/2011_09_26/2011_09_26_drive_0005_sync",
    "odometry 00": "odometry/sequences/00",
}
#: libviso2's poses of each extract, under the KITTI root's anchors/libviso2
ANCHORS = {"raw 0039": "2011_09_26_drive_0039.txt", "raw 0005": "2011_09_26_drive_0005.txt", "odometry 00": "odometry_00.txt"}
#: the rendered twins of raw 0039 with exact truth, clean and with the kitti profile: label -> (scenario, profile)
TWINS = {"twin of raw 0039, clean": ("twin_2011_09_26_drive_0039", "clean", {}),
         "twin of raw 0039, kitti": ("twin_2011_09_26_drive_0039", "kitti", {}),
         # each pixel integrated over its area (sim/sensor.py, supersample): no lock onto the pixel grid
         "twin of raw 0039, kitti, pixels integrated (2x2)": ("twin_2011_09_26_drive_0039", "kitti", {"supersample": 2})}  # fmt: skip
#: the clean scenario drives measured beside them, where the scenario suite has rendered them
SCENARIOS = ("straight_200m", "hill", "roundabout", "s_curve", "stop_and_go", "turn_90", "u_turn")


def scenario_drives() -> dict[str, Path]:
    """The clean scenario drives the suite rendered and cached, by name ("sim <scenario>"): each the
    one this simulator and MuJoCo would make (``stereovo.simulated.drive_key``), never a drive an
    older version left in the cache beside it."""
    from stereovo.simulated import cache_root, complete_drive, drive_key

    found = {}
    for name in SCENARIOS:
        drive = complete_drive(cache_root() / "drives" / f"{name}-{drive_key(REPO / 'scenarios' / f'{name}.toml')}")
        if drive is not None:
            found[f"sim {name}"] = drive
    return found


def argument_parser(doc: str) -> argparse.ArgumentParser:
    """--kitti-root (``$STEREOVO_KITTI`` or ../shared/kitti) and --out (results/kitti)."""
    ap = argparse.ArgumentParser(description=doc.splitlines()[0])
    ap.add_argument("--kitti-root", type=Path, default=Path(os.environ.get("STEREOVO_KITTI", REPO.parent / "shared" / "kitti")))
    ap.add_argument("--out", type=Path, default=REPO / "results" / "kitti")
    return ap


def extract_paths(root: Path) -> dict[str, Path]:
    """The extracts found under a KITTI root, by name."""
    return {name: root / rel for name, rel in EXTRACTS.items() if (root / rel).is_dir()}


def extracts_with_libviso2(root: Path) -> dict[str, tuple[Path, Path]]:
    """The extracts under a KITTI root with libviso2's poses of each, by name; exits naming what is
    missing unless every extract found has its poses."""
    paths = extract_paths(root)
    anchors = root / "anchors" / "libviso2"
    missing = [str(anchors / ANCHORS[n]) for n in paths if not (anchors / ANCHORS[n]).is_file()]
    if not paths or missing:
        raise SystemExit(f"needs the extracts and libviso2's poses under {root} (missing: {', '.join(missing) or 'all extracts'})")
    return {name: (path, anchors / ANCHORS[name]) for name, path in paths.items()}


def twin_drives(root: Path) -> dict[str, Path]:
    """The :data:`TWINS`, by label, from bench.fidelity's cache (rendered there on first use)."""
    from bench.fidelity import render_twin
    from stereovo.simulated import cache_root

    return {label: render_twin(scenario, profile, root, cache_root() / "fidelity", overrides)
            for label, (scenario, profile, overrides) in TWINS.items()}  # fmt: skip


def sound_reference(ds) -> int:
    """Switch a dataset to the sounder of its references and return the first frame to score from:
    a raw drive's OXTS rates dead-reckoned (its positions wander by up to metres over an extract),
    an odometry sequence's poses from the first measured frame after an extrapolated start
    (``results/kitti/reference_error.md``); a simulated drive keeps its exact truth."""
    from stereovo.reference import first_measured_frame

    if ds.oxts is not None and ds.oxts_rate_delay > 0:
        ds.use_reference("rates")
    return first_measured_frame(ds.reference.T_enu_cam0, ds.reference_timestamps)


#: the raw drive each odometry extract starts (KITTI odometry devkit's mapping), its OXTS under reference/oxts
ODOMETRY_RAW = {"odometry 00": "2011_10_03_drive_0027"}


def turn_onto_velocity(name: str, ds, kitti_root: Path, first: int = 0) -> bool:
    """Turn ``ds``'s reference onto its OXTS record's own velocity, in place; False where the record
    cannot say (none, or too few gentle packets). The angle is the record's velocity from its heading
    (``stereovo.reference.velocity_heading_offset``; a car does not crab, so it is the record's heading
    error, which the reference's heading carries). A raw drive: its own ``"rates-on-velocity"``
    reference (:meth:`StereoDataset.use_reference`). An odometry extract (``ds`` from frame ``first``
    of its sequence): its ground truth turned by its raw drive's record under ``reference/oxts``
    (:data:`ODOMETRY_RAW`) over the same frames."""
    from stereovo.errors import DatasetError
    from stereovo.reference import read_oxts_folder, velocity_heading_offset

    if ds.oxts is not None:
        try:
            ds.use_reference("rates-on-velocity")
        except DatasetError:
            return False
        return True
    folder = kitti_root / "reference" / "oxts" / ODOMETRY_RAW.get(name, "")
    if name not in ODOMETRY_RAW or not folder.is_dir():
        return False
    fit = velocity_heading_offset(read_oxts_folder(folder)[first : first + len(ds)])
    if fit is None:
        return False
    ds.reference = ds.reference.turned(fit[0], source=f"{ds.reference.source}, heading turned onto the velocity")
    return True


def write_results(out: Path, stem: str, payload, text: str) -> None:
    """OUT/STEM.json and OUT/STEM.md, each written whole; the table printed."""
    write_text_atomic(out / f"{stem}.json", json.dumps(payload, indent=2))
    write_text_atomic(out / f"{stem}.md", text)
    print(text)
