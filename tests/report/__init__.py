"""Tests of rams_daemon.report (a package, so that test basenames may repeat a top-level one)."""
