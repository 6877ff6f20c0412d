"""RAMS: resource-adaptive, detection-conditioned model switching for edge perception.

The stable public API is re-exported here, loaded on first use so that light
entry points (``rams check-config``, load-generator workers) do not import
onnxruntime and OpenCV.
"""

from __future__ import annotations

import importlib
from typing import Any

__version__ = "0.1.0"

_EXPORTS = {
    "Config": "config",
    "load_config": "config",
    "Controller": "controller",
    "StepResult": "controller",
    "TierSwitch": "controller",
    "ConfigError": "errors",
    "ModelError": "errors",
    "RamsError": "errors",
    "InferenceResult": "models",
    "Latency": "models",
    "ModelLibrary": "models",
    "make_policy": "policies",
    "PressureSample": "pressure",
    "pressure_index": "pressure",
    "Tier": "tiers",
    "Detection": "yolo",
}

__all__ = sorted(_EXPORTS) + ["__version__"]


def __getattr__(name: str) -> Any:
    module = _EXPORTS.get(name)
    if module is None:
        raise AttributeError(f"module 'rams_daemon' has no attribute {name!r}")
    value = getattr(importlib.import_module(f".{module}", __name__), name)
    globals()[name] = value
    return value
