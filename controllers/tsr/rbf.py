"""Gaussian RBF network estimating the TSR model uncertainty (the chapter, eq. 9.39-9.40, docs/model/tsr.md).

Input ``Y = (l, alpha, psi, l', alpha', psi')``, normalised before use::

    y = (Y - Y_0) / S                           (component-wise)
    Phi_i(y) = exp(-|y - C_i|^2 / (2 sigma^2))  (9.40),  i = 1..n
    rho_hat  = Theta_hat^T Phi                  (9.39),  Theta_hat: (n, 3)

``Y_0`` is the operating point (the controller uses its desired state at t = 0 with zero
rates) and ``S`` the scales of the expected excursions during capture, defaults
``(1 m, 0.01 rad, 1 rad, 0.1 m/s, 5e-4 rad/s, 0.1 rad/s)``: one unit is about 1 m of
centroid motion in l and across the tether (alpha at l = 200 m), 1 rad of yaw (the target
turns 69 deg in 60 s), 0.1 m/s of speed along and across the tether, 0.1 rad/s of yaw rate
(the initial 5 deg/s). The network so sees every input with the same resolution.

Centres (ARTC key ``rbf_centres: grid``, default): the corners of the unit cube, ``{-1, +1}^6``,
``n = 64`` neurons, one width ``sigma = 2`` (at the operating point each neuron gives
``exp(-6/8) = 0.47``, ``|Phi| = 3.78``, which is also its maximum over all inputs). Wide, overlapping
neurons: the uncertainty ``rho = dM xi'' + dN xi' + dG`` is smooth over the capture and
must be followed, not memorised. ``rbf_levels: 3`` adds 0 per axis (729 neurons, a dearer
ARTC step: benchmarks/bench_tsr_controllers.py). ``rbf_centres: random``:
``n`` centres uniform in ``[-1, 1]^6`` from ``numpy.random.default_rng(seed)``.

:func:`phi_sup` bounds ``|Phi(y)|`` over all ``y`` (used by the leakage bound of
:mod:`controllers.tsr.artc`).
"""
from __future__ import annotations

import itertools
import math

import numba
import numpy as np

__all__ = ["DEFAULT_SCALES", "INPUT_NAMES", "RBFNetwork", "grid_centres", "random_centres"]

#: components of Y, in order
INPUT_NAMES = ("l", "alpha", "psi", "l_dot", "alpha_dot", "psi_dot")
#: default normalisation scales S (m, rad, rad, m/s, rad/s, rad/s)
DEFAULT_SCALES = (1.0, 0.01, 1.0, 0.1, 5e-4, 0.1)
N_INPUTS = len(INPUT_NAMES)


def grid_centres(levels: int = 2, n_inputs: int = N_INPUTS) -> np.ndarray:
    """Centres on a regular grid of ``levels`` points per axis spanning [-1, 1]: (levels^d, d)."""
    levels = int(levels)
    if levels < 1:
        raise ValueError(f"levels: expected an integer >= 1, found {levels}")
    axis = np.zeros(1) if levels == 1 else np.linspace(-1.0, 1.0, levels)
    return np.array(list(itertools.product(axis, repeat=n_inputs)), dtype=float)


def random_centres(n: int, seed: int, n_inputs: int = N_INPUTS) -> np.ndarray:
    """``n`` centres uniform in [-1, 1]^d from ``numpy.random.default_rng(seed)``: (n, d)."""
    if int(n) < 1:
        raise ValueError(f"n_neurons: expected an integer >= 1, found {n}")
    return np.random.default_rng(seed).uniform(-1.0, 1.0, size=(int(n), n_inputs))


@numba.njit(cache=True)
def _exponents(centres, minus_half_inv_s2, offset, inv_S, xi, xid, out):  # pragma: no cover - jitted
    """``out[i] = -|y - C_i|^2 / (2 sigma_i^2)``, ``y = (Y - Y_0) / S``, ``Y = (xi, xid)``: the
    exponents of Phi (numba, docs/decisions/0232-compiled-rbf-and-adaptation.md; the exp
    itself is numpy's, which the law has always used)."""
    y = np.empty(6)
    for k in range(3):
        y[k] = (xi[k] - offset[k]) * inv_S[k]
        y[k + 3] = (xid[k] - offset[k + 3]) * inv_S[k + 3]
    for i in range(centres.shape[0]):
        s = 0.0
        for k in range(6):
            d = centres[i, k] - y[k]
            s += d * d
        out[i] = s * minus_half_inv_s2[i]


class RBFNetwork:
    """Fixed Gaussian basis ``Phi(Y)`` on normalised inputs (the weights live in the controller).

    Args:
      centres: (n, 6) centres in normalised coordinates.
      sigma: width (one number, or one per neuron), normalised units.
      offset: ``Y_0``, (6,).
      scale: ``S``, (6,), each > 0.
    """

    def __init__(self, centres, sigma, offset, scale):
        C = np.array(centres, dtype=float)
        if C.ndim != 2 or C.shape[1] != N_INPUTS or C.shape[0] < 1 or not np.isfinite(C).all():
            raise ValueError(f"centres: expected a finite (n, {N_INPUTS}) array, found shape {C.shape}")
        n = C.shape[0]
        s = np.broadcast_to(np.array(sigma, dtype=float), (n,)).copy()
        if not (np.isfinite(s).all() and (s > 0).all()):
            raise ValueError(f"sigma: expected widths > 0, found {sigma!r}")
        Y0 = np.array(offset, dtype=float)
        S = np.array(scale, dtype=float)
        if Y0.shape != (N_INPUTS,) or not np.isfinite(Y0).all():
            raise ValueError(f"offset: expected {N_INPUTS} finite numbers ({', '.join(INPUT_NAMES)}), found {offset!r}")
        if S.shape != (N_INPUTS,) or not (np.isfinite(S).all() and (S > 0).all()):
            raise ValueError(f"scale: expected {N_INPUTS} numbers > 0 ({', '.join(INPUT_NAMES)}), found {scale!r}")
        for a in (C, s, Y0, S):
            a.setflags(write=False)
        self.centres, self.sigma, self.offset, self.scale = C, s, Y0, S
        self.n_neurons = n
        self._inv_S = 1.0 / S
        self._minus_half_inv_s2 = -0.5 / (s * s)
        self._phi = np.zeros(n)
        self._grid_axis = None  # set by grid(): enables the exact phi_sup

    def normalise(self, xi, xid) -> np.ndarray:
        """``y = (Y - Y_0) / S`` for ``Y = (xi, xid)``, shape (6,)."""
        return (np.concatenate((xi, xid)) - self.offset) * self._inv_S

    def phi(self, xi, xid) -> np.ndarray:
        """``Phi(Y)``, shape (n,), each in (0, 1] (a view, overwritten at the next call)."""
        xi, xid = np.asarray(xi, dtype=float), np.asarray(xid, dtype=float)
        if xi.shape != (3,) or xid.shape != (3,):
            raise ValueError(f"Y: expected xi and xid of shape (3,), found {xi.shape} and {xid.shape}")
        _exponents(self.centres, self._minus_half_inv_s2, self.offset, self._inv_S, xi, xid, self._phi)
        return np.exp(self._phi, out=self._phi)

    def phi_sup(self) -> float:
        """An upper bound of ``|Phi(y)|`` over all y.

        Grid layout with one width (:meth:`grid`): exact. ``|Phi|^2 = sum_i exp(-|y - C_i|^2 /
        sigma^2)`` factorises over the axes, ``prod_j g(y_j)`` with ``g(t) = sum_c exp(-(t -
        c)^2 / sigma^2)`` over the grid points c, so its maximum is ``max(g)^d``. Otherwise
        ``sqrt(n)`` (every neuron is <= 1).
        """
        if self._grid_axis is None:
            return math.sqrt(self.n_neurons)
        c, s2 = self._grid_axis, float(self.sigma[0]) ** 2
        t = np.linspace(c[0] - 3.0, c[-1] + 3.0, 20001)
        g = np.exp(-((t[:, None] - c[None, :]) ** 2) / s2).sum(axis=1)
        i = int(np.argmax(g))
        # refine the sampled maximum of the smooth g by golden-section search on its bracket
        a, b = t[max(i - 1, 0)], t[min(i + 1, t.size - 1)]
        gf = lambda x: float(np.exp(-((x - c) ** 2) / s2).sum())
        for _ in range(60):
            m1, m2 = a + 0.382 * (b - a), a + 0.618 * (b - a)
            if gf(m1) < gf(m2):
                a = m1
            else:
                b = m2
        gmax = max(g[i], gf(0.5 * (a + b)))
        return math.sqrt(gmax ** N_INPUTS)

    # ------------------------------------------------------------------ layouts
    @classmethod
    def grid(cls, levels: int, sigma: float, offset, scale) -> "RBFNetwork":
        """``levels`` centres per axis on [-1, 1] (``levels^6`` neurons), one width ``sigma``."""
        net = cls(grid_centres(levels), sigma, offset, scale)
        net._grid_axis = np.zeros(1) if int(levels) == 1 else np.linspace(-1.0, 1.0, int(levels))
        return net

    @classmethod
    def random(cls, n: int, seed: int, sigma: float, offset, scale) -> "RBFNetwork":
        """``n`` centres uniform in [-1, 1]^6 (seeded), one width ``sigma``."""
        return cls(random_centres(n, seed), sigma, offset, scale)
