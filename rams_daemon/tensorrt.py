"""TensorRT execution-provider options with a versioned engine cache (Jetson).

An engine is only valid for the TensorRT version, model, input size and
precision it was built for; each combination gets its own cache directory
named by :func:`engine_cache_key`, so a JetPack upgrade or a new model builds
a new engine instead of silently reusing an old one. Stale directories of the
same model are removed when a new one is made.
"""

from __future__ import annotations

import ctypes
import hashlib
import shutil
from collections.abc import Callable
from pathlib import Path
from typing import Any

import structlog

from .config import TensorRTConfig

log = structlog.get_logger(__name__)

TRT_PROVIDER = "TensorrtExecutionProvider"
_LIBS = ("libnvinfer.so.10", "libnvinfer.so.8", "libnvinfer.so")


def tensorrt_version(loader: Callable[[str], Any] = ctypes.CDLL) -> str | None:
    """The installed TensorRT version (``tensorrt`` module, else libnvinfer), or None."""
    try:
        import tensorrt

        return str(tensorrt.__version__)
    except ImportError:
        pass
    for name in _LIBS:
        try:
            lib = loader(name)
            v = int(lib.getInferLibVersion())  # e.g. 8602 (8.6.2) or 100300 (10.3.0)
        except (OSError, AttributeError, TypeError, ValueError):
            continue
        if v >= 10000:
            return f"{v // 10000}.{v // 100 % 100}.{v % 100}"
        return f"{v // 1000}.{v // 100 % 10}.{v % 100}"
    return None


def file_sha256(path: str | Path) -> str:
    h = hashlib.sha256()
    with open(path, "rb") as fh:
        for block in iter(lambda: fh.read(1 << 20), b""):
            h.update(block)
    return h.hexdigest()


def engine_cache_key(model_sha256: str, input_size: int, precision: str, trt_version: str | None) -> str:
    """``<model sha[:16]>-<size>-<precision>-trt<version>``: one engine per combination."""
    return f"{model_sha256[:16]}-{input_size}-{precision}-trt{trt_version or 'unknown'}"


def engine_cache_dir(
    root: str | Path, model_path: str | Path, input_size: int, cfg: TensorRTConfig, trt_version: str | None
) -> Path:
    """Create (and return) the keyed cache directory; remove stale ones of the same model."""
    sha = file_sha256(model_path)
    key = engine_cache_key(sha, input_size, "fp16" if cfg.fp16 else "fp32", trt_version)
    root = Path(root)
    path = root / key
    if not path.is_dir():
        for stale in root.glob(f"{sha[:16]}-{input_size}-*"):
            log.warning("TensorRT engine cache invalidated", stale=stale.name, new=key)
            shutil.rmtree(stale, ignore_errors=True)
        path.mkdir(parents=True, exist_ok=True)
        log.info("TensorRT engine will be built on first load (can take minutes)", cache=str(path))
    return path


def provider_options(cache: Path, cfg: TensorRTConfig) -> dict[str, str]:
    return {
        "trt_fp16_enable": "True" if cfg.fp16 else "False",
        "trt_engine_cache_enable": "True",
        "trt_engine_cache_path": str(cache),
        "trt_timing_cache_enable": "True",
        "trt_timing_cache_path": str(cache),
        "trt_max_workspace_size": str(cfg.workspace_mb * 1024 * 1024),
    }
