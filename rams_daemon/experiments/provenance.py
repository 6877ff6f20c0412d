"""Where the numbers of results.md come from: the commit, the machine's load, the calibration in force
and the SWAS weights, so a reader can tell a quiet run from a busy one without asking."""

from __future__ import annotations

import math
import os
import subprocess
import time
from collections.abc import Callable
from dataclasses import dataclass, replace
from datetime import datetime, timezone
from pathlib import Path

from .. import calibration as calib
from ..config import Config, ModelsConfig
from ..errors import CalibrationError, DataError, NoInputError
from ..pressure import PressureSample
from ..tier_profile import read_accuracies
from ..tiers import Tier

ROOT = Path(__file__).resolve().parents[2]
OUTPUTS = ("docs/results.md", "docs/img")  # what the run writes: not a change of the source


def source_commit(root: Path = ROOT) -> str:
    """The commit, with ' +uncommitted changes' when the tree differs from it (untracked files too,
    the run's own outputs aside). Taken before the run: a file edited meanwhile is not what ran."""
    try:
        rev = subprocess.run(
            ["git", "-C", str(root), "rev-parse", "--short=12", "HEAD"], capture_output=True, text=True, timeout=10
        ).stdout.strip()
        dirty = subprocess.run(
            ["git", "-C", str(root), "status", "--porcelain", "--untracked-files=all", "--", "."]
            + [f":!{p}" for p in OUTPUTS],
            capture_output=True,
            text=True,
            timeout=10,
        ).stdout.strip()
    except (OSError, subprocess.SubprocessError):
        return "unknown (no git)"
    return (rev + (" +uncommitted changes" if dirty else "")) if rev else "unknown (not a git checkout)"


def load_average() -> str:
    """The 1, 5 and 15 minute load averages."""
    return " / ".join(f"{x:.2f}" for x in os.getloadavg())


@dataclass(frozen=True)
class InForce:
    """The calibration the experiments use, in words where it came from, and why it was refused as busy
    when ``--force`` used it anyway (None: it was not)."""

    cal: calib.Calibration
    source: str
    busy: str | None = None


HINT = (
    ": stop the load and retry, give --r-idle X or --calibration FILE (a state file of `rams calibrate` "
    "on a quiet machine), or --force to write results stamped as taken on a busy device"
)


def choose_calibration(
    cfg: Config,
    n: int,
    *,
    r_idle: float | None = None,
    path: str | os.PathLike[str] | None = None,
    force: bool = False,
    sample: Callable[[], PressureSample] | None = None,
    sleep: Callable[[float], object] = time.sleep,
) -> InForce:
    """``--r-idle``, else the state file ``path``, else ``n`` idle samples measured now, each through the
    daemon's busy-device rule (calibration.vet): a busy one raises CalibrationBusy (exit 75) unless ``force``."""
    ccfg = cfg.calibration
    if r_idle is not None:
        lo, hi = calib.thresholds(r_idle, ccfg.delta_low, ccfg.delta_high)
        nan = math.nan
        cal = calib.Calibration(r_idle, lo, hi, 0, 0.0, nan, nan, "-", time.time(), (), "given", attempts=0)
        source = f"given on the command line (--r-idle {r_idle:g}) with the config's deltas"
    elif path is not None:
        cal = _read(Path(path))
        when = datetime.fromtimestamp(cal.time_unix, timezone.utc)
        source = (
            f"read from {path} (mode {cal.mode}, {cal.n} samples, std {cal.std:.3f}, host {cal.host}, "
            f"{when:%Y-%m-%d %H:%M} UTC)"
        )
    else:
        if sample is None:
            raise ValueError("measuring the calibration needs a sampler")
        cal = calib.calibrate(sample, replace(ccfg, n_idle=n), cfg.monitor.hz, sleep=sleep)
        source = (
            f"measured at the start of this run ({cal.n} samples at {cfg.monitor.hz:g} Hz, std {cal.std:.3f}, "
            f"attempt {cal.attempts} of {ccfg.retries + 1})"
        )
    try:
        vetted = calib.vet(cal, ccfg, force=force)
    except calib.CalibrationBusy as exc:
        message = f"calibration {source}: refused, the device is busy ({exc.reason}){HINT}"
        raise calib.CalibrationBusy(exc.calibration, exc.reason, message) from None
    return InForce(vetted, source, calib.busy_reason(cal, ccfg))


def _read(path: Path) -> calib.Calibration:
    if not path.is_file():
        raise NoInputError(f"--calibration {path}: no such file")
    try:
        cal = calib.load(path)
    except CalibrationError as exc:
        raise DataError(f"--calibration {exc}") from None
    if not math.isfinite(cal.r_idle):
        raise DataError(
            f"--calibration {path}: holds no R_idle (mode {cal.mode}): the synthetic loads are R_idle + w_c * lambda"
        )
    return cal


def weights(cfg: Config, root: Path = ROOT) -> list[tuple[str, float, str]]:
    """(tier, accuracy, where it came from) for each tier: ``models.accuracy_file``, the built-in default
    (the shipped etc/tier-accuracy.json measurement, when it agrees) or the configuration's own value."""
    models = cfg.models
    tiers = {t.key: (getattr(models, t.key).path, getattr(models, t.key).input_size) for t in Tier}
    from_file = read_accuracies(models.accuracy_file, tiers)[0] if models.accuracy_file else {}
    shipped_path = root / "etc" / "tier-accuracy.json"
    shipped = read_accuracies(str(shipped_path), tiers)[0] if shipped_path.is_file() else {}
    out = []
    for t in Tier:
        a = getattr(models, t.key).accuracy
        if t.key in from_file and from_file[t.key] == a:
            where = f"models.accuracy_file ({models.accuracy_file})"
        elif a == getattr(ModelsConfig(), t.key).accuracy:
            where = "the built-in default"
            if t.key in shipped and round(shipped[t.key], 3) == a:
                where += ": mAP50 measured by `rams models profile`, etc/tier-accuracy.json"
        else:
            where = f"models.{t.key}.accuracy in the configuration"
        out.append((t.name, a, where))
    return out


def weights_sentence(found: list[tuple[str, float, str]]) -> str:
    """``NANO 0.286, SMALL 0.319, MEDIUM 0.356 (the built-in default: ...)``, one source named once."""
    groups: dict[str, list[str]] = {}
    for name, a, where in found:
        groups.setdefault(where, []).append(f"{name} {a:.3f}")
    return "; ".join(f"{', '.join(v)} ({where})" for where, v in groups.items())
