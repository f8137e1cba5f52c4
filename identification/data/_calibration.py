"""The motor-torque calibration of thesis Appendix B (eq. B.4)."""

from __future__ import annotations

import dataclasses

import numpy as np

from identification.estimators import TWO_PI


def _array(x):
    # JAX arrays (traced inside the fit) pass through; lists and scalars become NumPy.
    return x if hasattr(x, "shape") else np.asarray(x)


@dataclasses.dataclass(frozen=True)
class TorqueCalibration:
    """Motor torque from speed and current, thesis Appendix B eq. B.4.

        T [N m] = intercept_nm + per_rpm_nm * rpm + per_amp_nm * i_rms

    with rpm the mean rotary speed [rev/min] and i_rms the RMS motor current [A]
    over the same window (eq. B.1). The calibration regressed *averages* over a
    window of constant torque against the window's RMS current (Appendix B.4), so
    the steady TOB uses the RMS over the steady part, not a per-sample torque;
    :meth:`torque_series` is a per-sample approximation for fits that need a series.
    """

    intercept_nm: float = 59.985
    per_rpm_nm: float = -0.295
    per_amp_nm: float = 26.48

    @classmethod
    def from_config(cls, config) -> "TorqueCalibration":
        """The ``[calibration]`` section of a variant-2 ``drilljax.config.Config`` (variant 1: the defaults)."""
        section = config.tree.get("calibration")
        return cls() if section is None else cls(**{k: float(v) for k, v in section.items()})

    def torque(self, omega_rad_s, current_rms_a):
        """Eq. B.4 with rpm = Ω·60/(2π) [N m] (NumPy or JAX arrays)."""
        rpm = _array(omega_rad_s) * 60.0 / TWO_PI
        return self.intercept_nm + self.per_rpm_nm * rpm + self.per_amp_nm * _array(current_rms_a)

    def current_rms(self, torque_nm, omega_rad_s):
        """Inverse of :meth:`torque`: the RMS current [A] that eq. B.4 maps to ``torque_nm`` at Ω."""
        rpm = _array(omega_rad_s) * 60.0 / TWO_PI
        return (_array(torque_nm) - self.intercept_nm - self.per_rpm_nm * rpm) / self.per_amp_nm

    def torque_series(self, omega_rad_s, current_a):
        """Per-sample eq. B.4 with |i| in place of i_rms (an approximation) [N m], shape of the inputs."""
        return self.torque(omega_rad_s, np.abs(np.asarray(current_a)))
