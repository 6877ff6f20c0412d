"""Tests of rams_daemon.ros2 (a package, so that test basenames may repeat a top-level one)."""
