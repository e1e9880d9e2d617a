"""GNSS outages scored: how far off each estimator is when GNSS comes back (issue 17).

For each outage window (seconds from the first frame, where the filter had no fix): its duration,
the distance the reference drove in it, how much the reference turned in it, and for each
estimator the horizontal error at its end (the last epoch before the first fix back) and its
maximum over the window; also the error at the window's start (what the estimator carried in).
:func:`outage_table` renders them as Markdown, :func:`plot_outage_errors` draws the error against
the time since each outage began, all outages of a drive overlaid.

On a real drive whose GNSS was made from its own OXTS record (``[gnss] from_reference``), only
these windows score the estimators with GNSS: outside them the filter was fed the reference plus
noise.
"""

from __future__ import annotations

from pathlib import Path
from typing import Any

import numpy as np

#: An outage counts as "mostly straight" when the reference turns less than this over it (degrees).
STRAIGHT_MAX_TURN_DEG = 30.0


def _heading(T_enu: np.ndarray) -> np.ndarray:
    f = T_enu[:, :3, 2]  # camera z (forward) projected on the horizontal
    return np.unwrap(np.arctan2(f[:, 1], f[:, 0]))


def outage_frames(t: np.ndarray, window: tuple[float, float]) -> tuple[int, int] | None:
    """(first, last) frame of an outage: the last epoch at or before its start (the last fix) and
    the last epoch before its end (before the first fix back); None if it misses the drive."""
    a, b = window
    t = np.asarray(t, dtype=float)
    k0 = int(np.searchsorted(t, a, side="right")) - 1
    k1 = int(np.searchsorted(t, b, side="left")) - 1
    k0, k1 = max(k0, 0), min(k1, len(t) - 1)
    return (k0, k1) if k1 > k0 else None


def outage_metrics(t: np.ndarray, T_enu_ref: np.ndarray, estimates: dict[str, np.ndarray], windows) -> list[dict[str, Any]]:
    """One dict per outage (metrics.json ``meta.outages``): window, duration_s, distance_m,
    turning_deg, mostly_straight, and per estimator error_start_m, error_end_m, error_max_m,
    error_end_pct_of_distance."""
    t = np.asarray(t, dtype=float)
    h = {name: np.hypot(*(np.asarray(T)[:, :2, 3] - T_enu_ref[:, :2, 3]).T) for name, T in estimates.items()}
    psi = _heading(T_enu_ref)
    out = []
    for a, b in windows:
        fr = outage_frames(t, (a, b))
        if fr is None:
            continue
        k0, k1 = fr
        xy = T_enu_ref[k0 : k1 + 1, :2, 3]
        dist = float(np.hypot(*np.diff(xy, axis=0).T).sum())
        turn = float(np.degrees(np.abs(np.diff(psi[k0 : k1 + 1])).sum()))
        row: dict[str, Any] = {"window_s": [float(a), float(b)], "frames": [k0, k1], "duration_s": float(t[k1] - t[k0]),
                               "distance_m": dist, "turning_deg": turn, "mostly_straight": turn < STRAIGHT_MAX_TURN_DEG,
                               "estimators": {}}  # fmt: skip
        for name, e in h.items():
            row["estimators"][name] = {
                "error_start_m": float(e[k0]), "error_end_m": float(e[k1]), "error_max_m": float(e[k0 : k1 + 1].max()),
                "error_end_pct_of_distance": 100.0 * float(e[k1]) / dist if dist > 0 else None,
            }  # fmt: skip
        out.append(row)
    return out


def outage_table(outages: list[dict[str, Any]], title: str = "") -> str:
    """Markdown: one row per outage and estimator."""
    lines = [f"### {title}", ""] if title else []
    lines += ["| outage (s) | duration (s) | distance (m) | turning (deg) | estimator | error at start (m) | error at end (m) | "
              "end / distance (%) | max error (m) |", "|---|---|---|---|---|---|---|---|---|"]  # fmt: skip
    for o in outages:
        a, b = o["window_s"]
        for name, e in o["estimators"].items():
            pct = "n/a" if e["error_end_pct_of_distance"] is None else f"{e['error_end_pct_of_distance']:.2f}"
            lines.append(f"| {a:.1f}-{b:.1f} | {o['duration_s']:.1f} | {o['distance_m']:.0f} | {o['turning_deg']:.0f} | {name} | "
                         f"{e['error_start_m']:.2f} | {e['error_end_m']:.2f} | {pct} | {e['error_max_m']:.2f} |")  # fmt: skip
    return "\n".join(lines) + "\n"


def plot_outage_errors(path: Path, t: np.ndarray, T_enu_ref: np.ndarray, estimates: dict[str, np.ndarray], windows, title: str = "") -> Path | None:
    """Horizontal error against the time since each outage began, all outages overlaid (one colour
    per estimator, one line style per outage). None where no outage falls in the drive."""
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    t = np.asarray(t, dtype=float)
    frames = [fr for w in windows if (fr := outage_frames(t, w)) is not None]
    if not frames:
        return None
    fig, ax = plt.subplots(figsize=(8, 4.5))
    styles = ["-", "--", ":", "-."]
    colours = plt.rcParams["axes.prop_cycle"].by_key()["color"]
    for j, (name, T) in enumerate(estimates.items()):
        e = np.hypot(*(np.asarray(T)[:, :2, 3] - T_enu_ref[:, :2, 3]).T)
        for i, (k0, k1) in enumerate(frames):
            ax.plot(t[k0 : k1 + 1] - t[k0], e[k0 : k1 + 1], styles[i % len(styles)], color=colours[j % len(colours)],
                    label=name if i == 0 else None, lw=1.2)  # fmt: skip
    ax.set_xlabel("time since the outage began (s)")
    ax.set_ylabel("horizontal error (m)")
    ax.set_title(title or "error through the GNSS outages (line style: outage)")
    ax.grid(alpha=0.3)
    ax.legend()
    fig.tight_layout()
    path = Path(path)
    fig.savefig(path, dpi=110)
    plt.close(fig)
    return path


def gnss_meta(result, reference, estimates: dict[str, np.ndarray], config) -> dict[str, Any]:
    """metrics.json ``meta`` entries of a run with GNSS: ``gnss`` (the stream, the fixes the gate
    rejected, what the figures mean) and ``outages`` (:func:`outage_metrics`)."""
    run, fixes = result.extra["gnss"], result.extra["gnss_fixes"]
    from_reference = bool(config.gnss.from_reference)
    meta = {
        "gnss": {
            "source": fixes.source, "receiver": fixes.receiver, "fixes": len(fixes),
            "outages_s": [list(w) for w in fixes.outages],
            "rejected_by_gate": {name: log.rejected for name, log in run.logs.items()},
            "estimators": {"vo": "VO alone (accumulated motions, no filter, no GNSS)", "vo_nhc": "VO+NHC, no GNSS (the paper's)",
                           "vo_gnss": "filter with NHC disabled, GNSS", "vo_nhc_gnss": "filter with NHC and GNSS"},
            "note": ("GNSS made from the drive's own OXTS record (the reference) plus noise: outside the outages the "
                     "estimators with GNSS are fed the reference, so only meta.outages scores them") if from_reference else
                    "a simulated receiver's stream (gnss/), independent of the reference but for its noise",
        },
        "outages": [] if reference is None else outage_metrics(result.timestamps, reference.T_enu_cam0, estimates, fixes.outages),
    }  # fmt: skip
    return meta


def write_outage_files(out_dir: Path, title: str, t: np.ndarray, T_enu_ref: np.ndarray, estimates: dict[str, np.ndarray], outages) -> None:
    """outages.md (the table) and outages.png (the figure) of a run (into the run's hidden folder,
    which is renamed into place whole: stereovo/report.py's replacing_folder)."""
    (Path(out_dir) / "outages.md").write_text(outage_table(outages, f"{title}: GNSS outages"))
    plot_outage_errors(Path(out_dir) / "outages.png", t, T_enu_ref, estimates, [tuple(o["window_s"]) for o in outages],
                       f"{title}: horizontal error through the GNSS outages")  # fmt: skip
