"""PNG plots for the report (matplotlib, an optional extra: ``pip install rams-daemon[plots]``)."""

from __future__ import annotations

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
    """latency per tier, tier mix and R(t), per-tier recall with CI, latency/recall Pareto."""
    plt = pyplot()
    try:
        out.mkdir(parents=True, exist_ok=True)
    except OSError as exc:
        raise OutputError(f"{out}: cannot create the plot directory: {exc.strerror or exc}") from None
    names = [s.get("label") or f"{s['policy']}@{s['source'].rstrip('/').split('/')[-1]}" for s in summaries]
    written = []

    fig, ax = plt.subplots(figsize=(8, 4))
    width = 0.8 / max(1, len(summaries))
    for k, s in enumerate(summaries):
        vals = [s["tier_latency_ms"].get(t, 0.0) for t in TIER_NAMES]
        ax.bar([i + k * width for i in range(3)], vals, width, label=names[k])
    ax.set_xticks([i + 0.4 - width / 2 for i in range(3)], TIER_NAMES)
    ax.set_ylabel("mean latency (ms)")
    ax.legend(fontsize=7)
    written.append(_save(fig, out / "latency_per_tier.png"))

    fig, (ax1, ax2) = plt.subplots(2, 1, figsize=(9, 6), sharex=True)
    for k, run in enumerate(runs):
        if not run.series:
            continue
        t0 = run.series[0][0]
        ts = [p[0] - t0 for p in run.series]
        ax1.plot(ts, [p[1] if p[1] is not None else float("nan") for p in run.series], lw=0.8, label=names[k])
        ax2.step(ts, [Tier[p[2]] for p in run.series], where="post", lw=0.8)
    ax1.set_ylabel("R(t)")
    ax1.legend(fontsize=7)
    ax2.set_yticks(range(3), TIER_NAMES)
    ax2.set_xlabel("time (s)")
    written.append(_save(fig, out / "tier_and_pressure_over_time.png"))

    with_gt = [(n, s) for n, s in zip(names, summaries) if s["per_tier"]]
    if with_gt:
        fig, ax = plt.subplots(figsize=(8, 4))
        width = 0.8 / len(with_gt)
        for k, (n, s) in enumerate(with_gt):
            xs: list[float] = []
            ys: list[float] = []
            err: list[list[float]] = [[], []]  # below, above
            for i, t in enumerate(TIER_NAMES):
                c = s["per_tier"].get(t)
                if c and c["recall"] == c["recall"]:
                    xs.append(i + k * width)
                    ys.append(c["recall"])
                    err[0].append(c["recall"] - c["recall_ci95"][0])
                    err[1].append(c["recall_ci95"][1] - c["recall"])
            ax.bar(xs, ys, width, yerr=err, capsize=3, label=n)
        ax.set_xticks([i + 0.4 - width / 2 for i in range(3)], TIER_NAMES)
        ax.set_ylabel("VRU recall (95% Wilson CI)")
        ax.set_ylim(0, 1)
        ax.legend(fontsize=7)
        written.append(_save(fig, out / "vru_recall_per_tier.png"))

    fig, ax = plt.subplots(figsize=(6, 5))
    for n, s in zip(names, summaries):
        y = s.get("weighted_recall")
        if y is None and s["vru"]:
            y = s["vru"]["recall"]
        if y is not None:
            ax.scatter(s["latency_ms"]["mean"], y)
            ax.annotate(n, (s["latency_ms"]["mean"], y), fontsize=7)
    ax.set_xlabel("mean latency (ms)")
    ax.set_ylabel("weighted VRU recall")
    written.append(_save(fig, out / "pareto_latency_recall.png"))
    return written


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
