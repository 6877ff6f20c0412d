"""RAMS: resource-adaptive, detection-conditioned model switching for edge perception.

The stable public API is re-exported here.
"""

__version__ = "0.1.0"

from .config import Config, load_config
from .controller import Controller, StepResult, TierSwitch
from .errors import ConfigError, ModelError, RamsError
from .models import InferenceResult, Latency, ModelLibrary
from .policies import make_policy
from .pressure import PressureSample, pressure_index
from .tiers import Tier
from .yolo import Detection

__all__ = ["Config", "ConfigError", "Controller", "Detection", "InferenceResult", "Latency",
           "ModelError", "ModelLibrary", "PressureSample", "RamsError", "StepResult", "Tier",
           "TierSwitch", "load_config", "make_policy", "pressure_index", "__version__"]
