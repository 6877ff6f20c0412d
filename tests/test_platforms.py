"""raspi/ and jetson/ overlays, their camera pipelines, and the install script."""

import json
import re
import shutil
import subprocess
from pathlib import Path

import pytest

from assets import RAMS

from rams_daemon import load_config
from rams_daemon.sources.gst import load_gst, parse_pipeline, pipeline_description

REPO = Path(__file__).resolve().parent.parent
OVERLAYS = {"raspi": REPO / "raspi" / "rams.toml", "jetson": REPO / "jetson" / "rams.toml"}
# Platform elements that cannot exist on this machine, and what stands in for them.
STAND_INS = {"libcamerasrc": "videotestsrc", "nvarguscamerasrc": "videotestsrc", "nvvidconv": "videoconvert"}


@pytest.mark.parametrize("name", list(OVERLAYS))
def test_overlays_check_config(name):
    res = subprocess.run(
        [*RAMS, "check-config", str(OVERLAYS[name]), "--no-models"],
        capture_output=True,
        text=True,
    )
    assert res.returncode == 0, res.stderr


def test_raspi_overlay_contents():
    cfg = load_config(OVERLAYS["raspi"])
    assert cfg.source.uri.startswith("gst:libcamerasrc ! ") and "format=BGRx" in cfg.source.uri
    assert cfg.source.fallback_uris == ["v4l2:///dev/video0"]
    assert cfg.monitor.temp_sensor == "psutil:cpu_thermal" and cfg.inference.intra_op_threads == 4
    assert cfg.monitor.throttle == "pressure"


def test_jetson_overlay_contents():
    cfg = load_config(OVERLAYS["jetson"])
    assert cfg.source.uri.startswith("gst:nvarguscamerasrc ! ")
    for tier in ("nano", "small", "medium"):
        m = getattr(cfg.models, tier)
        assert m.providers[0] == "TensorrtExecutionProvider" and m.fallback_providers[-1] == "CPUExecutionProvider"
        assert m.input_size == {"nano": 320, "small": 416, "medium": 640}[tier]


def _stand_in(desc: str, gst) -> str:
    for elem, sub in STAND_INS.items():
        if gst.ElementFactory.find(elem) is None:
            desc = re.sub(rf"\b{elem}\b", sub, desc)
    if gst.ElementFactory.find("nvvidconv") is None:
        desc = desc.replace("(memory:NVMM)", "")
    return desc


@pytest.mark.parametrize("name", list(OVERLAYS))
def test_overlay_pipelines_parse(name):
    pytest.importorskip("gi", reason="python3-gi (Debian) is needed for gst: sources")
    gst = load_gst()
    uri = load_config(OVERLAYS[name]).source.uri
    desc = pipeline_description(uri[len("gst:") :])
    assert desc.endswith("! appsink")  # the overlay brings its own appsink
    pipeline = parse_pipeline(_stand_in(desc, gst))
    names = []
    it = pipeline.iterate_elements()
    while True:
        ok, elem = it.next()
        if ok != gst.IteratorResult.OK:
            break
        names.append(elem.get_factory().get_name())
    assert "appsink" in names and "videoconvert" in names


def test_overlay_pipeline_runs_with_stand_ins(tmp_path):
    pytest.importorskip("gi", reason="python3-gi (Debian) is needed for gst: sources")
    from rams_daemon.sources import GstSource

    gst = load_gst()
    desc = _stand_in(load_config(OVERLAYS["raspi"]).source.uri[4:], gst)
    src = GstSource(desc.replace("videotestsrc", "videotestsrc is-live=true num-buffers=2", 1))
    src.open()
    assert src.read().shape == (720, 1280, 3)
    src.close()


def install(*args, env=None):
    return subprocess.run(
        ["bash", str(REPO / "tools" / "install.sh"), *args], capture_output=True, text=True, env=env, timeout=600
    )


@pytest.mark.slow
def test_install_into_scratch_paths_and_verify_unit(tmp_path):
    t = tmp_path
    args = [
        "--platform",
        "raspi",
        "--prefix",
        f"{t}/opt/rams",
        "--sysconfdir",
        f"{t}/etc",
        "--unitdir",
        f"{t}/units",
        "--statedir",
        f"{t}/var/lib/rams",
        "--bindir",
        f"{t}/bin",
    ]
    models = t / "models"
    models.mkdir()
    (models / "yolov8n-320.onnx").write_bytes(b"onnx")
    res = install(*args, "--models", str(models))
    assert res.returncode == 0, res.stderr[-3000:]
    assert "systemctl daemon-reload && systemctl enable --now rams" in res.stdout
    assert (t / "bin" / "rams").resolve() == (t / "opt/rams/venv/bin/rams").resolve()  # on PATH
    assert f"1 model(s) from {models} copied" in res.stdout and "put the tier models" not in res.stdout
    unit = t / "units" / "rams.service"
    assert f"ExecStart={t}/opt/rams/venv/bin/rams run --config {t}/etc/rams.toml" in unit.read_text()
    assert (t / "etc" / "rams.toml").read_text() == OVERLAYS["raspi"].read_text()
    assert (t / "opt/rams/share/rams/rams.toml.example").is_file()
    assert (t / "var/lib/rams/models").is_dir()
    if shutil.which("systemd-analyze"):
        v = subprocess.run(["systemd-analyze", "verify", str(unit)], capture_output=True, text=True)
        assert v.returncode == 0, v.stderr
    # a second install keeps the user's configuration
    (t / "etc" / "rams.toml").write_text('[policy]\nname = "threshold"\n')
    assert install(*args).returncode == 0
    assert (t / "etc" / "rams.toml").read_text() == '[policy]\nname = "threshold"\n'
    # uninstall keeps recordings unless asked
    rec = t / "var/lib/rams/recordings"
    rec.mkdir()
    (rec / "rams-h-x-0001.mcap").write_bytes(b"x")
    assert install("--uninstall", *args[2:]).returncode == 0
    assert not (t / "opt/rams").exists() and not unit.exists() and (rec / "rams-h-x-0001.mcap").exists()
    assert not (t / "bin" / "rams").is_symlink()
    assert install("--uninstall", "--purge", *args[2:]).returncode == 0
    assert not (t / "var/lib/rams").exists() and not (t / "etc" / "rams.toml").exists()


def fake_gpu_wheel(folder: Path) -> Path:
    """A tiny wheel named as the Jetson Zoo's: distribution onnxruntime-gpu, module onnxruntime."""
    import base64
    import hashlib
    import zipfile

    files = {
        "onnxruntime/__init__.py": '__version__ = "1.99.0"\n'
        "def get_available_providers():\n"
        '    return ["CUDAExecutionProvider", "CPUExecutionProvider"]\n',
        "onnxruntime_gpu-1.99.0.dist-info/METADATA": "Metadata-Version: 2.1\nName: onnxruntime-gpu\nVersion: 1.99.0\n",
        "onnxruntime_gpu-1.99.0.dist-info/WHEEL": "Wheel-Version: 1.0\nGenerator: rams-test\n"
        "Root-Is-Purelib: true\nTag: py3-none-any\n",
    }

    def digest(text):
        return base64.urlsafe_b64encode(hashlib.sha256(text.encode()).digest()).rstrip(b"=").decode()

    record = [f"{name},sha256={digest(text)},{len(text.encode())}" for name, text in files.items()]
    record.append("onnxruntime_gpu-1.99.0.dist-info/RECORD,,")
    files["onnxruntime_gpu-1.99.0.dist-info/RECORD"] = "\n".join(record) + "\n"
    wheel = folder / "onnxruntime_gpu-1.99.0-py3-none-any.whl"
    with zipfile.ZipFile(wheel, "w") as zf:
        for name, text in files.items():
            zf.writestr(name, text)
    return wheel


def staged_packages(root: Path) -> dict:
    res = subprocess.run(
        [str(root / "opt/rams/venv/bin/python"), "-m", "pip", "list", "--format=json"],
        capture_output=True,
        text=True,
        check=True,
    )
    return {p["name"].lower(): p["version"] for p in json.loads(res.stdout)}


def files_naming(root: Path, text: str) -> list[Path]:
    needle = text.encode()
    return [p for p in root.rglob("*") if p.is_file() and not p.is_symlink() and needle in p.read_bytes()]


@pytest.mark.slow
def test_install_with_destdir(tmp_path):
    import os

    env = {**os.environ, "DESTDIR": str(tmp_path / "root")}
    res = install("--platform", "jetson", env=env)
    assert res.returncode == 0, res.stderr[-3000:]
    assert "no --ort-wheel given: CPU-only onnxruntime" in res.stderr
    root = tmp_path / "root"
    unit = (root / "etc/systemd/system/rams.service").read_text()
    assert "ExecStart=/opt/rams/venv/bin/rams run --config /etc/rams.toml" in unit  # final paths inside
    assert (root / "etc/rams.toml").read_text() == OVERLAYS["jetson"].read_text()
    assert (root / "opt/rams/venv/bin/rams").exists() and (root / "var/lib/rams/models").is_dir()
    assert os.readlink(root / "usr/local/bin/rams") == "/opt/rams/venv/bin/rams"  # the final path
    # the scripts run from /opt/rams once the staged tree is in place: no file names the staging root
    assert (root / "opt/rams/venv/bin/rams").read_text().splitlines()[0] == "#!/opt/rams/venv/bin/python"
    assert files_naming(root, str(root)) == []  # before: every script's shebang, pyvenv.cfg, each .pyc
    assert "onnxruntime" in staged_packages(root)

    # the GPU wheel replaces the CPU one (both installed lose the CUDA provider)
    wheel = fake_gpu_wheel(tmp_path)
    res = install("--platform", "jetson", "--ort-wheel", str(wheel), env=env)
    assert res.returncode == 0, res.stderr[-3000:]
    packages = staged_packages(root)
    assert packages.get("onnxruntime-gpu") == "1.99.0" and "onnxruntime" not in packages
    assert files_naming(root, str(root)) == []
    bad = install("--platform", "jetson", "--ort-wheel", str(tmp_path / "onnxruntime-1.0-py3-none-any.whl"), env=env)
    assert bad.returncode == 2 and "expected an onnxruntime_gpu-*.whl file" in bad.stderr
