"""PNG plots for the report (matplotlib, an optional extra: ``pip install rams-daemon[plots]``)."""

from __future__ import annotations

from collections.abc import Sequence
from pathlib import Path

from ..errors import OutputError, UnavailableError
from ..tiers import Tier

TIER_NAMES = [t.name for t in Tier]  # axis order: cheapest first


def pyplot():
    """matplotlib's pyplot on the Agg backend, or UnavailableError naming the extra to install."""
    try:
        import matplotlib

        matplotlib.use("Agg")
        import matplotlib.pyplot as plt
    except ImportError:
        raise UnavailableError("--plots needs matplotlib: pip install 'rams-daemon[plots]'") from None
    return plt


def write_plots(summaries: list[dict], runs: list, out: Path) -> list[Path]:
    """latency per tier, R(t) and tier per run, per-tier recall with CI, latency/recall Pareto.

    Every run is drawn in its own colour (run k in matplotlib's ``Ck``) on every plot; a
    run a plot cannot show (no ground truth, no frames) is named under that plot, never
    left out silently.
    """
    plt = pyplot()
    try:
        out.mkdir(parents=True, exist_ok=True)
    except OSError as exc:
        raise OutputError(f"{out}: cannot create the plot directory: {exc.strerror or exc}") from None
    names = [s.get("label") or f"{s['policy']}@{s['source'].rstrip('/').split('/')[-1]}" for s in summaries]
    colours = [f"C{k % 10}" for k in range(len(summaries))]
    return [
        _latency_per_tier(plt, summaries, names, colours, out / "latency_per_tier.png"),
        _tier_and_pressure(plt, runs, names, colours, out / "tier_and_pressure_over_time.png"),
        *_recall_per_tier(plt, summaries, names, colours, out / "vru_recall_per_tier.png"),
        _pareto(plt, summaries, names, colours, out / "pareto_latency_recall.png"),
    ]


def _latency_per_tier(plt, summaries: list[dict], names: list[str], colours: list[str], path: Path) -> Path:
    fig, ax = plt.subplots(figsize=(8, 4))
    width = 0.8 / max(1, len(summaries))
    for k, s in enumerate(summaries):
        vals = [s["tier_latency_ms"].get(t, float("nan")) for t in TIER_NAMES]  # a tier never run: no bar
        ax.bar([i + k * width for i in range(3)], vals, width, label=names[k], color=colours[k])
    ax.set_xticks([i + 0.4 - width / 2 for i in range(3)], TIER_NAMES)
    ax.set_ylabel("mean latency (ms)")
    ax.set_title("Mean latency per tier (pre + infer + post)")
    _legend_below(ax)
    return _save(fig, path)


def _tier_and_pressure(plt, runs: list, names: list[str], colours: list[str], path: Path) -> Path:
    """One panel per run, so no run hides another: R(t) against the thresholds in force, and the tier."""
    n = max(1, len(runs))
    fig, axes = plt.subplots(n, 1, figsize=(9, 1.0 + 2.4 * n), squeeze=False)
    fig.suptitle("R(t) (solid) and the tier chosen (dotted, right axis) per run; dashed: the thresholds in force")
    for k, (ax, run) in enumerate(zip(axes[:, 0], runs)):
        ax.set_title(names[k], fontsize=9, loc="left")
        ax.set_ylabel("R(t)")
        ax.set_ylim(0, 1)
        if not run.series:
            ax.text(0.5, 0.5, "no frames", ha="center", va="center", transform=ax.transAxes)
            continue
        t0 = run.series[0][0]
        ts = [p[0] - t0 for p in run.series]
        ax.plot(ts, [p[1] if p[1] is not None else float("nan") for p in run.series], lw=1.0, color=colours[k])
        if run.thresholds:
            for name, theta in zip(("θ_low", "θ_high"), run.thresholds):
                ax.axhline(theta, color="0.4", ls="--", lw=0.8)
                ax.annotate(
                    f"{name} {theta:.2f}",
                    (1.0, theta),
                    xycoords=("axes fraction", "data"),
                    xytext=(-4, 2),
                    textcoords="offset points",
                    ha="right",
                    fontsize=7,
                    color="0.3",
                )
        else:
            ax.text(0.01, 0.92, "thresholds not recorded", transform=ax.transAxes, fontsize=7, color="0.3")
        tiers = ax.twinx()
        tiers.step(ts, [Tier[p[2]] for p in run.series], where="post", lw=0.9, color="0.15", ls=":")
        tiers.set_ylim(-0.3, 2.3)
        tiers.set_yticks(range(3), TIER_NAMES, fontsize=7)
    axes[-1, 0].set_xlabel("time since the run's first frame (s)")
    return _save(fig, path)


def _recall_per_tier(plt, summaries: list[dict], names: list[str], colours: list[str], path: Path) -> list[Path]:
    with_gt = [k for k, s in enumerate(summaries) if s["per_tier"]]
    if not with_gt:
        return []
    fig, ax = plt.subplots(figsize=(8, 4))
    width = 0.8 / len(with_gt)
    for j, k in enumerate(with_gt):
        xs: list[float] = []
        ys: list[float] = []
        err: list[list[float]] = [[], []]  # below, above
        for i, t in enumerate(TIER_NAMES):
            c = summaries[k]["per_tier"].get(t)
            if c and c["recall"] == c["recall"]:
                xs.append(i + j * width)
                ys.append(c["recall"])
                err[0].append(c["recall"] - c["recall_ci95"][0])
                err[1].append(c["recall_ci95"][1] - c["recall"])
        ax.bar(xs, ys, width, yerr=err, capsize=3, label=names[k], color=colours[k])
    ax.set_xticks([i + 0.4 - width / 2 for i in range(3)], TIER_NAMES)
    ax.set_ylabel("VRU recall (95% Wilson CI)")
    ax.set_ylim(0, 1)
    ax.set_title("VRU recall per tier, on the frames each tier ran")
    _legend_below(ax, [names[k] for k in range(len(summaries)) if k not in with_gt], "no ground truth")
    return [_save(fig, path)]


def _pareto(plt, summaries: list[dict], names: list[str], colours: list[str], path: Path) -> Path:
    fig, ax = plt.subplots(figsize=(6, 5))
    missing = []
    for k, s in enumerate(summaries):
        y = s.get("weighted_recall")
        if y is None and s["vru"]:
            y = s["vru"]["recall"]
        x = s["latency_ms"]["mean"]
        if y is None or y != y or x != x:
            missing.append(names[k])
            continue
        ax.scatter([x], [y], color=colours[k], label=names[k], s=36)
    ax.margins(0.15)
    ax.set_xlabel("mean latency (ms)")
    ax.set_ylabel("weighted VRU recall")
    ax.set_title("Latency against recall (upper left is better)")
    _legend_below(ax, missing, "no ground truth")
    return _save(fig, path)


def _legend_below(ax, missing: Sequence[str] = (), why: str = "") -> None:
    """The runs' names under the axes (never clipped, never over the data), then any not shown and why."""
    from matplotlib.lines import Line2D

    handles, labels = ax.get_legend_handles_labels()
    handles += [Line2D([], [], ls="none") for _ in missing]
    labels += [f"{name} (not shown: {why})" for name in missing]
    if handles:
        ncol = 2 if len(labels) > 1 and max(map(len, labels)) <= 40 else 1
        ax.legend(
            handles, labels, fontsize=7, loc="upper center", bbox_to_anchor=(0.5, -0.14), ncol=ncol, frameon=False
        )


def _save(fig, path: Path) -> Path:
    import matplotlib.pyplot as plt

    try:
        fig.tight_layout()
        fig.savefig(path, dpi=110)
    except OSError as exc:
        raise OutputError(f"{path}: cannot write the plot: {exc.strerror or exc}") from None
    finally:
        plt.close(fig)
    return path
