"""Tests of rams_daemon.sources (a package, so that test basenames may repeat a top-level one)."""
