"""Tests of rams_daemon.report (a package, so that names like test_metrics.py may repeat a top-level one)."""
