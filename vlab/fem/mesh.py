"""Structured quadrilateral meshes of mapped blocks in the (r, z) half-plane.

A :class:`Block` is a logical rectangle mapped onto a four-sided region by
transfinite (Coons) interpolation of its four edge curves, which may be curved
(:class:`Arc`).  Element sizes along each logical direction follow a geometric
grading.  Blocks of one body that share an edge are joined by merging
coincident nodes; blocks of different bodies stay separate (they interact only
through contact).

The result is a :class:`Mesh` of 9-node quadrilaterals (VTK ``quad9`` order, see
:mod:`vlab.fem.element`) with named boundary edges.
"""

from __future__ import annotations

from collections.abc import Callable, Sequence
from dataclasses import dataclass, field, replace

import numpy as np

from vlab.core.errors import MeshError
from vlab.fem.element import Q9_EDGES, QuadratureRule, q9

Point = tuple[float, float]
EDGE_NAMES = ("bottom", "right", "top", "left")


@dataclass(frozen=True)
class Line:
    """Straight edge between its two end points."""

    def __call__(self, a: np.ndarray, b: np.ndarray, u: np.ndarray) -> np.ndarray:
        return a[None, :] + u[:, None] * (b - a)[None, :]


@dataclass(frozen=True)
class Arc:
    """Circular edge through its end points about ``center`` (uniform in angle)."""

    center: Point

    def __call__(self, a: np.ndarray, b: np.ndarray, u: np.ndarray) -> np.ndarray:
        c = np.asarray(self.center, float)
        ra, rb = np.linalg.norm(a - c), np.linalg.norm(b - c)
        if abs(ra - rb) > 1e-6 * max(ra, rb):
            raise MeshError(
                f"arc about ({c[0]:g}, {c[1]:g}): end points ({a[0]:g}, {a[1]:g}) and "
                f"({b[0]:g}, {b[1]:g}) are not at the same radius"
            )
        ta = np.arctan2(a[1] - c[1], a[0] - c[0])
        tb = np.arctan2(b[1] - c[1], b[0] - c[0])
        th = ta + u * (tb - ta)
        return c[None, :] + ra * np.stack([np.cos(th), np.sin(th)], axis=-1)


def graded(n: int, ratio: float = 1.0) -> np.ndarray:
    """n+1 positions in [0, 1]: geometric element sizes, last/first = ``ratio``."""
    if n < 1:
        raise MeshError(f"a block needs at least one element per direction, got {n}")
    if ratio <= 0:
        raise MeshError(f"grading ratio must be positive, got {ratio}")
    if n == 1 or abs(ratio - 1.0) < 1e-12:
        return np.linspace(0.0, 1.0, n + 1)
    q = ratio ** (1.0 / (n - 1))
    h = q ** np.arange(n)
    x = np.concatenate([[0.0], np.cumsum(h)])
    return x / x[-1]


@dataclass(frozen=True)
class BoundaryLayer:
    """Element sizes growing geometrically from ``first`` (fraction of the length) by ``growth``
    per element, capped at the size that fills the rest uniformly.

    ``at`` is the end the layer sits at: "start" (s = 0) or "end" (s = 1).  Under
    refinement the first size scales with the element count, so the whole mesh refines.
    """

    first: float
    growth: float = 1.25
    at: str = "end"

    def positions(self, n: int, refine_factor: int = 1) -> np.ndarray:
        if n < 1:
            raise MeshError(f"a block needs at least one element per direction, got {n}")
        first = self.first / refine_factor
        growth = self.growth ** (1.0 / refine_factor)
        if first * n >= 1.0:
            return np.linspace(0.0, 1.0, n + 1)
        raw = first * growth ** np.arange(n)

        def total(cap: float) -> float:
            return float(np.minimum(raw, cap).sum())

        lo, hi = first, max(raw.max(), 1.0)
        if total(hi) < 1.0:
            h = raw / raw.sum()
        else:
            for _ in range(200):
                mid = 0.5 * (lo + hi)
                lo, hi = (mid, hi) if total(mid) < 1.0 else (lo, mid)
            h = np.minimum(raw, hi)
            h /= h.sum()
        if self.at == "end":
            h = h[::-1]
        return np.concatenate([[0.0], np.cumsum(h)])


def _scaled(n: int, level: int) -> int:
    """n * 2**level elements; a coarsening must divide n."""
    if level >= 0:
        return n * 2**level
    d = 2**-level
    if n % d:
        raise MeshError(f"{n} elements cannot be coarsened {d} times (mesh level {level})")
    return n // d


def _positions(spec, n: int, refine_factor: float) -> np.ndarray:
    if isinstance(spec, BoundaryLayer):
        return spec.positions(n, refine_factor)
    return graded(n, float(spec))


@dataclass(frozen=True)
class Block:
    """A mapped block.

    ``corners`` run counter-clockwise: bottom-left, bottom-right, top-right,
    top-left.  ``nx`` elements run along the bottom and top edges (logical s),
    ``ny`` along the left and right edges (logical t).  ``grade_x`` is the ratio
    of the last to the first element size along s (likewise ``grade_y`` along t).
    ``curves`` maps an edge name (bottom/right/top/left) to its curve (default a
    line); ``names`` maps an edge name to the boundary name it belongs to.
    """

    corners: tuple[Point, Point, Point, Point]
    nx: int
    ny: int
    grade_x: float | BoundaryLayer = 1.0
    grade_y: float | BoundaryLayer = 1.0
    curves: dict[str, Callable] = field(default_factory=dict)
    names: dict[str, str] = field(default_factory=dict)
    body: str = "body"
    region: str = "default"
    refine_factor: float = 1
    refine_factor_y: float | None = None  # when the block was refined along one direction only

    def refined(self, level: int, axes: str = "xy") -> Block:
        """The same block with 2**level times as many elements along each of ``axes`` ("xy", "x"
        or "y"). A negative level coarsens: each count must divide by 2**-level."""
        if axes not in ("xy", "x", "y"):
            raise MeshError(f"refinement axes must be 'xy', 'x' or 'y', got {axes!r}")
        f = 2**level if level >= 0 else 2.0**level
        # refined on both axes alike, a block without its own y factor keeps none
        fy = self.factor_y * (f if "y" in axes else 1)
        if axes == "xy" and self.refine_factor_y is None:
            fy = None
        return replace(
            self,
            nx=_scaled(self.nx, level) if "x" in axes else self.nx,
            ny=_scaled(self.ny, level) if "y" in axes else self.ny,
            refine_factor=self.refine_factor * f if "x" in axes else self.refine_factor,
            refine_factor_y=fy,
        )

    @property
    def factor_y(self) -> float:
        """The refinement factor along y (that along x unless set)."""
        return self.refine_factor if self.refine_factor_y is None else self.refine_factor_y

    def points(self) -> np.ndarray:
        """Node coordinates on the (2 nx + 1) x (2 ny + 1) logical grid, shape (i, j, 2)."""
        p = np.asarray(self.corners, float)
        s = _with_midpoints(_positions(self.grade_x, self.nx, self.refine_factor))
        t = _with_midpoints(_positions(self.grade_y, self.ny, self.factor_y))
        line = Line()
        cb = self.curves.get("bottom", line)(p[0], p[1], s)
        ct = self.curves.get("top", line)(p[3], p[2], s)
        cl = self.curves.get("left", line)(p[0], p[3], t)
        cr = self.curves.get("right", line)(p[1], p[2], t)
        S, T = s[:, None, None], t[None, :, None]
        x = (
            (1 - T) * cb[:, None, :]
            + T * ct[:, None, :]
            + (1 - S) * cl[None, :, :]
            + S * cr[None, :, :]
            - ((1 - S) * (1 - T) * p[0] + S * (1 - T) * p[1] + S * T * p[2] + (1 - S) * T * p[3])
        )
        return x


def _with_midpoints(x: np.ndarray) -> np.ndarray:
    out = np.empty(2 * x.size - 1)
    out[0::2] = x
    out[1::2] = 0.5 * (x[:-1] + x[1:])
    return out


@dataclass(frozen=True)
class Mesh:
    """Nodes, 9-node elements and named boundary edges.

    ``boundaries[name]`` is an (n_edges, 3) array of node indices (start,
    middle, end), each edge oriented counter-clockwise around its body, so the
    outward normal of an edge with tangent (dr, dz) is (dz, -dr).
    ``boundary_cells[name]`` gives, per edge, the element it belongs to and the
    local edge number (see :mod:`vlab.fem.element`).
    """

    points: np.ndarray
    cells: np.ndarray
    boundaries: dict[str, np.ndarray]
    boundary_cells: dict[str, np.ndarray]
    cell_body: np.ndarray
    cell_region: np.ndarray
    bodies: tuple[str, ...]
    regions: tuple[str, ...]

    @property
    def n_nodes(self) -> int:
        return self.points.shape[0]

    @property
    def n_cells(self) -> int:
        return self.cells.shape[0]

    def boundary_nodes(self, name: str) -> np.ndarray:
        """Nodes on a named boundary, ordered along it (piece by piece if it is not connected)."""
        return chain_edges(self.boundary_edges(name))

    def boundary_edges(self, name: str) -> np.ndarray:
        try:
            return self.boundaries[name]
        except KeyError:
            raise KeyError(f"mesh has no boundary {name!r}; it has {sorted(self.boundaries)}") from None

    def nodes_of_body(self, body: str) -> np.ndarray:
        ib = self.bodies.index(body)
        return np.unique(self.cells[self.cell_body == ib])

    def vertex_nodes(self) -> np.ndarray:
        """Nodes that carry a pressure degree of freedom (element corners)."""
        return np.unique(self.cells[:, :4])


def build_mesh(blocks: Sequence[Block], tol: float = 1e-9) -> Mesh:
    """Mesh the blocks; coincident nodes of blocks of the same body are merged."""
    pts_all, cells_all, cb, cr = [], [], [], []
    bnd: dict[str, list[np.ndarray]] = {}
    bnd_cells: dict[str, list[np.ndarray]] = {}
    cell_offset = 0
    bodies = tuple(dict.fromkeys(b.body for b in blocks))
    regions = tuple(dict.fromkeys(b.region for b in blocks))
    offset = 0
    body_of_node = []
    for blk in blocks:
        x = blk.points()
        ni, nj = x.shape[:2]
        gid = offset + np.arange(ni * nj).reshape(ni, nj)
        i0 = 2 * np.arange(blk.nx)[:, None]
        j0 = 2 * np.arange(blk.ny)[None, :]
        # VTK quad9 order in terms of (di, dj) offsets
        offs = [(0, 0), (2, 0), (2, 2), (0, 2), (1, 0), (2, 1), (1, 2), (0, 1), (1, 1)]
        cells = np.stack([gid[i0 + a, j0 + b] for a, b in offs], axis=-1).reshape(-1, 9)
        pts_all.append(x.reshape(-1, 2))
        cells_all.append(cells)
        cb.append(np.full(cells.shape[0], bodies.index(blk.body)))
        cr.append(np.full(cells.shape[0], regions.index(blk.region)))
        body_of_node.append(np.full(ni * nj, bodies.index(blk.body)))
        for edge, name in blk.names.items():
            if edge not in EDGE_NAMES:
                raise MeshError(f"unknown block edge {edge!r}; use one of {EDGE_NAMES}")
            line = {"bottom": gid[:, 0], "right": gid[-1, :], "top": gid[::-1, -1], "left": gid[0, ::-1]}[
                edge
            ]
            e = np.stack([line[0:-1:2], line[1::2], line[2::2]], axis=-1)
            bnd.setdefault(name, []).append(e)
            ce = _edge_cells(edge, blk.nx, blk.ny) + cell_offset
            local = {"bottom": 0, "right": 1, "top": 2, "left": 3}[edge]
            bnd_cells.setdefault(name, []).append(np.stack([ce, np.full(ce.size, local)], axis=-1))
        offset += ni * nj
        cell_offset += cells.shape[0]
    pts = np.concatenate(pts_all)
    cells = np.concatenate(cells_all)
    node_body = np.concatenate(body_of_node)

    # merge coincident nodes within a body
    scale = max(np.ptp(pts[:, 0]), np.ptp(pts[:, 1]), 1.0)
    rep = np.arange(pts.shape[0])
    for i, j in close_pairs(pts, tol * scale):
        if node_body[i] == node_body[j]:
            ri, rj = _find(rep, i), _find(rep, j)
            if ri != rj:
                rep[max(ri, rj)] = min(ri, rj)
    rep = np.array([_find(rep, i) for i in range(rep.size)])
    keep, new_index = np.unique(rep, return_inverse=True)
    points = pts[keep]
    cells = new_index[cells]
    boundaries = {k: new_index[np.concatenate(v)] for k, v in bnd.items()}
    boundary_cells = {k: np.concatenate(v) for k, v in bnd_cells.items()}
    mesh = Mesh(
        points, cells, boundaries, boundary_cells, np.concatenate(cb), np.concatenate(cr), bodies, regions
    )
    _check_jacobians(mesh)
    return mesh


def _edge_cells(edge: str, nx: int, ny: int) -> np.ndarray:
    """Block-local cell numbers along an edge, in the edge's counter-clockwise order.

    Cells are numbered i * ny + j (i along s, j along t), as built in :func:`build_mesh`.
    """
    i, j = np.arange(nx), np.arange(ny)
    return {"bottom": i * ny, "right": (nx - 1) * ny + j, "top": (i * ny + ny - 1)[::-1], "left": j[::-1]}[
        edge
    ]


def close_pairs(pts: np.ndarray, r: float) -> list[tuple[int, int]]:
    """All index pairs (i < j, sorted) of points at most ``r`` apart: the points are binned into
    cells of size r, and only the 3 x 3 neighbouring cells are compared (what a k-d tree's
    pair query gives, without importing scipy.spatial at every start-up)."""
    cell = np.floor(pts / r).astype(np.int64)
    cell -= cell.min(axis=0)
    code = cell[:, 0] * (int(cell[:, 1].max()) + 3) + cell[:, 1]
    order = np.argsort(code, kind="stable")
    sorted_code = code[order]
    width = int(cell[:, 1].max()) + 3
    pairs = []
    for dx in (-1, 0, 1):
        for dy in (-1, 0, 1):
            target = code + dx * width + dy
            lo = np.searchsorted(sorted_code, target, side="left")
            hi = np.searchsorted(sorted_code, target, side="right")
            counts = hi - lo
            if not counts.any():
                continue
            i = np.repeat(np.arange(pts.shape[0]), counts)
            start = np.repeat(lo, counts)
            within = np.arange(counts.sum()) - np.repeat(np.cumsum(counts) - counts, counts)
            j = order[start + within]
            keep = (i < j) & (np.linalg.norm(pts[i] - pts[j], axis=1) <= r)
            pairs.append(np.column_stack([i[keep], j[keep]]))
    if not pairs:
        return []
    both = np.unique(np.concatenate(pairs), axis=0)
    return [(int(a), int(b)) for a, b in both]


def chain_edges(edges: np.ndarray) -> np.ndarray:
    """Node indices of 3-node edges, in the order one walks along them."""
    start = {int(e[0]): i for i, e in enumerate(edges)}
    ends = {int(e[2]) for e in edges}
    heads = [i for i, e in enumerate(edges) if int(e[0]) not in ends] or [0]
    seen, out = set(), []
    for h in heads + list(range(len(edges))):
        i = h
        if i in seen:
            continue
        out.append(int(edges[i][0]))
        while i is not None and i not in seen:
            seen.add(i)
            out.extend(int(v) for v in edges[i][1:])
            i = start.get(int(edges[i][2]))
    return np.array(list(dict.fromkeys(out)), dtype=int)


def _find(rep: np.ndarray, i: int) -> int:
    while rep[i] != i:
        rep[i] = rep[rep[i]]
        i = rep[i]
    return i


def _check_jacobians(mesh: Mesh) -> None:
    rule = QuadratureRule.gauss(3)
    _, dn = q9(rule.xi, rule.eta)
    x = mesh.points[mesh.cells]  # (e, 9, 2)
    jac = np.einsum("eka,gkb->egab", x, dn)
    det = jac[..., 0, 0] * jac[..., 1, 1] - jac[..., 0, 1] * jac[..., 1, 0]
    bad = np.nonzero(det.min(axis=1) <= 0)[0]
    if bad.size:
        c = x[bad[0], 8]
        raise MeshError(
            f"{bad.size} element(s) are inverted or degenerate, e.g. the one centred at "
            f"r={c[0]:.4g}, z={c[1]:.4g} mm; check block corners (counter-clockwise) and curves"
        )


__all__ = [
    "Arc",
    "Block",
    "BoundaryLayer",
    "Line",
    "Mesh",
    "MeshError",
    "Q9_EDGES",
    "build_mesh",
    "chain_edges",
    "graded",
]
