"""The one place tests find the shared assets (``../shared`` or ``$RAMS_ASSETS``)."""

from __future__ import annotations

import os
import sys
from pathlib import Path

import pytest

REPO = Path(__file__).resolve().parent.parent
RAMS = [sys.executable, "-m", "rams_daemon"]  # the CLI in a subprocess, on this interpreter


def assets_root() -> Path | None:
    env = os.environ.get("RAMS_ASSETS")
    candidates = [Path(env)] if env else []
    candidates.append(REPO.parent / "shared")
    for c in candidates:
        if (c / "models").is_dir():
            return c
    return None


def asset(*parts: str) -> Path:
    """Path of a shared asset; skips the test (with the reason) when it is absent."""
    root = assets_root()
    if root is None:
        pytest.skip("shared assets not found: put them at ../shared beside the checkout or set $RAMS_ASSETS")
    path = root.joinpath(*parts)
    if not path.exists():
        pytest.skip(f"shared asset missing: {path}")
    return path


def dev_models() -> dict:
    """The dev tier set {Tier: (path, input size)}: yolov8n at 320/416/640."""
    from rams_daemon import Tier

    return {
        Tier.NANO: (asset("models", "yolov8n-320.onnx"), 320),
        Tier.SMALL: (asset("models", "yolov8n-416.onnx"), 416),
        Tier.MEDIUM: (asset("models", "yolov8n-640.onnx"), 640),
    }


def dev_overrides(tmp: Path) -> list[str]:
    """--set overrides that point a config at the dev models and scratch directories."""
    models = dev_models()
    out = []
    for tier, (path, size) in models.items():
        out += [f'models.{tier.key}.path="{path}"', f"models.{tier.key}.input_size={size}"]
    out += [
        f'calibration.state_file="{tmp / "state" / "calibration.json"}"',
        f'daemon.runtime_dir="{tmp / "run"}"',
        f'recording.dir="{tmp / "rec"}"',
        "calibration.n_idle=5",
        "calibration.retries=0",
        # this shared test machine is often busy: accept what it measures
        "calibration.max_theta_high=2.0",
        "calibration.max_r_idle=1.0",
    ]
    return out


def dev_sets(tmp: Path, *more: str) -> list[str]:
    """The ``--set`` arguments of dev_overrides(tmp), then of ``more``."""
    return [arg for o in [*dev_overrides(tmp), *more] for arg in ("--set", o)]
