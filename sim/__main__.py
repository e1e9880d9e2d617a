"""``python -m sim SCENARIO --out DIR [--frames N] [--size WxH] [--seed S] [--kitti-root DIR] [--realism kitti]``"""

from __future__ import annotations

import argparse
import sys
from pathlib import Path


def parse_size(text: str) -> tuple[int, int]:
    try:
        w, h = (int(x) for x in text.lower().split("x"))
    except ValueError as exc:
        raise argparse.ArgumentTypeError(f"size must look like 1384x1032, got {text!r}") from exc
    return w, h


def main(argv: list[str] | None = None) -> int:
    ap = argparse.ArgumentParser(prog="python -m sim", description="Simulate a scenario into a KITTI raw drive folder.")
    ap.add_argument("scenario", type=Path, help="scenario file (TOML), e.g. scenarios/turn_90.toml")
    ap.add_argument("--out", type=Path, required=True, help="output root; the drive goes to OUT/<date>/<date>_drive_NNNN_sync")
    ap.add_argument("--frames", type=int, default=None, help="number of frames (default: the whole route)")
    ap.add_argument("--size", type=parse_size, default=None, help="image size WxH (default 1384x1032)")
    ap.add_argument("--seed", type=int, default=None, help="world seed (default: the scenario's)")
    ap.add_argument("--kitti-root", type=Path, default=None, help="KITTI data for replay scenarios (default $STEREOVO_KITTI)")
    ap.add_argument("--realism", default=None, help="realism profile: clean or kitti (default: the scenario's [realism], else clean)")
    ap.add_argument("--quiet", action="store_true", help="no progress bar")
    args = ap.parse_args(argv)
    from sim.drive import SimulationError, simulate
    from sim.replay import ReplayError
    from sim.scenario import ScenarioError

    try:
        drive = simulate(args.scenario, args.out, frames=args.frames, size=args.size, seed=args.seed,
                         progress=not args.quiet, kitti_root=args.kitti_root, realism=args.realism)  # fmt: skip
    except (ScenarioError, ReplayError, SimulationError) as exc:
        print(f"error: {exc}", file=sys.stderr)
        return 2
    print(drive)
    return 0


if __name__ == "__main__":
    sys.exit(main())
