"""Closed, slowly time-varying reference curves C(s, t), s in [0, 2π).

This module owns the one definition of every curve the agents follow. Each curve gives its
position and its analytic derivatives ∂C/∂s, ∂²C/∂s² and ∂C/∂t, all vectorised: ``s`` and ``t``
broadcast against each other and the result has a trailing axis of length 3 (metres, metres per
radian, metres per second). ``max_time_speed_mps`` is an analytic bound on |∂C/∂t| over all
s and t, used to reject scenarios whose curve moves faster than the agents (ALGORITHM.md §1).
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np

TWO_PI = 2.0 * np.pi


def _stack(x, y, z) -> np.ndarray:
    """Components (broadcast together) -> array with a trailing axis of 3."""
    # np.broadcast is C-level; np.broadcast_shapes costs ~6 µs a call (this is a hot path).
    out = np.empty(np.broadcast(x, y, z).shape + (3,))
    out[..., 0], out[..., 1], out[..., 2] = x, y, z
    return out


@dataclass(frozen=True)
class PaperCurve:
    """The paper's curve (eq. 12), reconstructed: its OCR copy lost the formula.

    ``C(s, t) = [R cos s, A sin(2s) sin(ω t), z0 − R sin s]`` with R = 1 m, A = 0.2 m,
    ω = 0.002π rad/s, z0 = 1.5 m: "a circle on the xz-plane, chosen for its vertical movement",
    whose slow y-wobble makes it time-varying (reconstruction from ../shared/ALGORITHM.md §5).
    The points s and −s lie exactly above each other, so agents that only follow the curve stack.
    """

    radius_m: float = 1.0
    wobble_m: float = 0.2
    omega_radps: float = 0.002 * np.pi
    z0_m: float = 1.5

    def position(self, s, t):
        s, t = np.asarray(s, float), np.asarray(t, float)
        return _stack(self.radius_m * np.cos(s),
                      self.wobble_m * np.sin(2 * s) * np.sin(self.omega_radps * t),
                      self.z0_m - self.radius_m * np.sin(s))

    def d_ds(self, s, t):
        s, t = np.asarray(s, float), np.asarray(t, float)
        return _stack(-self.radius_m * np.sin(s),
                      2 * self.wobble_m * np.cos(2 * s) * np.sin(self.omega_radps * t),
                      -self.radius_m * np.cos(s))

    def d_ds2(self, s, t):
        s, t = np.asarray(s, float), np.asarray(t, float)
        return _stack(-self.radius_m * np.cos(s),
                      -4 * self.wobble_m * np.sin(2 * s) * np.sin(self.omega_radps * t),
                      self.radius_m * np.sin(s))

    def d_dt(self, s, t):
        s, t = np.asarray(s, float), np.asarray(t, float)
        zero = 0.0
        return _stack(zero,
                      self.wobble_m * np.sin(2 * s) * self.omega_radps * np.cos(self.omega_radps * t),
                      zero)

    def jet(self, s, t):
        """(C, ∂C/∂s, ∂²C/∂s²) in one pass, sharing the trigonometry (the closest-point hot path)."""
        s, t = np.asarray(s, float), np.asarray(t, float)
        cs, ss = np.cos(s), np.sin(s)
        c2, s2 = np.cos(2 * s), np.sin(2 * s)
        w = self.wobble_m * np.sin(self.omega_radps * t)
        r = self.radius_m
        return (_stack(r * cs, w * s2, self.z0_m - r * ss), _stack(-r * ss, 2 * w * c2, -r * cs),
                _stack(-r * cs, -4 * w * s2, r * ss))

    def max_time_speed_mps(self) -> float:
        return abs(self.wobble_m * self.omega_radps)


@dataclass(frozen=True)
class CircleCurve:
    """A horizontal circle of radius R(t) = R0 + a·sin(ω t) at height z0, centred at (cx, cy).

    The breathing amplitude ``a`` makes it time-varying; a = 0 gives a fixed circle.
    """

    radius_m: float = 1.0
    height_m: float = 1.0
    center_x_m: float = 0.0
    center_y_m: float = 0.0
    breathing_m: float = 0.0
    omega_radps: float = 0.01

    def _r(self, t):
        return self.radius_m + self.breathing_m * np.sin(self.omega_radps * t)

    def position(self, s, t):
        s, t = np.asarray(s, float), np.asarray(t, float)
        r = self._r(t)
        return _stack(self.center_x_m + r * np.cos(s), self.center_y_m + r * np.sin(s),
                      self.height_m + 0 * s + 0 * t)

    def d_ds(self, s, t):
        s, t = np.asarray(s, float), np.asarray(t, float)
        r = self._r(t)
        return _stack(-r * np.sin(s), r * np.cos(s), 0.0)

    def d_ds2(self, s, t):
        s, t = np.asarray(s, float), np.asarray(t, float)
        r = self._r(t)
        return _stack(-r * np.cos(s), -r * np.sin(s), 0.0)

    def d_dt(self, s, t):
        s, t = np.asarray(s, float), np.asarray(t, float)
        dr = self.breathing_m * self.omega_radps * np.cos(self.omega_radps * t)
        return _stack(dr * np.cos(s), dr * np.sin(s), 0.0)

    def max_time_speed_mps(self) -> float:
        return abs(self.breathing_m * self.omega_radps)


@dataclass(frozen=True)
class FigureEightCurve:
    """A horizontal figure-eight (lemniscate of Gerono) with a gentle height wave.

    ``C(s, t) = [a cos s, b sin 2s / 2, z0 + h sin s]``, rotated about z by ω t (a slow spin
    makes it time-varying). The crossing at the centre is where agents meet.
    """

    half_length_m: float = 1.2
    half_width_m: float = 0.8
    height_m: float = 1.2
    height_wave_m: float = 0.2
    omega_radps: float = 0.0

    def _local(self, s):
        return (self.half_length_m * np.cos(s), 0.5 * self.half_width_m * np.sin(2 * s),
                self.height_m + self.height_wave_m * np.sin(s))

    def _local_ds(self, s):
        return (-self.half_length_m * np.sin(s), self.half_width_m * np.cos(2 * s),
                self.height_wave_m * np.cos(s))

    def _local_ds2(self, s):
        return (-self.half_length_m * np.cos(s), -2 * self.half_width_m * np.sin(2 * s),
                -self.height_wave_m * np.sin(s))

    def _rotate(self, xyz, t):
        x, y, z = xyz
        c, s_ = np.cos(self.omega_radps * t), np.sin(self.omega_radps * t)
        return _stack(c * x - s_ * y, s_ * x + c * y, z + 0 * t)

    def position(self, s, t):
        s, t = np.asarray(s, float), np.asarray(t, float)
        return self._rotate(self._local(s), t)

    def d_ds(self, s, t):
        s, t = np.asarray(s, float), np.asarray(t, float)
        return self._rotate(self._local_ds(s), t)

    def d_ds2(self, s, t):
        s, t = np.asarray(s, float), np.asarray(t, float)
        return self._rotate(self._local_ds2(s), t)

    def d_dt(self, s, t):
        # d/dt [Rz(ωt)·q(s)] = ω·Rz(ωt + π/2)·q(s) in x and y; the height does not rotate.
        s, t = np.asarray(s, float), np.asarray(t, float)
        x, y, _ = self._local(s)
        c, s_ = np.cos(self.omega_radps * t), np.sin(self.omega_radps * t)
        w = self.omega_radps
        return _stack(w * (-s_ * x - c * y), w * (c * x - s_ * y), 0.0)

    def max_time_speed_mps(self) -> float:
        return abs(self.omega_radps) * float(np.hypot(self.half_length_m, 0.5 * self.half_width_m))


@dataclass(frozen=True)
class SaddleCurve:
    """A saddle ("Pringles") loop: a circle whose height swings ±h twice a lap.

    ``C(s, t) = [R cos s, R sin s, z0 + h sin(2s + ω t)]``: with h comparable to R the curve has
    steep vertical parts, where many agents meet with vertical velocity (it stresses the 2D
    method's infinite cylinders). The phase drifts with ω, so the crests travel around.
    """

    radius_m: float = 1.0
    height_m: float = 1.5
    amplitude_m: float = 0.6
    omega_radps: float = 0.0

    def position(self, s, t):
        s, t = np.asarray(s, float), np.asarray(t, float)
        return _stack(self.radius_m * np.cos(s) + 0 * t, self.radius_m * np.sin(s) + 0 * t,
                      self.height_m + self.amplitude_m * np.sin(2 * s + self.omega_radps * t))

    def d_ds(self, s, t):
        s, t = np.asarray(s, float), np.asarray(t, float)
        return _stack(-self.radius_m * np.sin(s) + 0 * t, self.radius_m * np.cos(s) + 0 * t,
                      2 * self.amplitude_m * np.cos(2 * s + self.omega_radps * t))

    def d_ds2(self, s, t):
        s, t = np.asarray(s, float), np.asarray(t, float)
        return _stack(-self.radius_m * np.cos(s) + 0 * t, -self.radius_m * np.sin(s) + 0 * t,
                      -4 * self.amplitude_m * np.sin(2 * s + self.omega_radps * t))

    def d_dt(self, s, t):
        s, t = np.asarray(s, float), np.asarray(t, float)
        zero = 0.0
        return _stack(zero, zero,
                      self.amplitude_m * self.omega_radps * np.cos(2 * s + self.omega_radps * t))

    def max_time_speed_mps(self) -> float:
        return abs(self.amplitude_m * self.omega_radps)


CURVE_KINDS = {
    "paper": PaperCurve,
    "circle": CircleCurve,
    "figure8": FigureEightCurve,
    "saddle": SaddleCurve,
}


def sample_curve(curve, t_s: float = 0.0, n: int = 400) -> np.ndarray:
    """A closed polyline of the curve at time ``t_s``: (n + 1, 3) metres, first point repeated."""
    s = np.linspace(0.0, TWO_PI, n + 1)
    return curve.position(s, t_s)
