"""ONNX Runtime from whichever wheel provides it: ``onnxruntime`` (CPU) or ``onnxruntime-gpu``.

Both install the same ``onnxruntime`` module, so pyproject cannot require one
without breaking the other (extras ``cpu`` / ``gpu``); with both installed the
last one unpacked wins file by file and the CUDA provider can disappear. This
module says which is missing or doubled instead of failing somewhere deeper.
"""

from __future__ import annotations

from importlib import metadata

import structlog

from .errors import UnavailableError

log = structlog.get_logger(__name__)

DISTRIBUTIONS = ("onnxruntime", "onnxruntime-gpu")


def installed() -> list[str]:
    """The ONNX Runtime distributions installed, as ``name version``."""
    found = []
    for name in DISTRIBUTIONS:
        try:
            found.append(f"{name} {metadata.version(name)}")
        except metadata.PackageNotFoundError:
            pass
    return found


try:
    import onnxruntime
except ModuleNotFoundError:  # installed without the cpu or gpu extra
    raise UnavailableError(
        "ONNX Runtime is not installed: pip install 'rams-daemon[cpu]', or on a Jetson the "
        "onnxruntime-gpu wheel for your JetPack (tools/install.sh --platform jetson --ort-wheel PATH)"
    ) from None

if len(installed()) > 1:
    log.warning(
        "onnxruntime and onnxruntime-gpu are both installed: the GPU providers may be missing; "
        "pip uninstall onnxruntime, then reinstall the GPU wheel",
        installed=installed(),
    )

__all__ = ["DISTRIBUTIONS", "installed", "onnxruntime"]
