"""The run a recording belongs to: an id plus what makes it differ from other runs.

Every file of one daemon or replay run carries the same ``run`` object in
its ``/rams/config`` message, so the report merges rotated files of one run
and keeps two runs of the same input (other pressure, other options) apart.
"""

from __future__ import annotations

import dataclasses
import socket
import time
import uuid
from typing import Any


def new_run(
    kind: str, *, pressure: str, policy: Any, source: str, inference: Any, label: str | None = None
) -> dict[str, Any]:
    """A fresh run description; ``policy`` is the effective PolicyConfig (name and options),
    ``inference`` the InferenceConfig whose input layout the run used, ``label`` the name the
    user gave the run (``rams replay --label``), which the report shows instead of one it makes up."""
    run = {
        "id": uuid.uuid4().hex,
        "kind": kind,
        "started_unix": time.time(),
        "pressure": pressure,
        "source": source,
        "policy": dataclasses.asdict(policy),
        "layout": inference.layout,
        "fold_overlap": inference.fold_overlap,
        "host": socket.gethostname(),  # the device, for fleet reports (also in the file name)
    }
    if label:
        run["label"] = label
    return run
