from assets import dev_models

from rams_daemon import ModelLibrary, Tier
from rams_daemon.config import InferenceConfig, ModelConfig, TensorRTConfig
from rams_daemon.models import with_options
from rams_daemon.tensorrt import engine_cache_dir, engine_cache_key, provider_options, tensorrt_version


class FakeLib:
    def __init__(self, v):
        self.v = v

    def getInferLibVersion(self):
        return self.v


def test_version_from_libnvinfer():
    assert tensorrt_version(lambda name: FakeLib(8602)) == "8.6.2"  # JetPack 6.0 DP (TensorRT 8.6)
    assert tensorrt_version(lambda name: FakeLib(100300)) == "10.3.0"  # JetPack 6.1+

    def missing(name):
        raise OSError(name)

    assert tensorrt_version(missing) is None


def test_cache_key_covers_version_model_size_precision():
    base = engine_cache_key("ab" * 32, 640, "fp16", "8.6.2")
    assert base == f"{'ab' * 8}-640-fp16-trt8.6.2"
    others = {
        engine_cache_key("cd" * 32, 640, "fp16", "8.6.2"),
        engine_cache_key("ab" * 32, 416, "fp16", "8.6.2"),
        engine_cache_key("ab" * 32, 640, "fp32", "8.6.2"),
        engine_cache_key("ab" * 32, 640, "fp16", "10.3.0"),
    }
    assert base not in others and len(others) == 4


def test_changed_tensorrt_version_invalidates_the_cache(tmp_path):
    model = dev_models()[Tier.NANO][0]
    cfg = TensorRTConfig(engine_cache_dir=str(tmp_path))
    old = engine_cache_dir(tmp_path, model, 320, cfg, "8.6.2")
    (old / "engine.trt").write_bytes(b"old engine")
    assert engine_cache_dir(tmp_path, model, 320, cfg, "8.6.2") == old and (old / "engine.trt").exists()
    new = engine_cache_dir(tmp_path, model, 320, cfg, "10.3.0")
    assert new != old and not old.exists() and new.is_dir() and not any(new.iterdir())
    other_size = engine_cache_dir(tmp_path, model, 416, cfg, "10.3.0")
    assert new.exists() and other_size.exists()  # other input sizes are not stale


def test_provider_options():
    opts = provider_options(__import__("pathlib").Path("/c"), TensorRTConfig(fp16=False, workspace_mb=2))
    assert opts["trt_fp16_enable"] == "False" and opts["trt_engine_cache_path"] == "/c"
    assert opts["trt_max_workspace_size"] == str(2 * 1024 * 1024)


def test_with_options_gives_tensorrt_its_cache(tmp_path):
    model = dev_models()[Tier.NANO][0]
    inf = InferenceConfig(tensorrt=TensorRTConfig(engine_cache_dir=str(tmp_path)))
    out = with_options(["TensorrtExecutionProvider", "CUDAExecutionProvider", "CPUExecutionProvider"], model, 320, inf)
    assert out[0][0] == "TensorrtExecutionProvider" and out[0][1]["trt_engine_cache_path"].startswith(str(tmp_path))
    assert out[1:] == ["CUDAExecutionProvider", "CPUExecutionProvider"]


def test_missing_tensorrt_falls_back_with_a_warning(tmp_path):
    path, size = dev_models()[Tier.NANO]
    cfg = ModelConfig(
        path=str(path),
        input_size=size,
        providers=["TensorrtExecutionProvider", "CUDAExecutionProvider", "CPUExecutionProvider"],
        fallback_providers=["CUDAExecutionProvider", "CPUExecutionProvider"],
    )
    lib = ModelLibrary({Tier.NANO: cfg}, InferenceConfig(tensorrt=TensorRTConfig(engine_cache_dir=str(tmp_path))))
    assert lib.models[Tier.NANO].providers == ["CPUExecutionProvider"]
