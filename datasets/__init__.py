"""The world and the data contracts of fastslam-bench.

Imports nothing of the rest of the project. See ``docs/architecture.md`` ("The world") and the README.
"""

from .angles import circular_mean, wrap_angle
from .courses import BUILTIN_COURSES, Course, default_course, is_builtin_course, load_course
from .errors import (
    BenchError,
    ConfigError,
    CourseFormatError,
    DataFormatError,
    EstimateFormatError,
    LogFormatError,
)
from .estimate import Estimate, config_dict, load_estimate, save_estimate, validate_estimate
from .logfile import Log, load_log, save_log, validate_log
from .models import (
    BicycleModel,
    UnicycleModel,
    inverse_observe,
    inverse_observe_jacobians,
    motion_model_from_header,
    observe,
    observe_jacobians,
)
from .simulator import simulate
from .world import NOMINAL, REGIMES, Noise, Regime, Sensor, Vehicle, get_regime, make_regime, with_assumed

__all__ = [
    "BUILTIN_COURSES", "NOMINAL", "REGIMES", "BenchError", "BicycleModel", "ConfigError", "Course",
    "CourseFormatError", "DataFormatError", "Estimate", "EstimateFormatError", "Log", "LogFormatError", "Noise",
    "Regime", "Sensor", "UnicycleModel", "Vehicle", "circular_mean", "config_dict", "default_course", "get_regime",
    "inverse_observe", "inverse_observe_jacobians", "is_builtin_course", "load_course", "load_estimate", "load_log",
    "make_regime",
    "motion_model_from_header", "observe", "observe_jacobians", "save_estimate", "save_log", "simulate",
    "validate_estimate", "validate_log", "wrap_angle", "with_assumed",
]
