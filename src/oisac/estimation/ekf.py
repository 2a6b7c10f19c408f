"""A generic extended Kalman filter with frozen model parameters (in the spirit of filterpy).

The model (transition, measurement, their Jacobians, noise covariances and the residual) is fixed
when the filter is built; the filter only carries the state ``x`` and covariance ``P``. The
covariance update uses the Joseph form and is symmetrised, so ``P`` stays symmetric positive
definite even with a very small measurement noise.

Units and frames are the model's: this module does not interpret the state.
"""

from __future__ import annotations

import math
from collections.abc import Callable
from dataclasses import dataclass

import numpy as np
import numpy.typing as npt

from oisac.errors import InputError

__all__ = ["EkfModel", "ExtendedKalmanFilter"]


def _subtract(a: np.ndarray, b: np.ndarray) -> np.ndarray:
    """Plain vector residual ``a - b``."""
    return np.asarray(a - b, dtype=np.float64)


def _as_matrix(value: object, name: str, shape: tuple[int, int] | None = None) -> np.ndarray:
    """Copy of a finite, symmetric float64 matrix (optionally of a given shape)."""
    try:
        m = np.array(value, dtype=np.float64)
    except (TypeError, ValueError) as exc:
        raise InputError(f"{name} must be a numeric matrix: {exc}") from exc
    if m.ndim != 2 or m.shape[0] != m.shape[1]:
        raise InputError(f"{name} must be a square matrix, got shape {m.shape}")
    if shape is not None and m.shape != shape:
        raise InputError(f"{name} must have shape {shape}, got {m.shape}")
    if not np.all(np.isfinite(m)):
        raise InputError(f"{name} must be finite")
    scale = max(1.0, float(np.max(np.abs(m)))) if m.size else 1.0
    if not np.allclose(m, m.T, rtol=0.0, atol=1e-12 * scale):
        raise InputError(f"{name} must be symmetric")
    return m


def _as_vector(value: object, name: str, size: int | None = None) -> np.ndarray:
    """Copy of a finite float64 vector (optionally of a given length)."""
    try:
        v = np.array(value, dtype=np.float64)
    except (TypeError, ValueError) as exc:
        raise InputError(f"{name} must be a numeric vector: {exc}") from exc
    if v.ndim != 1:
        raise InputError(f"{name} must be a 1-D vector, got shape {v.shape}")
    if size is not None and v.shape[0] != size:
        raise InputError(f"{name} must have length {size}, got {v.shape[0]}")
    if not np.all(np.isfinite(v)):
        raise InputError(f"{name} must be finite")
    return v


def _check_dt(dt: float) -> float:
    """``dt`` as a positive finite float, seconds."""
    try:
        t = float(dt)
    except (TypeError, ValueError) as exc:
        raise InputError(f"dt must be a number, got {dt!r}") from exc
    if not (math.isfinite(t) and t > 0.0):
        raise InputError(f"dt must be positive and finite, got {dt!r}")
    return t


@dataclass(frozen=True)
class EkfModel:
    """Frozen description of a discrete-time nonlinear system for :class:`ExtendedKalmanFilter`.

    With state size n, input size p and measurement size m:

    Attributes:
        f: Transition ``x_next = f(x, u, dt)``: (n,), (p,), seconds -> (n,).
        f_jacobian: ``df/dx`` at ``(x, u, dt)``: -> (n, n).
        h: Measurement prediction ``z = h(x)``: (n,) -> (m,).
        h_jacobian: ``dh/dx`` at ``x``: -> (m, n).
        Q: Process-noise covariance added per prediction, in state units squared: an (n, n)
            matrix, or a callable ``Q(x, dt)`` (evaluated at the prior state) returning one.
        R: Measurement-noise covariance, (m, m), symmetric positive definite, in measurement
            units squared.
        residual: ``residual(z, z_pred)`` -> (m,), the innovation; replace it to wrap angles.
        normalise: Optional map applied to the state after each predict and update (e.g. to
            wrap angle states into (-pi, pi]).
    """

    f: Callable[[np.ndarray, np.ndarray, float], np.ndarray]
    f_jacobian: Callable[[np.ndarray, np.ndarray, float], np.ndarray]
    h: Callable[[np.ndarray], np.ndarray]
    h_jacobian: Callable[[np.ndarray], np.ndarray]
    Q: Callable[[np.ndarray, float], np.ndarray] | np.ndarray
    R: np.ndarray
    residual: Callable[[np.ndarray, np.ndarray], np.ndarray] = _subtract
    normalise: Callable[[np.ndarray], np.ndarray] | None = None

    def __post_init__(self) -> None:
        for name in ("f", "f_jacobian", "h", "h_jacobian", "residual"):
            if not callable(getattr(self, name)):
                raise InputError(f"EkfModel.{name} must be callable")
        if self.normalise is not None and not callable(self.normalise):
            raise InputError("EkfModel.normalise must be callable or None")
        r = _as_matrix(self.R, "EkfModel.R")
        if r.shape[0] == 0:
            raise InputError("EkfModel.R must not be empty")
        try:
            np.linalg.cholesky(r)
        except np.linalg.LinAlgError as exc:
            raise InputError("EkfModel.R must be positive definite") from exc
        r.setflags(write=False)
        object.__setattr__(self, "R", r)
        if not callable(self.Q):
            q = _as_matrix(self.Q, "EkfModel.Q")
            q.setflags(write=False)
            object.__setattr__(self, "Q", q)

    @property
    def measurement_size(self) -> int:
        """Length m of the measurement vector."""
        return int(self.R.shape[0])


class ExtendedKalmanFilter:
    """Extended Kalman filter over a frozen :class:`EkfModel`.

    ``predict`` propagates ``x <- f(x, u, dt)``, ``P <- F P F^T + Q``; ``update`` computes the
    innovation ``y = residual(z, h(x))``, ``S = H P H^T + R``, ``K = P H^T S^-1``, then
    ``x <- x + K y`` and the Joseph-form ``P <- (I - K H) P (I - K H)^T + K R K^T``, symmetrised.

    Args:
        model: The system model.
        x0: Initial state, (n,).
        P0: Initial covariance, (n, n), symmetric positive semi-definite.
    """

    def __init__(self, model: EkfModel, x0: npt.ArrayLike, P0: npt.ArrayLike) -> None:  # noqa: N803
        if not isinstance(model, EkfModel):
            raise InputError(f"model must be an EkfModel, got {type(model).__name__}")
        x = _as_vector(x0, "x0")
        if x.shape[0] == 0:
            raise InputError("x0 must not be empty")
        n = x.shape[0]
        p = _as_matrix(P0, "P0", (n, n))
        if float(np.min(np.linalg.eigvalsh(p))) < -1e-12 * max(1.0, float(np.max(np.abs(p)))):
            raise InputError("P0 must be positive semi-definite")
        if not callable(model.Q) and model.Q.shape != (n, n):
            raise InputError(f"EkfModel.Q must have shape {(n, n)}, got {model.Q.shape}")
        self._model = model
        self._n = n
        self._x = self._normalised(x)
        self._P = p
        self._y: np.ndarray | None = None
        self._S: np.ndarray | None = None
        self._K: np.ndarray | None = None
        self._nis: float | None = None

    @property
    def model(self) -> EkfModel:
        """The frozen system model."""
        return self._model

    @property
    def x(self) -> np.ndarray:
        """Copy of the state estimate, (n,)."""
        return self._x.copy()

    @property
    def P(self) -> np.ndarray:  # noqa: N802
        """Copy of the state covariance, (n, n)."""
        return self._P.copy()

    @property
    def y(self) -> np.ndarray | None:
        """Copy of the last innovation, (m,), or None before the first update."""
        return None if self._y is None else self._y.copy()

    @property
    def S(self) -> np.ndarray | None:  # noqa: N802
        """Copy of the last innovation covariance, (m, m), or None before the first update."""
        return None if self._S is None else self._S.copy()

    @property
    def K(self) -> np.ndarray | None:  # noqa: N802
        """Copy of the last Kalman gain, (n, m), or None before the first update."""
        return None if self._K is None else self._K.copy()

    @property
    def nis(self) -> float | None:
        """Last normalised innovation squared ``y^T S^-1 y`` (chi-square with m dof if consistent)."""
        return self._nis

    def predict(self, u: npt.ArrayLike, dt: float) -> None:
        """Propagate the estimate over one step.

        Args:
            u: Input held constant over the step, in the model's units.
            dt: Step length, seconds, positive.
        """
        t = _check_dt(dt)
        uu = _as_vector(u, "u")
        m = self._model
        jac = self._checked(m.f_jacobian(self._x.copy(), uu, t), (self._n, self._n), "f_jacobian")
        x_new = self._checked(m.f(self._x.copy(), uu, t), (self._n,), "f")
        if callable(m.Q):
            q = _as_matrix(m.Q(self._x.copy(), t), "EkfModel.Q(x, dt)", (self._n, self._n))
        else:
            q = m.Q
        p = jac @ self._P @ jac.T + q
        self._x = self._normalised(x_new)
        self._P = 0.5 * (p + p.T)

    def update(self, z: npt.ArrayLike) -> np.ndarray:
        """Correct the estimate with one measurement.

        Args:
            z: Measurement, (m,), in the model's measurement units.

        Returns:
            The innovation ``residual(z, h(x))``, (m,), with x the prior state.
        """
        m = self._model
        k = m.measurement_size
        zz = _as_vector(z, "z", k)
        z_pred = self._checked(m.h(self._x.copy()), (k,), "h")
        h = self._checked(m.h_jacobian(self._x.copy()), (k, self._n), "h_jacobian")
        y = self._checked(m.residual(zz, z_pred), (k,), "residual")
        pht = self._P @ h.T
        s = h @ pht + m.R
        s = 0.5 * (s + s.T)
        gain = np.linalg.solve(s, pht.T).T
        x_new = self._x + gain @ y
        ikh = np.eye(self._n) - gain @ h
        p = ikh @ self._P @ ikh.T + gain @ m.R @ gain.T
        self._x = self._normalised(x_new)
        self._P = 0.5 * (p + p.T)
        self._y = y
        self._S = s
        self._K = gain
        self._nis = float(y @ np.linalg.solve(s, y))
        return y.copy()

    def _normalised(self, x: np.ndarray) -> np.ndarray:
        """State after the model's optional normalisation."""
        if self._model.normalise is None:
            return x
        return self._checked(self._model.normalise(x.copy()), (self._n,), "normalise")

    @staticmethod
    def _checked(value: object, shape: tuple[int, ...], name: str) -> np.ndarray:
        """A model function's output as a finite float64 array of the expected shape."""
        a = np.array(value, dtype=np.float64)
        if a.shape != shape:
            raise InputError(f"EkfModel.{name} returned shape {a.shape}, expected {shape}")
        if not np.all(np.isfinite(a)):
            raise InputError(f"EkfModel.{name} returned non-finite values")
        return a
