"""``rams export --ros2``: RAMS recordings as a ROS 2 bag that ROS tools read without RAMS.

Detections become ``vision_msgs/msg/Detection2DArray`` on /rams/detections
(class_id is the label, score the confidence, the box its centre and size),
replayed ground truth the same type on /rams/ground_truth, the frame size a
``sensor_msgs/msg/CameraInfo`` per frame (no calibration is known: K = 0, as
ROS marks an uncalibrated camera), recorded JPEG frames
``sensor_msgs/msg/CompressedImage`` with the same bytes, tiers, switches and
pressure the small rams_msgs types (ros2/msg/rams_msgs), and events,
calibration and config ``std_msgs/msg/String`` holding the recorded JSON.
Every connection carries its message definition, so a reader needs neither
RAMS nor vision_msgs installed. Bag time is each message's log time; header
stamps are the capture time.

The bag is what the chosen distro's rosbag2 writes: its metadata version
(``METADATA_VERSION``) and the offered QoS of a reliable keep-last publisher,
because an older rosbag2 refuses a newer metadata.yaml (Humble cannot parse
version 9's QoS lists) and ``ros2 bag play`` publishes with the offered QoS.
"""

from __future__ import annotations

import math
import struct
from collections.abc import Iterable
from dataclasses import dataclass, field
from pathlib import Path

import numpy as np

from ..errors import DataError, NoInputError, OutputError
from ..recording import damage, messages
from ..recording.container import require_rams_recording
from ..recording.messages import encode, ns_of
from ..recording.read import RecordingReader
from . import DISTROS, METADATA_VERSION, typestore

DETECTIONS = "/rams/detections"
TIER = "/rams/tier"
CAMERA_INFO = "/camera/camera_info"
FRAME_ID = "camera"
STORAGES = ("mcap", "sqlite3")

# RAMS topic -> (bag topic, ROS type)
TOPICS = {
    messages.INFERENCE: (DETECTIONS, "vision_msgs/msg/Detection2DArray"),
    messages.GROUND_TRUTH: (messages.GROUND_TRUTH, "vision_msgs/msg/Detection2DArray"),
    messages.IMAGE: (messages.IMAGE, "sensor_msgs/msg/CompressedImage"),
    messages.TIER_SWITCH: (messages.TIER_SWITCH, "rams_msgs/msg/TierSwitch"),
    messages.PRESSURE: (messages.PRESSURE, "rams_msgs/msg/Pressure"),
    messages.EVENTS: (messages.EVENTS, "std_msgs/msg/String"),
    messages.CALIBRATION: (messages.CALIBRATION, "std_msgs/msg/String"),
    messages.CONFIG: (messages.CONFIG, "std_msgs/msg/String"),
}


@dataclass
class ExportSummary:
    out: Path
    inputs: int = 0
    messages: dict[str, int] = field(default_factory=dict)  # per bag topic
    skipped: int = 0  # records that did not decode or do not fit their ROS type
    skipped_first: str = ""
    damaged: list[str] = field(default_factory=list)  # inputs that are damaged or do not read to their end
    damaged_chunks: int = 0  # chunks skipped because they do not verify: none of their messages is exported

    def skip(self, reason: str) -> None:
        self.skipped += 1
        self.skipped_first = self.skipped_first or reason

    def describe(self) -> str:
        lines = [f"{self.out}: {sum(self.messages.values())} messages from {self.inputs} recording(s)"]
        lines += [f"  {t:<28} {n:>8}" for t, n in sorted(self.messages.items())]
        if self.skipped:
            lines.append(f"  {self.skipped} record(s) skipped, first: {self.skipped_first}")
        if self.damaged:
            lines.append(f"  {self.damaged_chunks} damaged chunk(s) skipped; {len(self.damaged)} input(s) damaged")
        return "\n".join(lines)


def _capture_ns(d: dict, fallback: int) -> int:
    """The capture time of a decoded inference record (layout v2 ``{sec, nsec}``; v1 is upgraded on read)."""
    t = d.get("capture_time")
    return ns_of(t) if t else fallback


class _Builder:
    """Builds the ROS messages of one typestore from decoded RAMS messages; every header has ``frame_id``."""

    def __init__(self, store, frame_id: str = FRAME_ID):
        self.store = store
        self.t = store.types
        self.frame_id = frame_id

    def header(self, ns: int):
        stamp = self.t["builtin_interfaces/msg/Time"](sec=ns // 1_000_000_000, nanosec=ns % 1_000_000_000)
        return self.t["std_msgs/msg/Header"](stamp=stamp, frame_id=self.frame_id)

    def boxes(self, header, boxes: Iterable[tuple[str, float, list]]):
        """A Detection2DArray of (class_id, score, [x1, y1, x2, y2]) boxes in pixels."""
        t = self.t
        pose = t["geometry_msgs/msg/PoseWithCovariance"](
            pose=t["geometry_msgs/msg/Pose"](
                position=t["geometry_msgs/msg/Point"](x=0.0, y=0.0, z=0.0),
                orientation=t["geometry_msgs/msg/Quaternion"](x=0.0, y=0.0, z=0.0, w=1.0),
            ),
            covariance=np.zeros(36, np.float64),
        )
        out = []
        for class_id, score, box in boxes:
            x1, y1, x2, y2 = (float(v) for v in box)
            centre = t["vision_msgs/msg/Point2D"](x=(x1 + x2) / 2, y=(y1 + y2) / 2)
            bbox = t["vision_msgs/msg/BoundingBox2D"](
                center=t["vision_msgs/msg/Pose2D"](position=centre, theta=0.0), size_x=x2 - x1, size_y=y2 - y1
            )
            hyp = t["vision_msgs/msg/ObjectHypothesis"](class_id=str(class_id), score=float(score))
            out.append(
                t["vision_msgs/msg/Detection2D"](
                    header=header,
                    results=[t["vision_msgs/msg/ObjectHypothesisWithPose"](hypothesis=hyp, pose=pose)],
                    bbox=bbox,
                    id="",
                )
            )
        return t["vision_msgs/msg/Detection2DArray"](header=header, detections=out)

    def detections(self, d: dict, ns: int):
        header = self.header(_capture_ns(d, ns))
        return self.boxes(header, ((det["label"], det["conf"], det["box"]) for det in d.get("detections", [])))

    def ground_truth(self, d: dict, ns: int):
        """The labels of a replayed frame (log time = its capture time); class_id is the dataset's own
        type (KITTI ``Pedestrian``, ``DontCare``), or RAMS's label where the input has none."""
        objs = d.get("objects", [])
        return self.boxes(self.header(ns), ((o.get("kitti_type") or o["label"], 1.0, o["box"]) for o in objs))

    def camera_info(self, d: dict, ns: int):
        """The frame size; K, R, P and D left zero/empty: ROS's mark of an uncalibrated camera."""
        t = self.t
        w, h = int(d["frame_w"]), int(d["frame_h"])
        return t["sensor_msgs/msg/CameraInfo"](
            header=self.header(_capture_ns(d, ns)),
            height=h,
            width=w,
            distortion_model="",
            d=np.zeros(0, np.float64),
            k=np.zeros(9, np.float64),
            r=np.zeros(9, np.float64),
            p=np.zeros(12, np.float64),
            binning_x=0,
            binning_y=0,
            roi=t["sensor_msgs/msg/RegionOfInterest"](x_offset=0, y_offset=0, height=0, width=0, do_rectify=False),
        )

    def tier(self, d: dict, ns: int):
        lat = d.get("latency_ms") or {}
        return self.t["rams_msgs/msg/TierState"](
            header=self.header(_capture_ns(d, ns)),
            seq=d["seq"],
            tier=d["tier"],
            policy=d["policy"],
            r=_real(d.get("R")),
            stalled=bool(d.get("stalled")),
            vru=bool(d.get("vru")),
            probe=bool(d.get("probe")),
            latency_ms=float(sum(lat.get(k, 0.0) for k in ("pre", "infer", "post"))),
        )

    def image(self, d: dict, ns: int):
        stamp = d.get("timestamp") or {}
        sec, nsec = stamp.get("sec"), stamp.get("nsec")
        cap = sec * 1_000_000_000 + nsec if isinstance(sec, int) and isinstance(nsec, int) else ns
        return self.t["sensor_msgs/msg/CompressedImage"](
            header=self.header(cap),
            format=str(d.get("format", "jpeg")),
            data=np.frombuffer(d["data"], np.uint8),
        )

    def switch(self, d: dict, ns: int):
        return self.t["rams_msgs/msg/TierSwitch"](
            header=self.header(ns),
            from_tier=d.get("from") or "",
            to_tier=str(d["to"]),
            r=_real(d.get("R")),
            reason=str(d.get("reason", "")),
        )

    def pressure(self, d: dict, ns: int):
        return self.t["rams_msgs/msg/Pressure"](
            header=self.header(ns),
            seq=int(d.get("seq", 0)),
            r=_real(d.get("R")),
            cpu=_real(d.get("c")),
            mem=_real(d.get("m")),
            temperature_c=_real(d.get("T")),
            battery=_real(d.get("b")),
            cpu_source=str(d.get("cpu_source", "")),
        )

    def string(self, raw: str):
        return self.t["std_msgs/msg/String"](data=raw)


def _real(v: object) -> float:
    return float(v) if isinstance(v, (int, float)) and not isinstance(v, bool) else math.nan


def expand(paths: Iterable[Path]) -> list[Path]:
    """Files as given; a directory's closed recordings (``*.mcap``) by name."""
    out: list[Path] = []
    for p in paths:
        if p.is_dir():
            out += sorted(q for q in p.iterdir() if q.is_file() and q.name.endswith(".mcap"))
        elif p.is_file():
            out.append(p)
        else:
            raise NoInputError(f"{p}: no such file or directory")
    if not out:
        raise NoInputError(f"no recordings in {', '.join(map(str, paths))}")
    return out


def _qos():
    """The offered QoS of a reliable, volatile keep-last (depth 10) publisher, durations infinite as an
    RMW reports them: what ``ros2 bag play`` publishes each topic with."""
    from rosbags.interfaces import Qos, QosDurability, QosHistory, QosLiveliness, QosReliability, QosTime

    infinite = QosTime(9223372036, 854775807)  # RMW_DURATION_INFINITE
    return Qos(
        QosHistory.KEEP_LAST,
        10,
        QosReliability.RELIABLE,
        QosDurability.VOLATILE,
        infinite,
        infinite,
        QosLiveliness.AUTOMATIC,
        infinite,
        False,
    )


def _distro_metadata(info: dict, distro: str) -> dict:
    """rosbags' ``rosbag2_bagfile_information`` (version 8 or 9, ros_distro "rosbags") as ``distro``'s
    rosbag2 writes it: that version, and only the keys it has (custom_data from 6, a topic's
    type_description_hash from 7, ros_distro from 8)."""
    version = METADATA_VERSION[distro]
    out = {**info, "version": version}
    out.pop("ros_distro", None)
    if version >= 8:
        out["ros_distro"] = distro
    if version < 6:
        out.pop("custom_data", None)
    if version < 7:
        out["topics_with_message_count"] = [
            {**t, "topic_metadata": {k: v for k, v in t["topic_metadata"].items() if k != "type_description_hash"}}
            for t in info["topics_with_message_count"]
        ]
    return out


def _rewrite_metadata(bag: Path, distro: str) -> None:
    """metadata.yaml in ``distro``'s form. rosbags writes versions 8 and 9 only; the QoS strings inside
    the storage file are already in the right form, because version 8 writes them as Humble does."""
    from ruamel.yaml import YAML  # rosbags' own YAML library

    yaml = YAML(typ="safe")
    yaml.default_flow_style = False
    path = bag / "metadata.yaml"
    doc = yaml.load(path.read_text())
    doc["rosbag2_bagfile_information"] = _distro_metadata(doc["rosbag2_bagfile_information"], distro)
    with path.open("w") as fh:
        yaml.dump(doc, fh)


def export_ros2(
    paths: Iterable[Path],
    out: Path,
    storage: str = "mcap",
    distro: str = DISTROS[0],
    frame_id: str = FRAME_ID,
) -> ExportSummary:
    """Write every message of the recordings into the new ROS 2 bag ``out``, as ``distro`` writes bags."""
    from rosbags.rosbag2 import StoragePlugin, Writer

    files = expand(list(paths))
    for f in files:  # refuse a foreign input before creating anything
        require_rams_recording(f)
    if out.exists() or out.is_symlink():
        raise OutputError(f"{out}: exists; the bag is written into a new directory")
    if not out.parent.is_dir():
        raise OutputError(f"{out.parent}: no such directory")
    store = typestore(distro)
    build = _Builder(store, frame_id)
    summary = ExportSummary(out)
    plugin = StoragePlugin.MCAP if storage == "mcap" else StoragePlugin.SQLITE3
    try:
        writer = Writer(out, version=9 if METADATA_VERSION[distro] >= 9 else 8, storage_plugin=plugin)
        writer.open()
    except Exception as exc:  # rosbags' own error types
        raise OutputError(f"{out}: cannot create the bag: {exc}") from None
    conns: dict = {}
    qos = [_qos()]

    def put(topic: str, msgtype: str, msg, ns: int) -> None:
        if topic not in conns:
            conns[topic] = writer.add_connection(topic, msgtype, typestore=store, offered_qos_profiles=qos)
        writer.write(conns[topic], ns, store.serialize_cdr(msg, msgtype))
        summary.messages[topic] = summary.messages.get(topic, 0) + 1

    try:
        for f in files:
            summary.inputs += 1
            reader = RecordingReader(f)
            for topic, ns, d, error in reader.messages(TOPICS):
                if d is None:
                    summary.skip(f"{f}: {error}")
                    continue
                bag_topic, msgtype = TOPICS[topic]
                try:
                    if topic == messages.INFERENCE:
                        put(DETECTIONS, msgtype, build.detections(d, ns), ns)
                        put(TIER, "rams_msgs/msg/TierState", build.tier(d, ns), ns)
                        if d.get("frame_w") and d.get("frame_h"):
                            put(CAMERA_INFO, "sensor_msgs/msg/CameraInfo", build.camera_info(d, ns), ns)
                    elif topic == messages.GROUND_TRUTH:
                        put(bag_topic, msgtype, build.ground_truth(d, ns), ns)
                    elif topic == messages.IMAGE:
                        put(bag_topic, msgtype, build.image(d, ns), ns)
                    elif topic == messages.TIER_SWITCH:
                        put(bag_topic, msgtype, build.switch(d, ns), ns)
                    elif topic == messages.PRESSURE:
                        put(bag_topic, msgtype, build.pressure(d, ns), ns)
                    else:
                        put(bag_topic, msgtype, build.string(encode(d).decode()), ns)
                except (KeyError, TypeError, ValueError, OverflowError, struct.error, DataError) as exc:
                    # a field the layout lets be absent or wider than the ROS type holds
                    summary.skip(f"{f}: {topic}: {type(exc).__name__}: {exc}")
            summary.damaged_chunks += reader.damaged_chunks
            if reader.damage:
                summary.damaged.append(f"{f}: {damage.summary(reader.damage)}; every other message is exported")
            if reader.cut:
                summary.damaged.append(
                    f"{f}: damaged after {reader.count} messages ({reader.cut}); the messages before it are exported"
                )
    finally:
        writer.close()
    _rewrite_metadata(out, distro)
    return summary
