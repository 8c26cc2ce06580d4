"""The measurement chain of a batch: what its controllers measure at each control instant.

`SensorChain.measure` takes the true signals of control instant j (angle, velocity, the
velocity difference over the last period, the joint-torque sensor's reading) and writes the
measured ones into its buffers `q`, `qd`, `qdd`, `torque` (n, joints), which the controllers'
`Measurement`s view. Per arm, as its `SensorSettings` say; noise comes from each arm's own
generator (`numpy.random.PCG64(seed)`), drawn in blocks, so an arm's numbers do not depend on the
batch it runs in.
"""

from __future__ import annotations

import math
from collections.abc import Sequence

import numpy as np

from afc_mujoco.sensors.filters import AlphaBetaGamma, LowpassCascade, lowpass_gain
from afc_mujoco.sensors.settings import SensorSettings

NOISE_BLOCK = 1024  # control instants of noise drawn at once per arm


class _Noise:
    """Standard normal samples (n, 3, joints) per control instant: angle, velocity, torque."""

    def __init__(self, seeds: Sequence[int], n_joints: int) -> None:
        self.generators = [np.random.Generator(np.random.PCG64(seed)) for seed in seeds]
        self.block = np.zeros((len(seeds), NOISE_BLOCK, 3, n_joints))
        self.row = NOISE_BLOCK

    def next(self) -> np.ndarray:
        if self.row == NOISE_BLOCK:
            for arm, generator in enumerate(self.generators):
                self.block[arm] = generator.standard_normal((NOISE_BLOCK, 3, self.block.shape[-1]))
            self.row = 0
        self.row += 1
        return self.block[:, self.row - 1]


def _column(settings: Sequence[SensorSettings], field: str) -> np.ndarray:
    return np.array([[float(getattr(s, field))] for s in settings])  # (n, 1)


def _modes(settings: Sequence[SensorSettings], field: str) -> list[tuple[str, np.ndarray]]:
    """The values of a choice field present in the batch, each with its (n, 1) arm mask."""
    values = [getattr(s, field) for s in settings]
    return [(v, np.array([[x == v] for x in values])) for v in dict.fromkeys(values)]


class SensorChain:
    """Measured angle, velocity, acceleration and torque of n arms (see the module docstring)."""

    def __init__(self, settings: Sequence[SensorSettings], n_joints: int, period_s: float, q0: np.ndarray,
                 qd0: np.ndarray) -> None:
        n = len(settings)
        self.period = period_s
        shape = (n, n_joints)
        self.q, self.qd, self.qdd, self.torque = (np.zeros(shape) for _ in range(4))  # what controllers see
        self.resolution = np.array([[2.0 * math.pi / s.encoder_counts_per_rev if s.angle == "encoder" else 0.0]
                                    for s in settings])
        self.encoder = self.resolution > 0.0
        self.angle_noise, self.angle_bias = _column(settings, "angle_noise_rad"), _column(settings, "angle_bias_rad")
        self.velocity_noise = _column(settings, "velocity_noise_rad_s")
        self.torque_noise, self.torque_bias = _column(settings, "torque_noise_nm"), _column(settings, "torque_bias_nm")
        self.velocity_modes = _modes(settings, "velocity")
        self.acceleration_modes = _modes(settings, "acceleration")
        self.noise = _Noise([s.seed for s in settings], n_joints) if any(s.noisy for s in settings) else None
        bandwidth = np.array([s.observer_bandwidth_hz for s in settings])
        uses_observer = any("observer" in (s.velocity, s.acceleration) for s in settings)
        # started one period before instant 0 (as last_angle): its first prediction is the state at instant 0
        self.observer = AlphaBetaGamma(bandwidth, period_s, q0 - period_s * qd0, qd0) if uses_observer else None
        self.acceleration_filter = LowpassCascade(
            lowpass_gain(np.array([s.acceleration_cutoff_hz for s in settings]), period_s),
            np.array([s.acceleration_order if s.acceleration == "lowpass" else 0 for s in settings]), n_joints)
        self.torque_filter = LowpassCascade(
            lowpass_gain(np.array([s.torque_cutoff_hz for s in settings]), period_s),
            np.array([s.torque_order for s in settings]), n_joints)
        self.matched_filter = LowpassCascade(
            lowpass_gain(np.array([s.acceleration_cutoff_hz for s in settings]), period_s),
            np.array([s.acceleration_order if s.acceleration == "lowpass" and s.matched_filter else 0
                      for s in settings]), n_joints)
        self.angle, self.velocity, self.difference, self.sensor = (np.zeros(shape) for _ in range(4))
        # The truth of each instant, for recordings: Δq̇/T of the true velocity and the sensor's true reading.
        self.true_qdd, self.true_torque, self.last_true_qd = np.zeros(shape), np.zeros(shape), qd0.copy()
        self.last_angle = q0 - period_s * qd0  # so that the first differenced velocity is about qd0
        self.last_velocity = qd0.copy()
        depth = max(s.delay_periods for s in settings) + 1
        self.delays = np.array([s.delay_periods for s in settings])
        self.history = np.zeros((depth, 4, *shape))  # ring of (angle, velocity, acceleration, torque)
        self.arms = np.arange(n)
        self.started = False

    def measure(self, j: int, q: np.ndarray, qd: np.ndarray, torque: np.ndarray) -> None:
        """Control instant j: true angle q, velocity qd (n, joints) and the torque sensor's reading."""
        np.subtract(qd, self.last_true_qd, out=self.true_qdd)
        self.true_qdd /= self.period
        if j == 0:
            self.true_qdd[...] = 0.0
        np.copyto(self.last_true_qd, qd)
        np.copyto(self.true_torque, torque)
        noise = self.noise.next() if self.noise is not None else None
        angle, velocity = self.angle, self.velocity
        np.add(q, self.angle_bias, out=angle)
        if noise is not None:
            angle += self.angle_noise * noise[:, 0]
        if self.encoder.any():
            np.copyto(angle, np.round(angle / np.where(self.encoder, self.resolution, 1.0)) * self.resolution,
                      where=self.encoder)
        if self.observer is not None:
            self.observer(angle)
        for mode, mask in self.velocity_modes:
            if mode == "tachometer":
                value = qd + self.velocity_noise * noise[:, 1] if noise is not None else qd
            elif mode == "difference":
                value = (angle - self.last_angle) / self.period
            else:
                value = self.observer.qd  # type: ignore[union-attr]
            np.copyto(velocity, value, where=mask)
        np.copyto(self.last_angle, angle)
        acceleration = self.difference
        np.subtract(velocity, self.last_velocity, out=acceleration)
        acceleration /= self.period
        if not self.started:  # no period has ended yet: nothing to difference (as the ideal chain)
            acceleration[...] = 0.0
            self.started = True
        np.copyto(self.last_velocity, velocity)
        for mode, mask in self.acceleration_modes:
            if mode == "observer":
                np.copyto(acceleration, self.observer.qdd, where=mask)  # type: ignore[union-attr]
        self.acceleration_filter(acceleration)  # arms not on "lowpass" have no sections: unchanged
        sensor = self.sensor
        np.add(torque, self.torque_bias, out=sensor)
        if noise is not None:
            sensor += self.torque_noise * noise[:, 2]
        self.torque_filter(sensor)
        self.matched_filter(sensor)
        slot = j % len(self.history)
        for channel, value in enumerate((angle, velocity, acceleration, sensor)):
            self.history[slot, channel] = value
        late = np.maximum(j - self.delays, 0) % len(self.history)  # (n,) the slot each arm reads
        for channel, out in enumerate((self.q, self.qd, self.qdd, self.torque)):
            out[...] = self.history[late, channel, self.arms]
