"""The joint path of the global planner: smooth polynomials with rest at both ends.

Over the task duration ``T`` with ``s = t / T``, joint ``j`` follows

``q_j(t) = q0_j + a_j h(s) + s^3 (1 - s)^3 sum_k b_jk P_k(2 s - 1)``,

``h(s) = 10 s^3 - 15 s^4 + 6 s^5`` (the quintic rest-to-rest blend) and ``P_k`` the Legendre
polynomials. Every basis function has zero first and second derivative at ``s = 0`` and
``s = 1``: the path starts and ends at rest with zero acceleration, and ``a_j`` is the net
joint displacement. The coefficients are a ``(m, n)`` matrix ``C`` (row 0: ``a``, rows 1..K:
``b_k``), ``m = 1 + K``; the path is linear in ``C``: ``q(t) = q0 + phi(s) C``.

A path that starts in motion (a re-plan from a running state, :mod:`.replan`) adds the fixed
terms ``T dq0 g(s) + T^2 ddq0 k(s)`` with ``g(s) = s (1 - s)^3 (1 + 3 s)`` and
``k(s) = s^2 (1 - s)^3 / 2`` (:func:`start_values`): ``g`` has slope 1, ``k`` curvature 1 at
``s = 0``, both vanish with their first two derivatives at ``s = 1`` and with the other's
first two at ``s = 0``; so the path starts at ``q0`` with rate ``dq0`` and acceleration
``ddq0`` and still ends at rest with zero acceleration.
"""

from __future__ import annotations

import numpy as np
from numpy.polynomial import legendre as L
from numpy.polynomial import polynomial as P

__all__ = ["MEMO_SIZE", "PathBasis", "start_values"]

#: point sets whose basis values a :class:`PathBasis` remembers (oldest forgotten first)
MEMO_SIZE = 64

#: ``g(s) = s - 6 s^3 + 8 s^4 - 3 s^5`` and ``k(s) = s^2 / 2 - 3 s^3 / 2 + 3 s^4 / 2 - s^5 / 2``
#: (module doc), coefficients in powers of ``s``
_START = (np.array([0.0, 1.0, 0.0, -6.0, 8.0, -3.0]),
          np.array([0.0, 0.0, 0.5, -1.5, 1.5, -0.5]))


def start_values(s, order: int = 0) -> np.ndarray:
    """The start-motion terms ``g``, ``k`` (or their ``order``-th derivative in ``s``) at
    ``s``: (len(s), 2)."""
    s = np.atleast_1d(np.asarray(s, dtype=float))
    return np.stack([P.polyval(s, P.polyder(p, order) if order else p) for p in _START],
                    axis=1)


class PathBasis:
    """``1 + shape_terms`` polynomial basis functions on ``s`` in [0, 1] (see module doc)."""

    def __init__(self, shape_terms: int = 4) -> None:
        if shape_terms < 0:
            raise ValueError("shape_terms must be >= 0")
        self.K = int(shape_terms)
        self.m = 1 + self.K
        polys = [np.array([0.0, 0.0, 0.0, 10.0, -15.0, 6.0])]
        bubble = P.polypow([0.0, 1.0], 3)  # s^3
        bubble = P.polymul(bubble, P.polypow([1.0, -1.0], 3))  # s^3 (1 - s)^3
        for k in range(self.K):
            leg = L.leg2poly(np.eye(k + 1)[k])  # P_k(x) in powers of x
            # P_k(2 s - 1) in powers of s
            pk = np.zeros(1)
            for i, c in enumerate(leg):
                pk = P.polyadd(pk, c * P.polypow([-1.0, 2.0], i))
            polys.append(P.polymul(bubble, pk))
        self._p = [np.asarray(p, dtype=float) for p in polys]
        self._d1 = [P.polyder(p) for p in self._p]
        self._d2 = [P.polyder(p, 2) for p in self._p]
        self._d3 = [P.polyder(p, 3) for p in self._p]
        self._memo: dict[tuple[bytes, int], np.ndarray] = {}

    def values(self, s: np.ndarray, order: int = 0) -> np.ndarray:
        """Basis values (``order`` = 0) or their ``order``-th derivative in ``s``: (len(s), m),
        read-only (the solver asks for the same points at every iteration: remembered, up to
        :data:`MEMO_SIZE` point sets)."""
        s = np.atleast_1d(np.asarray(s, dtype=float))
        key = (s.tobytes(), order)
        out = self._memo.get(key)
        if out is None:
            polys = (self._p, self._d1, self._d2, self._d3)[order]
            out = np.stack([P.polyval(s, p) for p in polys], axis=1)
            out.setflags(write=False)
            if len(self._memo) >= MEMO_SIZE:
                self._memo.pop(next(iter(self._memo)))
            self._memo[key] = out
        return out

    def smoothness_hessian(self) -> np.ndarray:
        """``H`` (m x m) with ``int_0^1 |d^2 q / ds^2|^2 ds = sum_j C[:, j]^T H C[:, j]``."""
        return self._gram(2)

    def velocity_hessian(self) -> np.ndarray:
        """``H1`` (m x m) with ``int_0^1 |dq / ds|^2 ds = sum_j C[:, j]^T H1 C[:, j]``."""
        return self._gram(1)

    def _gram(self, order: int) -> np.ndarray:
        # Gauss-Legendre with g points is exact to degree 2 g - 1: enough points for the
        # products of the derivatives (second: degree 2 (K + 3); 12 points cover K <= 8)
        polys = (self._p, self._d1, self._d2, self._d3)[order]
        deg = 2 * max(len(p) - 1 for p in polys)
        x, w = L.leggauss(max(12, deg // 2 + 1))
        s = 0.5 * (x + 1.0)
        B = self.values(s, order)
        return (B * (0.5 * w)[:, None]).T @ B
