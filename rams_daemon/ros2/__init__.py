"""ROS 2 interop: the message types RAMS reads and writes, on top of rosbags' typestores."""

from __future__ import annotations

from functools import cache
from pathlib import Path

DISTROS = ("humble", "iron", "jazzy")  # oldest first: the first is the default
# The bag metadata version each distro's rosbag2 writes (rosbag2_storage's BagMetadata on that
# distro's branch). Humble's reader takes a topic's offered_qos_profiles only as a YAML string, so it
# cannot parse version 9, whose profiles are a YAML list; Iron adds custom_data and type hashes (7),
# Jazzy the ros_distro key (8) and the list (9).
METADATA_VERSION = {"humble": 5, "iron": 7, "jazzy": 9}
MSG_DIR = Path(__file__).with_name("msg")


@cache
def typestore(distro: str = DISTROS[0]):
    """rosbags' typestore for ``distro`` with vision_msgs and rams_msgs registered.

    The typestores ship the core ROS 2 messages but not vision_msgs; the
    official definitions are in msg/vision_msgs (see its README).
    """
    from rosbags.typesys import Stores, get_types_from_msg, get_typestore

    if distro not in DISTROS:
        raise ValueError(f"ROS distro {distro!r}: expected one of {', '.join(DISTROS)}")
    store = get_typestore(Stores[f"ROS2_{distro.upper()}"])
    types: dict = {}
    for path in sorted(MSG_DIR.glob("*/*.msg")):
        types.update(get_types_from_msg(path.read_text(), f"{path.parent.name}/msg/{path.stem}"))
    store.register(types)
    return store
