"""What the controller's sensors and the motor drive are like: settings, and the named presets.

`SensorSettings` describe each measured channel (joint angle, velocity, acceleration, torque);
`ActuatorSettings` the drive (current limit, the motor's true Kt against the one the controller
assumes, the current loop's lag, a pure delay). Both default to today's ideal arm, the `ideal`
preset, so that a scenario without them is the paper's experiment bit for bit. The `lab` preset
is a plausible laboratory arm; every number is stated with its source or rationale below, and was
chosen before any run with it.
"""

from __future__ import annotations

import math
from collections.abc import Callable
from dataclasses import dataclass
from typing import Any

import mujoco

from afc_mujoco.parameters import Parameters, param

ANGLE_SOURCES = ("exact", "encoder")
VELOCITY_SOURCES = ("tachometer", "difference", "observer")
ACCELERATION_ESTIMATORS = ("difference", "lowpass", "observer")


@dataclass(frozen=True, kw_only=True)
class SensorSettings(Parameters):
    """The measurement chain from the simulated arm to every controller (per joint, every control instant).

    angle: the exact angle, or an encoder of `encoder_counts_per_rev` (rounded to the nearest count),
    plus Gaussian noise and a bias. velocity: a tachometer (the exact velocity plus noise), the
    difference of two measured angles over a control period, or the α-β-γ observer on the measured
    angle. acceleration: the difference of two measured velocities over a period (today's Δq̇/h
    with a tachometer), that difference through `acceleration_order` first-order low-pass sections
    at `acceleration_cutoff_hz`, or the observer's. torque: the joint-torque sensor plus noise and a
    bias, through `torque_order` first-order sections at `torque_cutoff_hz` (order 0: none), and,
    with `matched_filter`, through the acceleration's low-pass as well, so that Td* = Tq − IN·θ̈
    compares two signals filtered alike. Every
    channel can be `delay_periods` control periods late. Noise is drawn from each scenario's own
    stream, seeded by `seed`: the same seed gives the same numbers, alone or in any batch.
    """

    part = "sensors"
    angle: str = param("exact", choices=ANGLE_SOURCES, help="joint-angle sensor")
    encoder_counts_per_rev: int = param(8192, unit="counts/rev", low=1, high=2**31,
                                        help="encoder resolution (angle = encoder)")
    angle_noise_rad: float = param(0.0, unit="rad", low=0.0, high=1.0, help="angle noise σ")
    angle_bias_rad: float = param(0.0, unit="rad", low=-1.0, high=1.0, help="angle bias")
    velocity: str = param("tachometer", choices=VELOCITY_SOURCES, help="joint-velocity measurement")
    velocity_noise_rad_s: float = param(0.0, unit="rad/s", low=0.0, high=100.0,
                                        help="velocity noise σ (velocity = tachometer)")
    acceleration: str = param("difference", choices=ACCELERATION_ESTIMATORS, help="joint-acceleration estimator")
    acceleration_cutoff_hz: float = param(100.0, unit="Hz", low=0.0, low_open=True,
                                          help="low-pass cutoff (acceleration = lowpass)")
    acceleration_order: int = param(2, unit="-", low=1, high=8, help="low-pass sections (acceleration = lowpass)")
    observer_bandwidth_hz: float = param(50.0, unit="Hz", low=0.0, low_open=True,
                                         help="α-β-γ observer bandwidth (critically damped; velocity or "
                                              "acceleration = observer)")
    torque_noise_nm: float = param(0.0, unit="N m", low=0.0, high=1e3, help="torque-sensor noise σ")
    torque_bias_nm: float = param(0.0, unit="N m", low=-1e3, high=1e3, help="torque-sensor bias")
    torque_cutoff_hz: float = param(200.0, unit="Hz", low=0.0, low_open=True,
                                    help="torque-sensor low-pass cutoff (torque_order > 0)")
    torque_order: int = param(0, unit="-", low=0, high=8, help="torque-sensor low-pass sections (0: none)")
    matched_filter: bool = param(False, help="pass the torque through the acceleration's low-pass too (acceleration "
                                             "= lowpass), as a disturbance observer's Q-filter acts on both")
    delay_periods: int = param(0, unit="periods", low=0, high=10_000, help="measurement delay, whole control periods")
    seed: int = param(0, unit="-", low=0, high=2**63 - 1, help="seed of this scenario's noise")

    @property
    def ideal(self) -> bool:
        """Whether the chain is today's: exact angle and tachometer, Δq̇/h, exact torque, no delay."""
        return self == SensorSettings(seed=self.seed)

    @property
    def noisy(self) -> bool:
        """Whether any channel draws noise."""
        return self.angle_noise_rad > 0 or self.velocity_noise_rad_s > 0 or self.torque_noise_nm > 0

    def unused(self) -> list[str]:
        """The settings given other than their defaults that this chain does not use (`USED_ONLY_WITH`)."""
        default, values = SensorSettings().values(), self.values()
        return [name for name, rule in USED_ONLY_WITH.items() if values[name] != default[name] and not rule.holds(values)]

    def cutoffs_hz(self) -> dict[str, float]:
        """The low-pass cutoffs this chain uses, by parameter name."""
        cutoffs = {}
        if self.acceleration == "lowpass":
            cutoffs["acceleration_cutoff_hz"] = self.acceleration_cutoff_hz
        if "observer" in (self.velocity, self.acceleration):
            cutoffs["observer_bandwidth_hz"] = self.observer_bandwidth_hz
        if self.torque_order > 0:
            cutoffs["torque_cutoff_hz"] = self.torque_cutoff_hz
        return cutoffs


@dataclass(frozen=True)
class UsedOnlyWith:
    """When a sensor setting acts: `holds` of the chain's values by name; `text` says it; `example` is one choice of
    the others with which it does (to check a value of the setting on its own)."""

    text: str
    holds: Callable[[dict[str, Any]], bool]
    example: dict[str, Any]


_LOWPASS = UsedOnlyWith("sensors.acceleration = lowpass", lambda s: s["acceleration"] == "lowpass",
                        {"acceleration": "lowpass"})
# The settings that act only with some choice of another: elsewhere they have no effect, so that a value given for
# one there is an error, not a no-op.
USED_ONLY_WITH: dict[str, UsedOnlyWith] = {
    "encoder_counts_per_rev": UsedOnlyWith("sensors.angle = encoder", lambda s: s["angle"] == "encoder",
                                           {"angle": "encoder"}),
    "velocity_noise_rad_s": UsedOnlyWith("sensors.velocity = tachometer", lambda s: s["velocity"] == "tachometer",
                                         {"velocity": "tachometer"}),
    "acceleration_cutoff_hz": _LOWPASS,
    "acceleration_order": _LOWPASS,
    "observer_bandwidth_hz": UsedOnlyWith("sensors.velocity or sensors.acceleration = observer",
                                          lambda s: "observer" in (s["velocity"], s["acceleration"]),
                                          {"acceleration": "observer"}),
    "torque_cutoff_hz": UsedOnlyWith("sensors.torque_order > 0", lambda s: s["torque_order"] > 0, {"torque_order": 1}),
    "matched_filter": _LOWPASS,
}


@dataclass(frozen=True, kw_only=True)
class ActuatorSettings(Parameters):
    """The motor drive between the controller's current command and the joint torque.

    current_limit_a: the drive saturates the command at ± this current (0: no limit); controllers
    are told the saturated command, so that their integrators do not wind up. kt_error: the
    motor's true Kt is (1 + kt_error) times the Kt the controller assumes. current_lag_s: the
    current loop as a first-order lag of this time constant, exact for the command held over each
    physics step (the simulation loop applies it: MuJoCo's `filter` dynamics under RK4 are unstable
    for a lag shorter than the step). delay_s: a pure delay of the applied current (MuJoCo's
    actuator `delay`).
    """

    part = "actuator"
    current_limit_a: float = param(0.0, unit="A", low=0.0, high=1e6, help="drive current limit (0: none)")
    kt_error: float = param(0.0, unit="-", low=-0.9, high=10.0,
                            help="relative error of the controller's Kt: true Kt = (1 + kt_error) Kt")
    current_lag_s: float = param(0.0, unit="s", low=0.0, high=10.0, help="current-loop lag time constant (0: none)")
    delay_s: float = param(0.0, unit="s", low=0.0, high=10.0, help="pure delay of the applied current (0: none)")

    @property
    def ideal(self) -> bool:
        """Whether the drive is today's: no limit, exact Kt, no lag, no delay."""
        return self == ActuatorSettings()

    def edit_arm(self, arm: mujoco.MjSpec) -> None:
        """The true Kt and the delay on each of the arm's motors (the limit and the lag are the loop's)."""
        timestep = arm.option.timestep
        for motor in arm.actuators:
            if self.kt_error != 0.0:
                motor.gear[0] = motor.gear[0] * (1.0 + self.kt_error)
            if self.delay_s > 0.0:
                motor.delay = self.delay_s
                motor.nsample = int(round(self.delay_s / timestep)) + 2


# The `lab` preset (chosen before any run with it; README "Does AFC survive real sensors?"):
# - angle: a 2,048-line optical encoder read in quadrature, 8,192 counts/rev at the joint
#   (e.g. HEDS-5540 class encoders): 0.77 mrad per count; no analogue noise beyond quantisation.
# - velocity: differenced encoder, as a drive does without a tachometer.
# - acceleration: the differenced velocity through a 2nd-order low-pass at 100 Hz: a decade above
#   the path's 0.32 Hz and the harmonic's 0.8 Hz, a fifth of the 500 Hz Nyquist rate at 1 kHz.
# - torque: a strain-gauge joint-torque sensor of 20 N m full scale with ±0.1 % FS noise (σ = 0.02
#   N m) and zero offset (bias 0.02 N m), through its amplifier's 1st-order 200 Hz low-pass.
# - one control period of measurement delay (sample, compute, then apply).
# - drive: 50 A peak (the paper's 10 N m disturbance alone needs 38 A at Kt = 0.263 N m/A), a
#   current loop of 1 kHz bandwidth (τ = 1/(2π·1 kHz) = 0.16 ms), and a motor 10 % weaker than
#   its datasheet Kt (a common catalogue tolerance).
PRESETS: dict[str, tuple[SensorSettings, ActuatorSettings]] = {
    "ideal": (SensorSettings(), ActuatorSettings()),
    "lab": (
        SensorSettings(angle="encoder", encoder_counts_per_rev=8192, velocity="difference", acceleration="lowpass",
                       acceleration_cutoff_hz=100.0, acceleration_order=2, torque_noise_nm=0.02,
                       torque_bias_nm=0.02, torque_cutoff_hz=200.0, torque_order=1, delay_periods=1),
        ActuatorSettings(current_limit_a=50.0, kt_error=-0.1, current_lag_s=1.0 / (2.0 * math.pi * 1000.0)),
    ),
}
