"""The ``rams`` command: argument parsing only; the work lives in the modules."""

from __future__ import annotations

import argparse
import json
import sys
import traceback
from collections.abc import Callable, Sequence
from pathlib import Path

from . import __version__
from .command import Parser, config_args, count, seconds, stdout_guard
from .config import POLICY_NAMES, load_config
from .errors import RamsError
from .exitcodes import EX_DATAERR, EX_INTERRUPTED, EX_IOERR, EX_NOT_RUNNING, EX_SOFTWARE, EX_TEMPFAIL
from .fleet.cli import add_commands as add_sweep_commands
from .redact import redact
from .tiers import Tier

# Commands with their own parser (also run as tools/replay.py and tools/swas_report.py).
DELEGATED_HELP = {
    "replay": "replay KITTI, a rosbag or a recording through the controller (rams replay -h)",
    "report": "SWAS report over recordings (rams report -h)",
}


def _delegated(name: str) -> Callable[[list[str]], int]:
    if name == "replay":
        from .replay.cli import main as replay_main

        return replay_main
    from .report.cli import main as report_main

    return report_main


def build_parser() -> argparse.ArgumentParser:
    parser = Parser(prog="rams", description="RAMS perception appliance")  # usage errors exit 64
    parser.add_argument("--version", action="version", version=f"rams {__version__}")
    sub = parser.add_subparsers(dest="command", required=True)

    p = sub.add_parser("run", help="run the daemon")
    p.set_defaults(handler=cmd_run)
    config_args(p)
    p.add_argument("--source", metavar="URI", help="v4l2:///dev/videoN, gst:PIPELINE, file:PATH, dir:PATH")
    p.add_argument("--record-dir", metavar="DIR", help="where MCAP recordings go")
    p.add_argument("--policy", choices=POLICY_NAMES)
    p.add_argument("--duration", type=seconds, metavar="SECONDS", help="stop after this long (> 0)")
    p.add_argument("--max-frames", type=count, metavar="N", help="stop after N processed frames (>= 1)")

    p = sub.add_parser("calibrate", help="re-measure idle pressure, print and save the thresholds")
    p.set_defaults(handler=cmd_calibrate)
    config_args(p)
    p.add_argument("--no-save", action="store_true", help="do not persist the result")
    p.add_argument(
        "--force",
        action="store_true",
        help="save the result even if it shows a busy device (theta_high >= "
        "calibration.max_theta_high or R_idle >= calibration.max_r_idle)",
    )
    p.add_argument(
        "--progress",
        action=argparse.BooleanOptionalAction,
        default=None,
        help="progress bar on stderr (default: when stderr is a terminal)",
    )

    p = sub.add_parser("check-config", help="validate a configuration file (exit 78 if invalid)")
    p.set_defaults(handler=cmd_check_config)
    p.add_argument("path", nargs="?", help="file to check (default: $RAMS_CONFIG, else /etc/rams.toml)")
    p.add_argument("--set", dest="overrides", action="append", default=[], metavar="KEY.PATH=VALUE")
    p.add_argument(
        "--no-models",
        action="store_true",
        help="skip loading the tier models (a staged install, a machine without them)",
    )

    p = sub.add_parser("recover", help="turn leftover *.mcap.active files into valid MCAP")
    p.set_defaults(handler=cmd_recover)
    p.add_argument("paths", nargs="+", metavar="PATH", help="files or recording directories")

    p = sub.add_parser("info", help="what is in recordings: duration, topics, tiers, R, events, health")
    p.set_defaults(handler=cmd_info)
    p.add_argument("paths", nargs="+", type=Path, metavar="FILE|DIR")
    p.add_argument("--json", action="store_true")

    from .ros2 import DISTROS as ROS_DISTROS  # no rosbags import: that waits for the command

    p = sub.add_parser("export", help="recordings as a ROS 2 bag (vision_msgs detections, images, tiers)")
    p.set_defaults(handler=cmd_export)
    p.add_argument("paths", nargs="+", type=Path, metavar="RECORDING", help="files or recording directories")
    p.add_argument("--ros2", required=True, type=Path, metavar="OUT", help="the bag directory to create")
    p.add_argument("--storage", choices=["mcap", "sqlite3"], default="mcap", help="bag storage (default mcap)")
    p.add_argument(
        "--ros-distro",
        choices=ROS_DISTROS,
        default=ROS_DISTROS[0],
        help=f"the ROS 2 whose rosbag2 must read the bag: its metadata version, QoS form and standard "
        f"messages (default {ROS_DISTROS[0]}, the oldest)",
    )
    p.add_argument("--frame-id", default="camera", help="frame_id of every header (default camera)")

    p = sub.add_parser("status", help="print the running daemon's state")
    p.set_defaults(handler=cmd_status)
    config_args(p)
    p.add_argument("--runtime-dir", metavar="DIR", help="where status.json is (default from config)")
    p.add_argument("--json", action="store_true")

    p = sub.add_parser("loadgen", help="occupy a fraction of the CPU (one process per core)")
    p.set_defaults(handler=cmd_loadgen)
    g = p.add_mutually_exclusive_group()
    g.add_argument("--level", default="moderate", help="0..1 or idle|light|moderate|heavy|burst (default moderate)")
    g.add_argument("--steps", help="seconds:level,... e.g. 0:0,5:0.8,15:0")
    p.add_argument("--duration", type=seconds, default=10.0, metavar="S", help="total seconds (default 10)")

    p = sub.add_parser("models", help="model tools")
    p.set_defaults(handler=cmd_models)
    msub = p.add_subparsers(dest="models_command", required=True)
    q = msub.add_parser("quantize", help="INT8 (static QDQ, per-channel) copy of a YOLOv8 ONNX model")
    q.add_argument("model", metavar="MODEL.onnx")
    q.add_argument("--calib", required=True, metavar="DIR", help="calibration images (png/jpg), real frames")
    q.add_argument("--out", required=True, metavar="OUT.onnx")
    q.add_argument("--frames", type=count, metavar="N", help="use at most N images (default all)")
    q.add_argument(
        "--method",
        default="minmax",
        choices=["minmax", "entropy", "percentile"],
        help="activation range calibration (default minmax)",
    )
    q.add_argument("--force", action="store_true", help="replace OUT if it exists")
    pr = msub.add_parser(
        "profile",
        help="measure each configured tier's accuracy on labelled frames (the SWAS weights, models.accuracy_file)",
    )
    config_args(pr)
    pr.add_argument("--labels", required=True, type=Path, metavar="DIR", help="KITTI object layout (image_2, label_2)")
    pr.add_argument("--out", type=Path, metavar="FILE.json", help="write the tier-accuracy file here (default: stdout)")
    pr.add_argument("--frames", type=count, metavar="N", help="the first N frames only")

    p = sub.add_parser("detect", help="run one tier on images: a line per image, optionally saved with boxes")
    p.set_defaults(handler=cmd_detect)
    config_args(p)
    p.add_argument("images", nargs="+", type=Path, metavar="IMAGE|DIR", help="image files, or folders of them")
    p.add_argument("--tier", choices=[t.name for t in Tier], default=Tier.MEDIUM.name, help="default MEDIUM")
    p.add_argument("--save", type=Path, metavar="DIR", help="write each image with its boxes drawn into DIR")
    p.add_argument("--json", action="store_true", help="one JSON object per image instead of a line")

    sub.add_parser("version", help="print the version").set_defaults(handler=cmd_version)
    add_sweep_commands(sub)
    for name, text in DELEGATED_HELP.items():  # listed here; main() hands their argv over whole
        sub.add_parser(name, help=text, add_help=False)
    return parser


def _setup_logging(cfg_level: str = "info", fmt: str = "auto") -> None:
    from .logsetup import configure

    configure(cfg_level, fmt)


def cmd_run(args: argparse.Namespace) -> int:
    from .daemon import RunOptions, effective_config, run
    from .memory import pin_malloc_mmap_threshold

    pin_malloc_mmap_threshold()  # before the first frame: RSS stays flat over months
    opts = RunOptions(
        args.config, args.overrides, args.source, args.record_dir, args.policy, args.duration, args.max_frames
    )
    cfg = effective_config(opts)
    _setup_logging(cfg.logging.level, cfg.logging.format)
    return run(opts, cfg=cfg)


def cmd_calibrate(args: argparse.Namespace) -> int:
    from dataclasses import replace

    from . import calibration
    from .pressure import PressureSampler

    cfg = load_config(args.config, args.overrides)
    _setup_logging(cfg.logging.level, cfg.logging.format)
    sampler = PressureSampler(cfg.monitor)
    ccfg = cfg.calibration
    if ccfg.mode == "fixed":
        ccfg = replace(ccfg, mode="boot")
    measured = _calibrate_with_progress(sampler.sample, ccfg, cfg.monitor.hz, args.progress)
    try:
        cal = calibration.vet(measured, ccfg, force=args.force)
    except calibration.CalibrationBusy as busy:
        print(json.dumps(measured.to_dict(), indent=2))
        print(
            f"error: {busy}; {ccfg.state_file} is unchanged. "
            "Stop the load and retry, or use --force if this device's idle really is that high.",
            file=sys.stderr,
        )
        return EX_TEMPFAIL
    if not args.no_save:
        try:
            calibration.save(cal, ccfg.state_file)
            print(f"saved to {ccfg.state_file}", file=sys.stderr)
        except OSError as exc:
            print(f"warning: not saved to {ccfg.state_file}: {exc.strerror}", file=sys.stderr)
    print(json.dumps(cal.to_dict(), indent=2))
    return 0


def _calibrate_with_progress(sample, ccfg, hz: float, show: bool | None):
    """calibration.calibrate with a tqdm bar over its n_idle samples (about 6 s), one per attempt."""
    from tqdm import tqdm

    from . import calibration

    attempts = ccfg.retries + 1
    with tqdm(
        total=ccfg.n_idle,
        desc="calibrating",
        unit="sample",
        file=sys.stderr,
        disable=None if show is None else not show,
        leave=True,
    ) as bar:

        def attempt(n: int) -> None:
            if n > 1:
                bar.reset(total=ccfg.n_idle)
                bar.set_description(f"calibrating (attempt {n}/{attempts})")

        def tick(s) -> None:
            bar.set_postfix_str(f"R={s.r:.3f}", refresh=False)
            bar.update(1)

        return calibration.calibrate(sample, ccfg, hz, progress=attempt, on_sample=tick)


def cmd_check_config(args: argparse.Namespace) -> int:
    """Exit 0 valid, 78 invalid or a tier model missing or not loading (ModelError)."""
    from . import config as config_module

    cfg = load_config(args.path, args.overrides)
    resolved = config_module.resolve_config_path(args.path)
    extra = " with --set overrides" if args.overrides else ""
    lines = []
    if not args.no_models:  # every check first: "OK" is printed once, for all of them, or not at all
        from .models import check_models

        _setup_logging("warning")
        lines = check_models(cfg)
    if resolved is None:  # nothing on disk: say so, "OK" would suggest a file was checked
        print(f"no {config_module.DEFAULT_CONFIG_PATH}; built-in defaults{extra}")
    else:
        print(f"{resolved}{extra}: OK")
    for line in lines:
        print(line)
    return 0


def cmd_recover(args: argparse.Namespace) -> int:
    """Exit 0, or 65 (bad data), 74 (read/write error), 75 (locked by a live writer) for the first failure."""
    from .errors import RecordingError
    from .recording import leftovers, recover_file

    _setup_logging("warning")
    total, code = 0, 0
    for raw in args.paths:
        path = Path(raw)
        try:
            files = leftovers(path) if path.is_dir() else [path]
        except OSError as exc:  # EACCES: a parent that may not be searched, a folder that may not be read
            print(f"error: {path}: cannot read: {exc.strerror or exc}", file=sys.stderr)
            code = code or EX_IOERR
            continue
        for file in files:
            try:
                rep = recover_file(file)
            except RecordingError as exc:
                print(f"error: {exc}", file=sys.stderr)
                code = code or exc.exit_code
                continue
            total += 1
            print(rep.describe())
            if rep.output is None and rep.kept is not None:
                code = code or EX_DATAERR
    if total == 0 and code == 0:
        print("nothing to recover")
    return code


def cmd_info(args: argparse.Namespace) -> int:
    """Exit 0, 65 when a file is damaged or not a RAMS recording, 66 when one is missing."""
    from .recording.info import report

    text, code = report(args.paths, args.json)
    print(text)
    return code


def cmd_export(args: argparse.Namespace) -> int:
    """Exit 0 (warnings name inputs that did not read to their end), 65 not a recording, 73 OUT exists."""
    from .outputs import check_output_dir

    check_output_dir(args.ros2, "--ros2", new=True)  # a bag directory that cannot be created: 73 at once
    from .ros2.export import export_ros2

    _setup_logging("warning")
    summary = export_ros2(args.paths, args.ros2, args.storage, args.ros_distro, args.frame_id)
    print(summary.describe())
    for damage in summary.damaged:
        print(f"warning: {damage}", file=sys.stderr)
    return 0


def cmd_status(args: argparse.Namespace) -> int:
    from .status import format_status, read_status

    runtime_dir = args.runtime_dir or load_config(args.config, args.overrides).daemon.runtime_dir
    try:
        st = read_status(runtime_dir)
    except FileNotFoundError:
        print(f"rams is not running (no status file in {runtime_dir})", file=sys.stderr)
        return EX_NOT_RUNNING
    print(json.dumps(st, indent=2) if args.json else format_status(st))
    return 0


def cmd_loadgen(args: argparse.Namespace) -> int:
    from .loadgen import parse_level, parse_steps, run_schedule

    steps = parse_steps(args.steps) if args.steps else [(0.0, parse_level(args.level))]
    print("requested  achieved  seconds")
    reports = run_schedule(
        steps,
        args.duration,
        echo=lambda r: print(f"{r.requested:9.2f}  {r.achieved:8.3f}  {r.seconds:7.1f}", flush=True),
    )
    worst = max((abs(r.achieved - r.requested) for r in reports), default=0.0)
    print(f"largest deviation: {worst * 100:.1f} points")
    return 0


def cmd_models(args: argparse.Namespace) -> int:
    _setup_logging("warning")
    if args.models_command == "profile":
        return _profile_models(args)
    from .quantize import quantize

    summary = quantize(
        Path(args.model), Path(args.calib), Path(args.out), max_frames=args.frames, method=args.method, force=args.force
    )
    print(json.dumps(summary, indent=2))
    return 0


def _profile_models(args: argparse.Namespace) -> int:
    from itertools import islice

    from .errors import NoInputError
    from .models import ModelLibrary
    from .outputs import check_output_file
    from .replay.kitti import kitti_object
    from .tier_accuracy import measure, profile
    from .tier_profile import write_profile

    cfg = load_config(args.config, args.overrides)
    if args.out is not None:  # before minutes of inference
        check_output_file(args.out, "--out")
    frames = kitti_object(args.labels, 10.0)
    if frames.labels is None:
        raise NoInputError(f"{args.labels}: no label_2 folder; profiling needs labelled frames")
    library = ModelLibrary.from_config(cfg)
    results = measure(library, islice(frames, args.frames), vru_conf=cfg.policy.vru_conf)
    doc = profile(library, results, labels=str(args.labels))
    print(f"{doc['frames']} frames, {doc['vru_boxes']} VRU boxes, layout {cfg.inference.layout}", file=sys.stderr)
    for name, t in doc["tiers"].items():
        lo, hi = t["vru_recall_ci95"]
        print(
            f"{name:<6} accuracy (mAP50) {t['accuracy']:.3f}  VRU recall {t['vru_recall']:.3f} [{lo:.3f}, {hi:.3f}]"
            f"  precision {t['vru_precision']:.3f}  AP50 VRU {t['ap50_vru']:.3f}  {t['latency_ms_mean']:.1f} ms",
            file=sys.stderr,
        )
    if args.out is None:
        print(json.dumps(doc, indent=2, allow_nan=False))
    else:
        write_profile(doc, args.out)
        print(f"wrote {args.out}; point models.accuracy_file at it", file=sys.stderr)
    return 0


def cmd_detect(args: argparse.Namespace) -> int:
    """A line (or JSON object) per image; exit 65 when an image could not be read, 0 otherwise."""
    from .detect import detect, images_in
    from .models import ModelLibrary
    from .outputs import check_output_dir

    cfg = load_config(args.config, args.overrides)
    _setup_logging("warning")
    images = list(images_in(args.images))  # a missing path and an unwritable --save fail before the models load
    if args.save is not None:
        check_output_dir(args.save, "--save")
    tier = Tier[args.tier]
    library = ModelLibrary({tier: getattr(cfg.models, tier.key)}, cfg.inference)  # the one tier asked for
    unreadable = 0
    for result in detect(library, tier, images, args.save):
        unreadable += bool(result.error)
        print(json.dumps(result.to_dict()) if args.json else result.line(), flush=True)
    if args.save is not None:
        print(f"annotated images in {args.save}", file=sys.stderr)
    return EX_DATAERR if unreadable else 0


def cmd_version(_args: argparse.Namespace) -> int:
    print(f"rams {__version__}")
    return 0


@stdout_guard  # `rams info DIR | head`: exit 141, no traceback (command.py)
def main(argv: Sequence[str] | None = None) -> int:
    argv = list(sys.argv[1:] if argv is None else argv)
    if argv and argv[0] in DELEGATED_HELP:
        return _delegated(argv[0])(argv[1:])
    args = build_parser().parse_args(argv)
    try:
        handler: Callable[[argparse.Namespace], int] = args.handler
        return handler(args)
    except RamsError as exc:  # each error type carries its sysexits code (errors.py)
        print(f"error: {redact(str(exc))}", file=sys.stderr)
        return exc.exit_code
    except KeyboardInterrupt:
        return EX_INTERRUPTED
    except BrokenPipeError:  # stdout's reader has gone: stdout_guard ends quietly
        raise
    except Exception:  # a bug: the traceback, and 70 rather than Python's 1
        print(redact(traceback.format_exc()), end="", file=sys.stderr)
        return EX_SOFTWARE


if __name__ == "__main__":  # pragma: no cover
    sys.exit(main())
