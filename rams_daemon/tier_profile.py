"""The tier-accuracy file: each tier's measured accuracy, which ``models.accuracy_file`` points at.

Written by ``rams models profile`` (tier_accuracy.py measures). Each tier's
``accuracy``, its SWAS weight, is its mAP50 over KITTI's benchmark classes
(Car, Pedestrian, Cyclist), the analogue of the per-tier COCO mAP the method's
paper weights by; the file keeps the figures behind it (VRU recall with its
interval, precision, AP50 per class, mean latency) and what it was measured
with, so a file measured for other models is refused rather than believed.
"""

from __future__ import annotations

import json
import os
from collections.abc import Mapping
from pathlib import Path
from typing import Any

from .errors import ConfigError

PROFILE_KIND = "rams-tier-accuracy"
PROFILE_VERSION = 1
WEIGHT = "map50"  # the summary figure each tier's accuracy (its SWAS weight) is
KEY = "models.accuracy_file"


def write_profile(doc: dict[str, Any], path: Path) -> None:
    """Write atomically (a half-written file must never replace a good one)."""
    from .atomicfile import write_atomic

    write_atomic(path, (json.dumps(doc, indent=2, allow_nan=False) + "\n").encode())


def read_accuracies(path: str, models: Mapping[str, tuple[str, int]]) -> tuple[dict[str, float], list[str]]:
    """``({tier key: accuracy}, problems)`` from a tier-accuracy file, checked against the configured models.

    ``models`` maps a tier key (nano, small, medium) to its configured (path, input size): a
    file measured for another model or input size is refused, since its figures describe other tiers.
    Each problem names the key and the file, for the configuration's own error.
    """
    from .typedtoml import read_small_file

    where = f"{KEY} ({path})"
    try:
        doc = json.loads(read_small_file(path))
    except ConfigError as exc:
        return {}, [f"{where}: {p}" for p in exc.problems]
    except (UnicodeDecodeError, ValueError) as exc:
        return {}, [f"{where}: not valid JSON ({exc})"]
    if not isinstance(doc, dict) or doc.get("kind") != PROFILE_KIND:
        return {}, [f"{where}: not a tier-accuracy file (make one with rams models profile)"]
    if doc.get("version") != PROFILE_VERSION:
        return {}, [f"{where}: version {doc.get('version')!r}, this RAMS reads {PROFILE_VERSION}"]
    tiers = doc.get("tiers")
    problems: list[str] = []
    out: dict[str, float] = {}
    for tier_key, (model_path, size) in models.items():
        name = tier_key.upper()
        entry = tiers.get(name) if isinstance(tiers, dict) else None
        if not isinstance(entry, dict):
            problems.append(f"{where}: no measurement for tier {name}")
            continue
        acc = entry.get("accuracy")
        if isinstance(acc, bool) or not isinstance(acc, (int, float)) or not 0.0 <= acc <= 1.0:
            problems.append(f"{where}: tiers.{name}.accuracy: expected a number in [0, 1], got {acc!r}")
            continue
        measured = (entry.get("model"), entry.get("input_size"))
        if measured != (os.path.basename(model_path), size):
            problems.append(
                f"{where}: tier {name} was measured with {measured[0]} at {measured[1]} px, but "
                f"models.{tier_key} is {os.path.basename(model_path)} at {size} px: run rams models profile again"
            )
            continue
        out[tier_key] = float(acc)
    return out, problems
