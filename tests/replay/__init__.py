"""Tests of rams_daemon.replay (a package, so that test basenames may repeat a top-level one)."""
