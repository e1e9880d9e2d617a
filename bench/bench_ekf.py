"""Benchmark of the VO+NHC filter: cost of one epoch, and the ablations that explain its gain.

    PYTHONPATH=. python bench/bench_ekf.py [--epochs 3000] [--seeds 12] [--no-write]

Prints the per-epoch cost of ``VONHCFilter.step`` (VO update + NHC, median and 95th percentile
over a few thousand epochs; target < 0.5 ms) and three ablations on synthetic straights:
heading-RMS gain of NHC with the full R_pnp against its block-diagonal (no v-omega correlation),
the epoch order of docs/PAPER-NOTES.md note 6, and a pure lateral-velocity bias that R_pnp does not explain
(the mechanism by which a camera-mount yaw hurts NHC). Writes section ``ekf`` of
results/performance.md.
"""

from __future__ import annotations

import argparse
import gc
import sys
import time
from dataclasses import replace

import numpy as np

from bench.perf_report import machine, peak_rss_mib, update_section
from stereovo.config import Config
from stereovo.filter import VONHCFilter, run_filter
from stereovo.synthetic import VONoise, heading_errors, horizontal_errors, make_drive, rms, straight, turn


def time_steps(n_epochs: int) -> tuple[np.ndarray, float]:
    """Per-epoch wall time (s) of VONHCFilter.step over a mixed drive, and the NHC fraction."""
    segs = []
    while sum(s.duration for s in segs) < n_epochs * 0.1 + 1:
        segs += [straight(200, 10), turn(np.pi / 2, 0.3, 6), straight(150, 12), turn(-np.pi / 2, 0.25, 6)]
    d = make_drive(segs, VONoise(seed=0))
    motions = d.motions[: n_epochs + 1]
    f = VONHCFilter(d.T_ecef_cam0[0], Config())
    for m in motions[:50]:  # warm-up (imports, caches)
        f.step(m)
    f = VONHCFilter(d.T_ecef_cam0[0], Config())
    times, nhc = np.empty(len(motions)), 0
    gc.disable()
    try:
        for i, m in enumerate(motions):
            t0 = time.perf_counter()
            ep = f.step(m)
            times[i] = time.perf_counter() - t0
            nhc += ep.nhc_applied
    finally:
        gc.enable()
    return times[1:], nhc / len(motions)


def ensemble_ratio(cfg: Config, noise: VONoise, seeds: int, length: float, speed: float, metric) -> tuple[float, float, float]:
    """(VO RMS, VO+NHC RMS, ratio) of ``metric`` over ``seeds`` drives (mean-square over drives)."""
    vo, nhc = [], []
    for s in range(seeds):
        d = make_drive([straight(length, speed)], replace(noise, seed=1000 + s))
        run = run_filter(d.T_ecef_cam0[0], d.motions, cfg)
        vo.append(rms(metric(run.T_ecef_cam0_vo, d.reference)) ** 2)
        nhc.append(rms(metric(run.T_ecef_cam0_vo_nhc, d.reference)) ** 2)
    a, b = float(np.sqrt(np.mean(vo))), float(np.sqrt(np.mean(nhc)))
    return a, b, b / a


def main(argv: list[str] | None = None) -> int:
    ap = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter)
    ap.add_argument("--epochs", type=int, default=3000)
    ap.add_argument("--seeds", type=int, default=12)
    ap.add_argument("--no-write", action="store_true", help="print only; leave results/performance.md alone")
    args = ap.parse_args(argv)

    times, nhc_frac = time_steps(args.epochs)
    med, p95 = 1e3 * np.median(times), 1e3 * np.quantile(times, 0.95)
    print(f"VONHCFilter.step over {len(times)} epochs (VO update every epoch, NHC on {100 * nhc_frac:.0f} %):")
    print(f"  median {med:.3f} ms, 95th percentile {p95:.3f} ms per epoch (target < 0.5 ms)")

    full, blockdiag = Config(), Config()
    blockdiag.filter.use_pnp_correlation = False
    natural = VONoise(sigma_px=1.0)
    h_full = ensemble_ratio(full, natural, args.seeds, 400.0, 12.0, heading_errors)
    h_bd = ensemble_ratio(blockdiag, natural, args.seeds, 400.0, 12.0, heading_errors)
    print(f"Ablation, heading RMS on {args.seeds} straights of 400 m (the scene's own R_pnp correlation):")
    print(f"  VO {1e3 * h_full[0]:.3f} mrad; VO+NHC full R_pnp {1e3 * h_full[1]:.3f} mrad (ratio {h_full[2]:.2f}); "
          f"block-diagonal {1e3 * h_bd[1]:.3f} mrad (ratio {h_bd[2]:.2f})")  # fmt: skip

    literal = Config()
    literal.filter.order = "mechanise_first"
    rows = []
    for rho in (0.9, -0.9, 0.0):
        noise = VONoise(sigma_px=1.0, rho=rho)
        uf = ensemble_ratio(full, noise, args.seeds, 450.0, 15.0, horizontal_errors)[2]
        mf = ensemble_ratio(literal, noise, args.seeds, 450.0, 15.0, horizontal_errors)[2]
        rows.append((rho, uf, mf))
    print("Epoch order (note 6), horizontal RMS VO+NHC / VO on straights of 450 m:")
    for rho, uf, mf in rows:
        print(f"  rho {rho:+.1f}: update first {uf:.2f}, mechanise first (literal eq. 14) {mf:.2f}")

    bias_ok = ensemble_ratio(full, VONoise(sigma_px=1.0, lateral_bias=0.05, bias_mode="correlated"), args.seeds, 450.0, 15.0, horizontal_errors)[2]
    bias_bad = ensemble_ratio(full, VONoise(sigma_px=1.0, lateral_bias=0.05, bias_mode="lateral"), args.seeds, 450.0, 15.0, horizontal_errors)[2]
    print("Lateral-velocity bias 0.05 m/s, horizontal RMS VO+NHC / VO (scene's own R_pnp):")
    print(f"  along R_pnp's error structure {bias_ok:.2f}; on v_x alone (model mismatch, like a mount yaw) {bias_bad:.2f}")

    md = "\n".join([
        "## EKF (bench/bench_ekf.py)",
        "",
        f"Machine: {machine()}; peak RSS {peak_rss_mib():.0f} MiB.",
        "",
        f"- `VONHCFilter.step` (VO update every epoch, NHC on {100 * nhc_frac:.0f} % of them), {len(times)} epochs: "
        f"median **{med:.3f} ms**, 95th percentile **{p95:.3f} ms** per epoch (target < 0.5 ms).",
        f"- Ablation, heading RMS on {args.seeds} straights of 400 m, VO+NHC / VO: full R_pnp {h_full[2]:.2f}, "
        f"block-diagonal R_pnp {h_bd[2]:.2f} (VO {1e3 * h_full[0]:.3f} mrad).",
        "- Epoch order (PAPER-NOTES note 6), horizontal RMS VO+NHC / VO, straights of 450 m: "
        + "; ".join(f"rho {r:+.1f}: update-first {u:.2f}, mechanise-first {m:.2f}" for r, u, m in rows) + ".",
        f"- Lateral bias 0.05 m/s, horizontal RMS VO+NHC / VO: along R_pnp's error structure {bias_ok:.2f}, "
        f"on v_x alone (model mismatch) {bias_bad:.2f}.",
    ])  # fmt: skip
    if not args.no_write:
        print(f"wrote {update_section('ekf', md)}")
    return 0


if __name__ == "__main__":
    sys.exit(main())
