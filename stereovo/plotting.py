"""The paper's figures as PNG: trajectories (Figures 2, 4, 6) and position errors (Figures 3, 5, 7).

Drawn on ``matplotlib.figure.Figure`` objects rendered by the Agg canvas, never through pyplot, so
nothing depends on (or changes) a process-wide backend and no window ever opens.
"""

from __future__ import annotations

from pathlib import Path

import numpy as np
from matplotlib.backends.backend_agg import FigureCanvasAgg
from matplotlib.figure import Figure

from stereovo.evaluation import EpochErrors

#: Colour and legend label of each estimator, as in the paper (VO green, VO+NHC blue, reference red).
ESTIMATOR_STYLE: dict[str, tuple[str, str]] = {
    "vo": ("tab:green", "Stereo VO"),
    "vo_nhc": ("tab:blue", "Stereo VO with NHC"),
}
REFERENCE_STYLE = ("tab:red", "Reference")
_OTHER_COLOURS = ("tab:orange", "tab:purple", "tab:brown", "tab:pink", "tab:olive", "tab:cyan")


def style(name: str, i: int = 0) -> tuple[str, str]:
    """(colour, label) for an estimator; names beyond vo / vo_nhc get further colours."""
    return ESTIMATOR_STYLE.get(name, (_OTHER_COLOURS[i % len(_OTHER_COLOURS)], name))


def _save(fig: Figure, path: Path) -> Path:
    path = Path(path)
    path.parent.mkdir(parents=True, exist_ok=True)
    FigureCanvasAgg(fig)
    fig.savefig(path, dpi=120)
    return path


def plot_trajectories(
    path: Path, T_enu_ref: np.ndarray | None, estimates: dict[str, np.ndarray], title: str = "Trajectories"
) -> Path:
    """East/north plan view of the reference (if any) and each estimate, equal scale, start and end marked."""
    fig = Figure(figsize=(7.5, 7.0), layout="constrained")
    ax = fig.add_subplot()
    tracks = [(style(name, i), np.asarray(T)[:, :3, 3], 2) for i, (name, T) in enumerate(estimates.items())]
    if T_enu_ref is not None:
        p_ref = np.asarray(T_enu_ref)[:, :3, 3]
        tracks.append((REFERENCE_STYLE, p_ref, 3))  # the reference on top
    else:
        p_ref = tracks[0][1]
    for (colour, label), p, z in tracks:
        ax.plot(p[:, 0], p[:, 1], color=colour, lw=1.6, label=label, zorder=z)
        ax.plot(p[-1, 0], p[-1, 1], marker="o", ms=6, color=colour, mfc="white", ls="none", zorder=z + 2)
    ax.plot(*p_ref[0, :2], marker="s", ms=9, color="black", mfc="none", mew=2, ls="none", label="Start", zorder=6)
    ax.plot([], [], marker="o", ms=6, color="grey", mfc="white", ls="none", label="End")
    ax.set_aspect("equal", adjustable="datalim")
    ax.set_xlabel("East (m)")
    ax.set_ylabel("North (m)")
    ax.set_title(title)
    ax.grid(True, alpha=0.3)
    ax.legend(loc="best", framealpha=0.9)
    return _save(fig, path)


def plot_errors(
    path: Path,
    errors: dict[str, EpochErrors],
    title: str = "Position errors",
    epochs: np.ndarray | None = None,
) -> Path:
    """East/north/horizontal errors against epoch: horizontal solid, east and north dashed (two kinds)."""
    fig = Figure(figsize=(10.0, 5.5), layout="constrained")
    ax = fig.add_subplot()
    for i, (name, err) in enumerate(errors.items()):
        colour, label = style(name, i)
        k = np.arange(len(err)) if epochs is None else np.asarray(epochs)
        ax.plot(k, err.horizontal, color=colour, lw=1.8, ls="-", label=f"{label}: horizontal")
        ax.plot(k, err.east, color=colour, lw=1.1, ls="--", label=f"{label}: east")
        ax.plot(k, err.north, color=colour, lw=1.1, ls="-.", label=f"{label}: north")
    ax.axhline(0.0, color="black", lw=0.6)
    ax.set_xlabel("Epoch (frame index)")
    ax.set_ylabel("Error, estimate minus reference (m)")
    ax.set_title(title)
    ax.grid(True, alpha=0.3)
    ax.legend(loc="upper left", ncols=max(1, len(errors)), fontsize="small", framealpha=0.9)
    return _save(fig, path)
