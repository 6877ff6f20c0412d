"""Report output: Markdown (default), JSON, CSV and LaTeX."""

from __future__ import annotations

import csv
import io
import json
import math
from collections.abc import Sequence
from typing import Any

from ..tiers import Tier
from .metrics import weighted


def add_weighted_recall(summaries: list[dict]) -> None:
    """Tier-distribution-weighted VRU recall per run (paper Exp. 10).

    Per-tier recall comes from the fixed-tier runs on the same input when they
    exist (``weighted_recall_ref = "fixed"``), else from the run's own per-tier figures.
    """
    fixed: dict[tuple[str, str], float] = {}
    for s in summaries:
        if s["policy"].startswith("fixed-") and s["vru"]:
            fixed[(s["source"], s["policy"][6:].upper())] = s["vru"]["recall"]
    for s in summaries:
        if not s["vru"]:
            s["weighted_recall"], s["weighted_recall_ref"] = None, None
            continue
        ref = {t.name: fixed.get((s["source"], t.name)) for t in Tier}
        if all(r is not None for t, r in ref.items() if s["tier_share"].get(t)):
            s["weighted_recall"] = weighted(ref, s["tier_share"])
            s["weighted_recall_ref"] = "fixed"
        else:
            own = {t: c["recall"] for t, c in s["per_tier"].items()}
            s["weighted_recall"] = weighted(own, s["tier_share"])
            s["weighted_recall_ref"] = "own"


def fmt(x: Any, nd: int = 3) -> str:
    """A table cell: '-' for a figure that is missing (None, NaN), a float to ``nd`` places."""
    if x is None or (isinstance(x, float) and math.isnan(x)):
        return "-"
    if isinstance(x, float):
        return f"{x:.{nd}f}"
    return str(x)


_f = fmt


def tier_mix(s: dict, sep: str = " / ") -> str:
    """A run's tier shares in percent, NANO first: ``50 / 0 / 50``."""
    return sep.join(f"{100 * s['tier_share'].get(t.name, 0):.0f}" for t in Tier)


_mix = tier_mix


def _name(s: dict) -> str:
    if s.get("label"):
        return s["label"]
    src = s["source"].rstrip("/").split("/")[-1] or s["source"]
    return f"{s['policy']} @ {src}"


MAIN_COLUMNS = [
    "run",
    "N",
    "N/S/M %",
    "lat mean",
    "lat sd",
    "P50",
    "P95",
    "P99",
    "sw/inf",
    "stalls",
    "drops",
    "a_bar",
    "SWAS",
    "SWAS (norm.)",
    "SWAS*",
    "SWAS* (norm.)",
    "VRU recall",
    "frame miss",
    "w. recall",
]


def main_rows(summaries: list[dict]) -> list[list[str]]:
    rows = []
    for s in summaries:
        lat, vru = s["latency_ms"], s["vru"] or {}
        rows.append(
            [
                _name(s),
                str(s["N"]),
                _mix(s),
                _f(lat["mean"], 1),
                _f(lat["sd"], 1),
                _f(lat["p50"], 1),
                _f(lat["p95"], 1),
                _f(lat["p99"], 1),
                _f(s["switches_per_inference"]),
                str(s["stalls"]),
                str(s["dropped"]),
                _f(s["a_bar"]),
                _f(s["swas"]),
                _f(s["swas_normalised"]),
                _f(s["swas_oracle"]),
                _f(s["swas_oracle_normalised"]),
                _f(vru.get("recall")),
                _f(vru.get("frame_miss_rate")),
                _f(s.get("weighted_recall")),
            ]
        )
    return rows


TIER_COLUMNS = [
    "run",
    "tier",
    "frames",
    "TP",
    "FP",
    "FN",
    "recall",
    "recall 95% CI",
    "precision",
    "F1",
    "FNR",
    "frame miss",
    "mAP50 (VRU)",
]


def tier_rows(summaries: list[dict]) -> list[list[str]]:
    rows = []
    for s in summaries:
        for tier, c in s["per_tier"].items():
            lo, hi = c["recall_ci95"]
            rows.append(
                [
                    _name(s),
                    tier,
                    str(s["N"] and round(s["tier_share"].get(tier, 0) * s["N"])),
                    str(c["tp"]),
                    str(c["fp"]),
                    str(c["fn"]),
                    _f(c["recall"]),
                    f"[{_f(lo)}, {_f(hi)}]",
                    _f(c["precision"]),
                    _f(c["f1"]),
                    _f(c["fnr"]),
                    _f(c["frame_miss_rate"]),
                    _f(c["map50"]),
                ]
            )
    return rows


def md_table(cols: Sequence[str], rows: Sequence[Sequence[object]]) -> str:
    """A Markdown table; cells are written with str()."""
    out = ["| " + " | ".join(cols) + " |", "|" + "---|" * len(cols)]
    out += ["| " + " | ".join(str(c) for c in r) + " |" for r in rows]
    return "\n".join(out)


_md_table = md_table


def markdown(summaries: list[dict], files: list[dict]) -> str:
    beta = summaries[0]["beta"] if summaries else 2.0
    parts = [
        f"## Runs (beta = {beta:g}; SWAS as eq. (SWAS), (norm.) divides by sum(1 + beta v_i); "
        "latency in ms; w. recall = tier-mix-weighted VRU recall)",
        "",
        _md_table(MAIN_COLUMNS, main_rows(summaries)),
    ]
    trows = tier_rows(summaries)
    if trows:
        parts += [
            "",
            "## Per-tier VRU detection (IoU >= 0.5, class-agnostic VRU, DontCare ignored)",
            "",
            _md_table(TIER_COLUMNS, trows),
        ]
    bad = [f for f in files if f["truncated"]]
    if bad:
        parts += ["", "## Truncated files (messages before the damage were counted)", ""]
        parts += [f"- {f['path']}: {f['messages']} messages read; {f['truncated']}" for f in bad]
    damaged = [f for f in files if f.get("damage")]
    if damaged:
        parts += ["", "## Damaged files (chunks that fail their CRC are skipped; their messages are not counted)", ""]
        parts += [
            f"- {f['path']}: {f['damaged_chunks']} damaged chunk(s) skipped; {'; '.join(f['damage'])}" for f in damaged
        ]
    skipped = [f for f in files if f.get("skipped")]
    if skipped:
        parts += ["", "## Skipped records (not the RAMS layout; not counted)", ""]
        parts += [f"- {f['path']}: {f['skipped']} skipped; first: {f['skipped_first']}" for f in skipped]
    return "\n".join(parts) + "\n"


def json_safe(x: Any) -> Any:
    """``x`` with every NaN as None, to any depth: JSON has no NaN."""
    if isinstance(x, float) and math.isnan(x):
        return None
    if isinstance(x, dict):
        return {k: json_safe(v) for k, v in x.items()}
    if isinstance(x, list):
        return [json_safe(v) for v in x]
    return x


def to_json(summaries: list[dict], files: list[dict]) -> str:
    return json.dumps(json_safe({"runs": summaries, "files": files}), indent=2, default=str)


def to_csv(summaries: list[dict]) -> str:
    buf = io.StringIO()
    w = csv.writer(buf)
    w.writerow(MAIN_COLUMNS)
    w.writerows(main_rows(summaries))
    return buf.getvalue()


def to_latex(summaries: list[dict]) -> str:
    cols = ["run", "N", "N/S/M \\%", "lat", "P95", "SWAS", "SWAS*", "recall", "w.\\ recall"]
    lines = ["\\begin{tabular}{l" + "r" * (len(cols) - 1) + "}", "\\toprule", " & ".join(cols) + " \\\\", "\\midrule"]
    for r in main_rows(summaries):
        picked = [r[0].replace("_", "\\_"), r[1], r[2], r[3], r[6], r[12], r[14], r[16], r[18]]
        lines.append(" & ".join(picked) + " \\\\")
    lines += ["\\bottomrule", "\\end{tabular}"]
    return "\n".join(lines) + "\n"
