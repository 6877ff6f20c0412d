import sys
from pathlib import Path

import pytest

sys.path.insert(0, str(Path(__file__).resolve().parent))

from rams_daemon.logsetup import configure  # noqa: E402


@pytest.fixture(autouse=True, scope="session")
def _quiet_logs():
    configure("warning", "console", sys.stderr)


@pytest.fixture(scope="session")
def library():
    """The three dev tiers, loaded once for the whole session."""
    from assets import dev_models

    from rams_daemon import ModelLibrary

    return ModelLibrary.from_paths({t: (str(p), s) for t, (p, s) in dev_models().items()})
