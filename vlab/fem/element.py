"""Reference elements and quadrature on the square [-1, 1]^2.

The mixed element is Taylor--Hood Q2/Q1: biquadratic (9-node) displacement and
bilinear (4-node, the corners) pressure.  It satisfies the inf-sup (LBB)
condition, so the pressure neither locks nor oscillates in the undrained limit
(small time steps, low permeability), unlike equal-order pairs.

Node order follows VTK's ``quad9`` so meshes can be written without
permutation::

    3---6---2
    |       |
    7   8   5
    |       |
    0---4---1

The Q1 pressure nodes are the corners 0-3.  Edges are numbered
0: 0-4-1 (eta = -1), 1: 1-5-2 (xi = +1), 2: 2-6-3 (eta = +1), 3: 3-7-0 (xi = -1),
each listed counter-clockwise (start, middle, end).
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np

# reference coordinates of the nine nodes, VTK quad9 order
Q9_NODES = np.array(
    [[-1, -1], [1, -1], [1, 1], [-1, 1], [0, -1], [1, 0], [0, 1], [-1, 0], [0, 0]],
    dtype=float,
)
Q9_EDGES = np.array([[0, 4, 1], [1, 5, 2], [2, 6, 3], [3, 7, 0]])


def _lagrange2(x: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
    """1-D quadratic Lagrange functions at nodes -1, 0, 1 and their derivatives."""
    n = np.stack([0.5 * x * (x - 1.0), 1.0 - x * x, 0.5 * x * (x + 1.0)], axis=-1)
    d = np.stack([x - 0.5, -2.0 * x, x + 0.5], axis=-1)
    return n, d


def _index_of(node_xy: float) -> int:
    return int(round(node_xy)) + 1


def q9(xi: np.ndarray, eta: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
    """Q9 shape functions at points (xi, eta).

    Returns ``N`` of shape (npts, 9) and ``dN`` of shape (npts, 9, 2) with the
    derivatives with respect to (xi, eta).
    """
    nx, dx = _lagrange2(np.asarray(xi, float))
    ny, dy = _lagrange2(np.asarray(eta, float))
    ix = [_index_of(a) for a in Q9_NODES[:, 0]]
    iy = [_index_of(b) for b in Q9_NODES[:, 1]]
    n = nx[:, ix] * ny[:, iy]
    dn = np.stack([dx[:, ix] * ny[:, iy], nx[:, ix] * dy[:, iy]], axis=-1)
    return n, dn


def q4(xi: np.ndarray, eta: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
    """Bilinear shape functions on the corners; same layout as :func:`q9`."""
    xi = np.asarray(xi, float)
    eta = np.asarray(eta, float)
    sx = Q9_NODES[:4, 0]
    sy = Q9_NODES[:4, 1]
    n = 0.25 * (1 + np.outer(xi, sx)) * (1 + np.outer(eta, sy))
    dn = np.stack([0.25 * sx * (1 + np.outer(eta, sy)), 0.25 * sy * (1 + np.outer(xi, sx))], axis=-1)
    return n, dn


def gauss_legendre(n: int) -> tuple[np.ndarray, np.ndarray]:
    """Points and weights of the n-point Gauss--Legendre rule on [-1, 1]."""
    return np.polynomial.legendre.leggauss(n)


@dataclass(frozen=True)
class QuadratureRule:
    """A tensor-product Gauss rule on the reference square."""

    xi: np.ndarray
    eta: np.ndarray
    weights: np.ndarray

    @classmethod
    def gauss(cls, n: int = 3) -> QuadratureRule:
        x, w = gauss_legendre(n)
        xi, eta = np.meshgrid(x, x, indexing="ij")
        ww = np.outer(w, w)
        return cls(xi.ravel(), eta.ravel(), ww.ravel())

    @property
    def n(self) -> int:
        return self.weights.size


def edge_quadratic(s: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
    """Quadratic shape functions of a 3-node edge (start, middle, end) on s in [-1, 1]."""
    n, d = _lagrange2(np.asarray(s, float))
    # _lagrange2 orders nodes (-1, 0, 1); edges are listed (start, middle, end)
    return n[:, [0, 1, 2]], d[:, [0, 1, 2]]


def edge_linear(s: np.ndarray) -> np.ndarray:
    """Linear shape functions of the edge's end nodes (start, end) on s in [-1, 1]."""
    s = np.asarray(s, float)
    return np.stack([0.5 * (1 - s), 0.5 * (1 + s)], axis=-1)
