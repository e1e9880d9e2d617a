"""A campaign's verdict: ``DIR/report.md`` and its figures, from the records table.

Per scenario, realism profile and configuration: the distributions of VO's and VO+NHC's relative
horizontal error over the drives (box plots), and the paired ratio VO+NHC / VO with its geometric
mean, bootstrap 95 % interval, Wilcoxon signed-rank p and the one-line verdict of
``stereovo.verdict``. Figures are drawn on ``matplotlib.figure.Figure`` with the Agg canvas (no
pyplot, no process-wide backend), as ``stereovo/plotting.py`` does.
"""

from __future__ import annotations

import math
from collections import defaultdict
from pathlib import Path

import numpy as np
from matplotlib.backends.backend_agg import FigureCanvasAgg
from matplotlib.figure import Figure
from matplotlib.ticker import FixedFormatter, FixedLocator, NullFormatter

from stereovo.plotting import style
from stereovo.verdict import HELPS, HURTS, NO_EFFECT, PairedRatio, paired_ratio, verdict, verdict_line

Group = tuple[str, str, str]  # (scenario, profile, configuration)


def groups(rows: list[dict]) -> dict[Group, list[dict]]:
    """The ok records by (scenario, profile, configuration), in the order they first appear."""
    out: dict[Group, list[dict]] = defaultdict(list)
    for r in sorted(rows, key=lambda r: (r["scenario"], r["profile"], r["config"], r["seed"])):
        if r["status"] == "ok":
            out[(r["scenario"], r["profile"], r["config"])].append(r)
    return dict(out)


def group_ratios(rows: list[dict]) -> dict[Group, PairedRatio]:
    return {g: paired_ratio([r["vo_rel_pct"] for r in rs], [r["vo_nhc_rel_pct"] for r in rs]) for g, rs in groups(rows).items()}


def expected_verdict_mismatches(scenario: str, expected: dict, ratios: dict[Group, PairedRatio]) -> list[str]:
    """Where a campaign's ratios contradict a scenario's ``[expectations.nhc_verdict]``: one line each.

    ``expected``: ``configuration`` (the campaign's name for it), ``campaign`` (only named here), and
    one verdict per realism profile (``clean = "no detectable effect"``, ...). A profile the campaign
    did not run, or too few drives to decide, is a mismatch too: the expectation rests on nothing.
    """
    known = {HELPS, HURTS, NO_EFFECT}
    config = expected.get("configuration", "default")
    profiles = {k: v for k, v in expected.items() if k not in ("campaign", "configuration")}
    out = [f"{scenario}: nhc_verdict.{k} = {v!r} is none of {sorted(known)}" for k, v in profiles.items() if v not in known]
    if not profiles:
        out.append(f"{scenario}: nhc_verdict names no realism profile (e.g. clean = \"no detectable effect\")")
    for profile, want in profiles.items():
        pr = ratios.get((scenario, profile, config))
        if pr is None:
            out.append(f"{scenario} ({profile}, {config}): campaign {expected.get('campaign', '?')!r} has no drive of it")
        elif verdict(pr) != want:
            out.append(f"{scenario} ({profile}, {config}): expected {want!r}, the campaign gives {verdict_line(pr)}")
    return out


def _median(x: list) -> float:
    v = [a for a in x if a is not None and math.isfinite(a)]
    return float(np.median(v)) if v else math.nan


def _save(fig: Figure, path: Path) -> Path:
    FigureCanvasAgg(fig)
    tmp = path.with_name(f".{path.stem}.tmp.png")
    fig.savefig(tmp, dpi=110)
    tmp.replace(path)
    return path


def error_boxes(scenario: str, by_group: dict[Group, list[dict]], path: Path) -> Path:
    """One scenario: a box of VO's and one of VO+NHC's relative error per (profile, configuration)."""
    keys = [g for g in by_group if g[0] == scenario]
    fig = Figure(figsize=(max(4.0, 1.6 * len(keys) + 1.5), 3.6), layout="constrained")
    ax = fig.add_subplot()
    for i, g in enumerate(keys):
        for j, (col, est) in enumerate((("vo_rel_pct", "vo"), ("vo_nhc_rel_pct", "vo_nhc"))):
            vals = [r[col] for r in by_group[g] if r[col] is not None]
            colour, label = style(est)
            ax.boxplot([vals], positions=[3 * i + j], widths=0.8, patch_artist=True,
                       boxprops={"facecolor": colour, "alpha": 0.45}, medianprops={"color": "black"},
                       label=label if i == 0 else None)  # fmt: skip
            ax.plot(np.full(len(vals), 3 * i + j), vals, ".", color=colour, ms=4)
    ax.set_xticks([3 * i + 0.5 for i in range(len(keys))], [f"{g[2]}\n{g[1]}" for g in keys])
    ax.set_ylabel("relative horizontal error (%)")
    ax.set_title(f"{scenario}: VO and VO+NHC over {len(by_group[keys[0]])} drives" if keys else scenario)
    ax.legend(loc="best", fontsize=8)
    ax.grid(axis="y", alpha=0.3)
    return _save(fig, path)


def ratio_forest(by_group: dict[Group, list[dict]], ratios: dict[Group, PairedRatio], path: Path) -> Path:
    """Every group's paired ratios (dots), geometric mean and 95 % interval (bar), on a log axis."""
    keys = list(by_group)
    fig = Figure(figsize=(7.0, 0.45 * len(keys) + 1.4), layout="constrained")
    ax = fig.add_subplot()
    for i, g in enumerate(keys):
        y = len(keys) - 1 - i
        rs = [r["vo_nhc_rel_pct"] / r["vo_rel_pct"] for r in by_group[g] if r["vo_rel_pct"] and r["vo_nhc_rel_pct"]]
        ax.plot(rs, np.full(len(rs), y), ".", color="0.55", ms=4)
        pr = ratios[g]
        colour = {HELPS: "tab:blue", HURTS: "tab:red"}.get(verdict(pr), "0.2")
        if math.isfinite(pr.ci_low):
            ax.plot([pr.ci_low, pr.ci_high], [y, y], "-", color=colour, lw=2.5)
        ax.plot([pr.geometric_mean], [y], "o", color=colour)
    ax.axvline(1.0, color="k", lw=0.8, ls="--")
    ax.set_xscale("log")
    lo, hi = ax.get_xlim()
    ticks = [t for t in (0.1, 0.2, 0.3, 0.5, 0.7, 1.0, 1.4, 2.0, 3.0, 5.0, 10.0) if lo <= t <= hi]
    ax.xaxis.set_major_locator(FixedLocator(ticks))
    ax.xaxis.set_major_formatter(FixedFormatter([f"{t:g}" for t in ticks]))
    ax.xaxis.set_minor_formatter(NullFormatter())
    ax.set_yticks(range(len(keys)), [f"{g[0]} / {g[1]} / {g[2]}" for g in reversed(keys)], fontsize=8)
    ax.set_xlabel("VO+NHC / VO, relative horizontal error (dots: drives;\nbar: geometric mean and bootstrap 95 % interval)")
    ax.grid(axis="x", alpha=0.3, which="both")
    return _save(fig, path)


def outage_lines(by_group: dict[Group, list[dict]]) -> list[str]:
    """The GNSS outages section (configurations with ``[gnss] enabled`` on drives with outages):
    per group the RMS end errors' medians over the drives and the paired verdict of VO+NHC+GNSS
    against VO+GNSS (the filter with NHC disabled), by the same statistics as NHC's without GNSS."""
    with_outages = {g: [r for r in rs if r.get("outages")] for g, rs in by_group.items()}
    with_outages = {g: rs for g, rs in with_outages.items() if rs}
    if not with_outages:
        return []
    lines = ["", "## GNSS outages", "",
             "Per drive: the horizontal error at the end of each GNSS outage, RMS over the drive's outages, for "
             "VO+GNSS (NHC disabled) and VO+NHC+GNSS; the verdict is NHC's with GNSS (paired ratio of the two).", "",
             "| scenario | profile | configuration | drives | outages per drive | VO+GNSS median (m) | VO+NHC+GNSS median (m) | "
             "worst end (% of outage distance) | VO+NHC+GNSS / VO+GNSS | 95 % CI | verdict |",
             "| --- | --- | --- | ---: | ---: | ---: | ---: | ---: | ---: | --- | --- |"]  # fmt: skip
    for g, rs in with_outages.items():
        pr = paired_ratio([r["vo_gnss_outage_end_m"] for r in rs], [r["vo_nhc_gnss_outage_end_m"] for r in rs])
        ci = f"[{pr.ci_low:.3f}, {pr.ci_high:.3f}]" if math.isfinite(pr.ci_low) else "n/a"
        worst = max((r["vo_nhc_gnss_outage_worst_pct"] for r in rs if r["vo_nhc_gnss_outage_worst_pct"] is not None), default=math.nan)
        lines.append(f"| {g[0]} | {g[1]} | {g[2]} | {len(rs)} | {_median([r['outages'] for r in rs]):.0f} | "
                     f"{_median([r['vo_gnss_outage_end_m'] for r in rs]):.2f} | {_median([r['vo_nhc_gnss_outage_end_m'] for r in rs]):.2f} | "
                     f"{worst:.2f} | {pr.geometric_mean:.3f} | {ci} | **{verdict(pr)}** |")  # fmt: skip
    return lines + per_outage_lines(with_outages)


def per_outage_lines(with_outages: dict[Group, list[dict]]) -> list[str]:
    """Per outage (the k-th of each drive; a scenario's outages are the same windows in every world):
    its duration, distance and turning (medians over the drives), each GNSS estimator's end error
    (median), VO+NHC+GNSS's in per cent of the distance (median and worst), and NHC's paired verdict
    there. Records written before the per-outage columns existed have none: the table leaves them out."""
    from stereovo.outages import STRAIGHT_MAX_TURN_DEG

    lines = []
    for g, rs in with_outages.items():
        rs = [r for r in rs if r.get("vo_nhc_gnss_outage_ends_m")]
        for k in range(max((len(r["vo_nhc_gnss_outage_ends_m"]) for r in rs), default=0)):
            rk = [r for r in rs if len(r["vo_nhc_gnss_outage_ends_m"]) > k]
            dist = [r["outage_distances_m"][k] for r in rk]
            e_gnss, e_nhc = [r["vo_gnss_outage_ends_m"][k] for r in rk], [r["vo_nhc_gnss_outage_ends_m"][k] for r in rk]
            pct = [100.0 * e / d for e, d in zip(e_nhc, dist) if d > 0]
            turn = _median([r["outage_turning_deg"][k] for r in rk])
            pr = paired_ratio(e_gnss, e_nhc)
            ci = f"[{pr.ci_low:.3f}, {pr.ci_high:.3f}]" if math.isfinite(pr.ci_low) else "n/a"
            lines.append(f"| {g[0]} | {g[1]} | {g[2]} | {k + 1} | {len(rk)} | {_median([r['outage_durations_s'][k] for r in rk]):.0f} | "
                         f"{_median(dist):.0f} | {turn:.0f}{' (mostly straight)' if turn < STRAIGHT_MAX_TURN_DEG else ''} | "
                         f"{_median(e_gnss):.2f} | {_median(e_nhc):.2f} | {_median(pct):.2f} / {max(pct, default=math.nan):.2f} | "
                         f"{pr.geometric_mean:.3f} | {ci} | **{verdict(pr)}** |")  # fmt: skip
    if not lines:
        return []
    return ["", "Per outage: the k-th outage of each drive, its duration, distance and turning (medians over the drives), "
            "the end errors' medians, VO+NHC+GNSS's end error in per cent of the outage's distance (median / worst "
            "drive), and NHC's paired verdict on that outage's end errors.", "",
            "| scenario | profile | configuration | outage | drives | duration (s) | distance (m) | turning (deg) | "
            "VO+GNSS median (m) | VO+NHC+GNSS median (m) | VO+NHC+GNSS end (% of distance, median / worst) | "
            "VO+NHC+GNSS / VO+GNSS | 95 % CI | verdict |",
            "| --- | --- | --- | ---: | ---: | ---: | ---: | --- | ---: | ---: | ---: | ---: | --- | --- |"] + lines  # fmt: skip


def write_report(table, out: Path, name: str, description: str = "", planned: int | None = None) -> Path:
    """DIR/report.md and DIR/figures/*.png from the records (a pyarrow Table); returns report.md."""
    rows = table.to_pylist()
    by_group = groups(rows)
    ratios = group_ratios(rows)
    figures = out / "figures"
    figures.mkdir(parents=True, exist_ok=True)
    ok = [r for r in rows if r["status"] == "ok"]
    failed = [r for r in rows if r["status"] != "ok"]
    versions = sorted({r["code_version"] for r in rows})
    sizes = sorted({(r["width"], r["height"], r["frames_requested"]) for r in rows}, key=str)
    lines = [f"# Campaign {name}", ""]
    if description:
        lines += [description.strip(), ""]
    lines += [
        f"Records: {len(ok)} ok, {len(failed)} failed" + (f", of {planned} planned" if planned is not None else "") +
        f" (one per drive and configuration); code {', '.join(versions)}.",
        "Drives: " + "; ".join(f"{'scenario size' if w is None else f'{w}x{h}'}, {'whole route' if f is None else f'{f} frames'}"
                               for w, h, f in sizes) + ".",
        "",
        "Each drive runs VO alone and VO+NHC on the same motions; the ratio of their relative horizontal "
        "errors (horizontal RMS / distance) is one paired sample. The geometric mean of the ratios comes "
        "with a bootstrap 95 % interval (BCa, scipy.stats.bootstrap) and a Wilcoxon signed-rank test of "
        "log ratio = 0 (scipy.stats.wilcoxon); NHC *helps* where the interval lies below 1 and p < 0.05, "
        "*hurts* where it lies above 1 and p < 0.05, otherwise no detectable effect (stereovo/verdict.py).",
        "",
        "## Verdicts",
        "",
        "| scenario | profile | configuration | drives | VO median (%) | VO+NHC median (%) | VO+NHC / VO | 95 % CI | Wilcoxon p | verdict |",
        "| --- | --- | --- | ---: | ---: | ---: | ---: | --- | ---: | --- |",
    ]  # fmt: skip
    for g, rs in by_group.items():
        pr = ratios[g]
        ci = f"[{pr.ci_low:.3f}, {pr.ci_high:.3f}]" if math.isfinite(pr.ci_low) else "n/a"
        p = f"{pr.p_value:.3g}" if math.isfinite(pr.p_value) else "n/a"
        lines.append(f"| {g[0]} | {g[1]} | {g[2]} | {len(rs)} | {_median([r['vo_rel_pct'] for r in rs]):.4f} | "
                     f"{_median([r['vo_nhc_rel_pct'] for r in rs]):.4f} | {pr.geometric_mean:.3f} | {ci} | {p} | **{verdict(pr)}** |")  # fmt: skip
    lines += ["", "One line each:", ""]
    lines += [f"- {g[0]} ({g[1]}, {g[2]}): {verdict_line(pr)}" for g, pr in ratios.items()]
    lines += outage_lines(by_group)
    lines += ["", "## Figures", ""]
    if by_group:
        ratio_forest(by_group, ratios, figures / "ratios.png")
        lines += ["![paired ratios](figures/ratios.png)", ""]
    for scenario in dict.fromkeys(g[0] for g in by_group):
        fname = f"errors_{scenario}.png"
        error_boxes(scenario, by_group, figures / fname)
        lines += [f"![{scenario}](figures/{fname})", ""]
    if ok:
        task_s = [r["task_seconds"] for r in ok if r["task_seconds"] is not None]
        lines += ["## Cost", "",
                  f"Per drive (simulation, front end and every configuration's filter): median {_median(task_s):.1f} s, "
                  f"total {sum({r['drive_id']: r['task_seconds'] or 0.0 for r in ok}.values()) / 60:.1f} worker-minutes "
                  f"over {len({r['drive_id'] for r in ok})} drives.", ""]  # fmt: skip
    if failed:
        lines += ["## Failures", "", "A rerun of the same command runs these again.", ""]
        lines += [f"- {r['scenario']} seed {r['seed']} ({r['profile']}, {r['config']}): {r['error']}" for r in failed]
        lines.append("")
    path = out / "report.md"
    tmp = out / ".report.md.tmp"
    tmp.write_text("\n".join(lines) + "\n")
    tmp.replace(path)
    return path
