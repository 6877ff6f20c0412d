#!/usr/bin/env python3
"""``rams report`` from a checkout (the command lives in rams_daemon/report/cli.py)."""

import sys
from pathlib import Path

sys.path.insert(0, str(Path(__file__).resolve().parent.parent))

from rams_daemon.report.cli import main  # noqa: E402

if __name__ == "__main__":
    sys.exit(main())
