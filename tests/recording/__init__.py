"""Tests of rams_daemon.recording (a package, so that test basenames may repeat a top-level one)."""
