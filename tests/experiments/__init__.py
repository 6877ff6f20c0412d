"""Tests of rams_daemon.experiments (a package, so that test basenames may repeat a top-level one)."""
