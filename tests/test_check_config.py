"""`rams check-config`: says which file it checked, and proves the tier models load."""

import sys

import pytest

from assets import dev_sets

from rams_daemon import config as config_module
from rams_daemon.cli import main
from rams_daemon.logsetup import configure


@pytest.fixture(autouse=True)
def _logs_back_to_the_real_stderr():
    """main() configures logging to the stderr of the moment (capsys's): point it back afterwards."""
    yield
    configure("warning", "console", sys.__stderr__)


@pytest.fixture
def no_default_file(tmp_path, monkeypatch):
    missing = tmp_path / "etc" / "rams.toml"
    monkeypatch.setattr(config_module, "DEFAULT_CONFIG_PATH", missing)
    monkeypatch.delenv("RAMS_CONFIG", raising=False)
    return missing


def test_no_file_at_the_default_path_says_so(no_default_file, capsys):
    assert main(["check-config", "--no-models"]) == 0
    out = capsys.readouterr().out
    assert out.strip() == f"no {no_default_file}; built-in defaults"
    assert "OK" not in out


def test_a_file_that_exists_is_named(tmp_path, capsys):
    path = tmp_path / "rams.toml"
    path.write_text('[policy]\nname = "threshold"\n')
    assert main(["check-config", str(path), "--no-models"]) == 0
    assert capsys.readouterr().out.strip() == f"{path}: OK"


def test_models_are_loaded_by_default(tmp_path, capsys, no_default_file):
    sets = dev_sets(tmp_path)
    assert main(["check-config", *sets]) == 0
    out = capsys.readouterr().out.splitlines()
    assert out[0] == f"no {no_default_file}; built-in defaults with --set overrides"
    assert [line.split(":")[0] for line in out[1:]] == ["models.nano", "models.small", "models.medium"]
    assert all(line.endswith("loads (CPUExecutionProvider)") for line in out[1:])


def test_a_missing_or_broken_model_is_exit_78_naming_it(tmp_path, capsys, no_default_file):
    sets = dev_sets(tmp_path)
    gone = tmp_path / "gone.onnx"
    config = tmp_path / "rams.toml"
    config.write_text("")
    assert main(["check-config", str(config), *sets, "--set", f'models.small.path="{gone}"']) == 78
    out, err = capsys.readouterr()
    assert f"models.small.path: tier SMALL: model file not found: {gone}" in err
    assert "OK" not in out  # one verdict: the error, not "OK" first
    junk = tmp_path / "junk.onnx"
    junk.write_bytes(b"not a model")
    assert main(["check-config", *sets, "--set", f'models.medium.path="{junk}"']) == 78
    assert f"models.medium.path: tier MEDIUM: cannot load model {junk}" in capsys.readouterr().err
    # --no-models skips the check: the file is still valid configuration
    assert main(["check-config", *sets, "--set", f'models.small.path="{gone}"', "--no-models"]) == 0


def test_without_any_onnx_runtime_the_error_says_which_to_install(tmp_path):
    import subprocess

    # onnxruntime is an extra (cpu or gpu wheel): a bare install must say so, not raise deep inside
    code = (
        "import sys; sys.modules['onnxruntime'] = None\n"
        "from rams_daemon.cli import main\n"
        "sys.exit(main(['check-config', '/dev/null']))"
    )
    res = subprocess.run([sys.executable, "-c", code], capture_output=True, text=True)
    assert res.returncode == 69, res.stderr
    assert "ONNX Runtime is not installed: pip install 'rams-daemon[cpu]'" in res.stderr
    assert "--ort-wheel" in res.stderr and "Traceback" not in res.stderr
