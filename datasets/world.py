"""The simulated world's configuration: vehicle, sensor, noise and noise regimes.

Defaults are Bailey's simulator's (full-size car, not the seed paper's scaled-down robot; see the
README). Units are SI; degrees appear only in the ``*_deg`` constructors.
"""

from __future__ import annotations

import math
from dataclasses import asdict, dataclass, field, replace

import numpy as np

from .errors import ConfigError, require_positive
from .limits import SCALE_RANGE
from .models import BicycleModel


@dataclass(frozen=True)
class Vehicle:
    """Bailey's car-like vehicle and its waypoint controller."""

    speed: float = 3.0  # m/s
    wheelbase: float = 4.0  # m
    max_steer: float = math.radians(30.0)  # rad
    steer_rate: float = math.radians(20.0)  # rad/s
    dt: float = 0.025  # s, one control step
    at_waypoint: float = 1.0  # m, waypoint switching distance
    model: str = "bicycle"

    def motion_model(self) -> BicycleModel:
        return BicycleModel(wheelbase=self.wheelbase, dt=self.dt)

    def header(self) -> dict:
        return {
            "model": self.model,
            "wheelbase": self.wheelbase,
            "speed": self.speed,
            "max_steer": self.max_steer,
            "steer_rate": self.steer_rate,
            "dt": self.dt,
        }


@dataclass(frozen=True)
class Sensor:
    """Range-bearing sensor: sees landmarks within ``max_range`` and |bearing| < fov / 2."""

    max_range: float = 30.0  # m
    fov: float = math.pi  # rad, full width (pi = the forward half-plane)
    observe_every: int = 8  # control steps between scans (8 x 0.025 s = 0.2 s)

    def header(self) -> dict:
        return {"max_range": self.max_range, "fov": self.fov, "observe_every": self.observe_every}


@dataclass(frozen=True)
class Noise:
    """Standard deviations: controls (sigma_v, sigma_g) and measurements (sigma_r, sigma_b), SI units.

    For the bicycle model the controls are (speed m/s, steering rad); for the unicycle model they are
    (speed m/s, turn rate rad/s). The noise is per control step, independent between steps.
    """

    sigma_v: float
    sigma_g: float
    sigma_r: float
    sigma_b: float

    @classmethod
    def from_deg(cls, sigma_v, sigma_g_deg, sigma_r, sigma_b_deg) -> Noise:
        return cls(sigma_v, math.radians(sigma_g_deg), sigma_r, math.radians(sigma_b_deg))

    @property
    def Q(self) -> np.ndarray:
        """Control covariance (2, 2)."""
        return np.diag([self.sigma_v**2, self.sigma_g**2])

    @property
    def R(self) -> np.ndarray:
        """Measurement covariance (2, 2)."""
        return np.diag([self.sigma_r**2, self.sigma_b**2])

    def scaled(self, motion: float = 1.0, sensor: float = 1.0) -> Noise:
        return Noise(self.sigma_v * motion, self.sigma_g * motion, self.sigma_r * sensor, self.sigma_b * sensor)

    def as_dict(self) -> dict:
        return asdict(self)

    @classmethod
    def from_dict(cls, d: dict) -> Noise:
        """From a log header's noise entry; an se2_increment log gives no control sigmas (its control
        noise is the per-step ``control_cov``), and they are then NaN."""
        return cls(float(d.get("sigma_v", math.nan)), float(d.get("sigma_g", math.nan)), float(d["sigma_r"]),
                   float(d["sigma_b"]))


#: The seed paper's noise: sigma_V 0.3 m/s, sigma_G 3 deg, sigma_r 0.1 m, sigma_b 1 deg.
NOMINAL = Noise.from_deg(0.3, 3.0, 0.1, 1.0)


@dataclass(frozen=True)
class Regime:
    """A noise regime: the noise the world has and the noise the estimators are told."""

    name: str
    true: Noise
    assumed: Noise
    motion_scale: float = 1.0
    sensor_scale: float = 1.0
    inflation: float = 1.0
    meta: dict = field(default_factory=dict, compare=False)
    clutter: float = 0.0  # false returns per scan (Poisson mean)
    detection_probability: float = 1.0  # each landmark in view is measured with this probability
    course: str | None = None  # a built-in course the regime prescribes (``ambiguous``), else the caller's

    def header(self) -> dict:
        h = {
            "name": self.name,
            "motion_scale": self.motion_scale,
            "sensor_scale": self.sensor_scale,
            "inflation": self.inflation,
        }
        # only when set, so that the header of a regime without them is what it always was
        if self.clutter != 0.0:
            h["clutter"] = self.clutter
        if self.detection_probability != 1.0:
            h["detection_probability"] = self.detection_probability
        if self.course is not None:
            h["course"] = self.course
        return h


#: Named regimes: (motion scale, sensor scale) of the nominal noise. Names are part of the interface.
REGIMES = {
    "nominal": (1.0, 1.0),
    "high_motion": (3.0, 1.0),
    "very_high_motion": (6.0, 1.0),
    "precise_sensor": (1.0, 0.2),
    "cluttered": (1.0, 1.0),
    "ambiguous": (1.0, 1.0),
}
#: What the named regimes set beyond the noise scales (for unknown data association).
REGIME_WORLD = {
    "cluttered": {"clutter": 2.0, "detection_probability": 0.9},
    "ambiguous": {"course": "ambiguous"},
}


def check_clutter(clutter, detection_probability, prefix: str = "") -> None:
    """ConfigError naming the option for a negative/non-finite clutter rate or P outside (0, 1]."""
    from .limits import MAX_CLUTTER

    if isinstance(clutter, bool) or not (isinstance(clutter, int | float) and math.isfinite(clutter)
                                         and clutter >= 0):
        raise ConfigError(f"must be a non-negative finite number of false returns per scan, got {clutter!r}",
                          field=f"{prefix}clutter")
    if clutter > MAX_CLUTTER:
        raise ConfigError(f"{clutter!r} false returns per scan is above the limit of {MAX_CLUTTER} "
                          "(datasets.limits.MAX_CLUTTER)", field=f"{prefix}clutter")
    pd = detection_probability
    if isinstance(pd, bool) or not (isinstance(pd, int | float) and 0 < pd <= 1):
        raise ConfigError(f"must be a probability in (0, 1], got {pd!r}", field=f"{prefix}detection_probability")


def make_regime(
    motion_scale: float = 1.0,
    sensor_scale: float = 1.0,
    inflation: float = 1.0,
    name: str | None = None,
    base: Noise = NOMINAL,
    clutter: float = 0.0,
    detection_probability: float = 1.0,
    course: str | None = None,
) -> Regime:
    """A regime from scale factors of the nominal noise; ``inflation`` scales the assumed sigmas;
    ``clutter`` (false returns per scan), ``detection_probability`` and ``course`` as in :class:`Regime`.
    Each factor must lie in ``datasets.limits.SCALE_RANGE`` (1e-6..1e3)."""
    check_clutter(clutter, detection_probability)
    for key, val in (("motion_scale", motion_scale), ("sensor_scale", sensor_scale), ("inflation", inflation)):
        require_positive(val, key)
        if not SCALE_RANGE[0] <= val <= SCALE_RANGE[1]:
            raise ConfigError(f"{val!r} outside the documented bounds [{SCALE_RANGE[0]:g}, {SCALE_RANGE[1]:g}] "
                              "(datasets.limits)", field=key)
    true = base.scaled(motion_scale, sensor_scale)
    assumed = true.scaled(inflation, inflation)
    if name is None:
        name = f"motion_x{motion_scale:g}_sensor_x{sensor_scale:g}"
        if inflation != 1.0:
            name += f"_infl_x{inflation:g}"
    return Regime(name, true, assumed, float(motion_scale), float(sensor_scale), float(inflation),
                  clutter=float(clutter), detection_probability=float(detection_probability), course=course)


def get_regime(name: str, inflation: float = 1.0) -> Regime:
    """A named regime (``nominal``, ``high_motion``, ``very_high_motion``, ``precise_sensor``;
    ``cluttered``: nominal noise, 2 false returns per scan, detection probability 0.9; ``ambiguous``:
    nominal noise on the built-in ``ambiguous`` course, landmarks in pairs 1-2 m apart)."""
    if name not in REGIMES:
        raise ConfigError(f"unknown regime {name!r} (known: {', '.join(REGIMES)})", field="regime")
    m, s = REGIMES[name]
    return make_regime(m, s, inflation, name=name if inflation == 1.0 else f"{name}_infl_x{inflation:g}",
                       **REGIME_WORLD.get(name, {}))


def with_assumed(regime: Regime, assumed: Noise) -> Regime:
    """The same world noise, told to the estimators differently (negative controls, real data)."""
    return replace(regime, assumed=assumed)
