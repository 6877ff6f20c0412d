"""What RAMS writes to JSON for a value JSON has no type for (the recorder's codec and the JSON logs).

A leaf module that imports nothing: the readers of recordings (``rams report``,
``rams info``) load the codec, and with it this hook, without paying for numpy's
import (tens of milliseconds, more than a small report's work).
"""

from __future__ import annotations

import sys
from typing import Any


def json_default(obj: Any) -> Any:
    """Serialise numpy scalars and arrays as numbers; anything else as its str()."""
    np = sys.modules.get("numpy")  # a numpy value can only exist once numpy is loaded
    if np is not None:
        if isinstance(obj, np.generic):
            return obj.item()
        if isinstance(obj, np.ndarray):
            return obj.tolist()
    if hasattr(obj, "name") and hasattr(obj, "value"):  # enums (Tier)
        return obj.name
    return str(obj)
