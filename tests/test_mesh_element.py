"""Elements, quadrature, mapped-block meshes and assembly."""

from __future__ import annotations

import numpy as np
import pytest
import scipy.sparse as sp
import scipy.sparse.linalg as spla

from vlab.core.errors import MeshError
from vlab.fem.assembly import Basis, DofMap, assemble, stiffness_local
from vlab.fem.element import Q9_NODES, QuadratureRule, q4, q9
from vlab.fem.mesh import Arc, Block, BoundaryLayer, build_mesh, graded
from vlab.physics.materials import isotropic_d


def test_shape_functions_partition_of_unity_and_nodal():
    n, dn = q9(Q9_NODES[:, 0], Q9_NODES[:, 1])
    assert np.allclose(n, np.eye(9))
    rng = np.random.default_rng(0)
    xi, eta = rng.uniform(-1, 1, 20), rng.uniform(-1, 1, 20)
    n, dn = q9(xi, eta)
    assert np.allclose(n.sum(1), 1) and np.allclose(dn.sum(1), 0)
    # a biquadratic is interpolated exactly
    f = lambda x, y: 1 + x - 2 * y + x * y + x**2 * y**2  # noqa: E731
    assert np.allclose(n @ f(Q9_NODES[:, 0], Q9_NODES[:, 1]), f(xi, eta))
    m, dm = q4(xi, eta)
    assert np.allclose(m.sum(1), 1) and np.allclose(dm.sum(1), 0)


def test_quadrature_integrates_degree_five_exactly():
    r = QuadratureRule.gauss(3)
    assert np.sum(r.weights * r.xi**4 * r.eta**2) == pytest.approx(4 / 15, rel=1e-14)


def test_grading_ratio_and_boundary_layer():
    x = graded(6, 0.2)
    h = np.diff(x)
    assert h[-1] / h[0] == pytest.approx(0.2) and x[0] == 0 and x[-1] == 1
    bl = BoundaryLayer(first=0.01, growth=1.2, at="end")
    p = bl.positions(20)
    h = np.diff(p)
    assert h[-1] == pytest.approx(0.01, rel=1e-6) and np.all(np.diff(h) <= 1e-15)
    p2 = bl.positions(40, refine_factor=2)
    assert np.diff(p2)[-1] == pytest.approx(0.005, rel=1e-6)


def test_arc_edges_lie_on_the_circle_and_volume_is_exact():
    c, rad = (0.0, 40.0), 30.0
    z0 = 40 - np.sqrt(rad**2 - 10**2)
    z1 = 40 - np.sqrt(rad**2 - 20**2)
    blk = Block(((10, 10), (20, 10), (20, z1), (10, z0)), 6, 4, curves={"top": Arc(c)}, names={"top": "top"})
    mesh = build_mesh([blk])
    top = mesh.boundary_nodes("top")
    d = np.hypot(mesh.points[top, 0] - c[0], mesh.points[top, 1] - c[1])
    assert np.allclose(d, rad, rtol=1e-13)
    # volume of a cylinder r in [0, 2], z in [0, 3]
    cyl = build_mesh([Block(((0, 0), (2, 0), (2, 3), (0, 3)), 3, 2, 0.5, 2.0)])
    assert Basis(cyl).dV.sum() == pytest.approx(np.pi * 4 * 3, rel=1e-12)


def test_blocks_of_one_body_merge_and_bodies_stay_apart():
    a = Block(((0, 0), (1, 0), (1, 1), (0, 1)), 2, 2)
    b = Block(((1, 0), (2, 0), (2, 1), (1, 1)), 3, 2)
    m = build_mesh([a, b])
    assert m.n_nodes == 5 * 5 + 7 * 5 - 5  # the shared edge's 5 nodes counted once
    c = Block(((1, 0), (2, 0), (2, 1), (1, 1)), 3, 2, body="other")
    assert build_mesh([a, c]).n_nodes == 5 * 5 + 7 * 5


def test_inverted_block_is_a_clear_error():
    with pytest.raises(MeshError, match="inverted"):
        build_mesh([Block(((0, 0), (0, 1), (1, 1), (1, 0)), 2, 2)])  # clockwise corners


def test_axisymmetric_patch_test_on_curved_graded_mesh():
    """u_r = a r, u_z = b z (uniform stress) is reproduced exactly from boundary values."""
    blk = Block(
        ((1, 0), (4, 0.5), (4, 2), (1, 2)),
        4,
        3,
        0.5,
        2.0,
        curves={"top": Arc((2.5, -3.0))},
        names={"bottom": "b", "right": "r", "top": "t", "left": "l"},
    )
    mesh = build_mesh([blk])
    dofs = DofMap.for_mesh(mesh)
    d = np.broadcast_to(isotropic_d(0.5, 0.3), (mesh.n_cells, 4, 4))
    cu = dofs.cell_u(mesh.cells)
    K = assemble(stiffness_local(Basis(mesh), d), cu, cu, (dofs.n_u, dofs.n_u))
    a, b = 1e-3, -2e-3
    exact = np.column_stack([a * mesh.points[:, 0], b * mesh.points[:, 1]]).ravel()
    bnd = np.unique(np.concatenate([mesh.boundary_nodes(n) for n in "brtl"]))
    fixed = np.concatenate([2 * bnd, 2 * bnd + 1])
    free = np.setdiff1d(np.arange(dofs.n_u), fixed)
    u = exact.copy()
    u[free] = spla.spsolve(K[free][:, free].tocsc(), -K[free][:, fixed] @ exact[fixed])
    assert np.max(np.abs(u - exact)) < 1e-12


def _scipy_sum(local, rows, cols, shape):
    r = np.broadcast_to(rows[:, :, None], local.shape).ravel()
    c = np.broadcast_to(cols[:, None, :], local.shape).ravel()
    m = sp.coo_array((local.ravel(), (r, c)), shape=shape)
    m.sum_duplicates()
    return m.tocsr()


@pytest.mark.parametrize("n, dtype", [(400, np.int32), (400, np.int64), (30, np.int64), (6, np.int32)])
def test_assembly_on_its_pattern_is_scipys_coo_sum_bit_for_bit(n, dtype):
    """Runs of up to 8 duplicates (n = 400: mostly 1-3, as on a mesh) take the pattern's
    first-plus-rest sum; n = 6 makes runs far longer than 8, which take SciPy's path."""
    rng = np.random.default_rng(n)
    rows = rng.integers(0, n, (50, 9)).astype(dtype)
    cols = rng.integers(0, n, (50, 9)).astype(dtype)
    for _ in range(2):  # the second call reuses the cached pattern
        local = rng.normal(size=(50, 9, 9)) * 10.0 ** rng.integers(-8, 8, (50, 9, 9))
        got, ref = assemble(local, rows, cols, (n, n)), _scipy_sum(local, rows, cols, (n, n))
        assert np.array_equal(got.indptr, ref.indptr) and np.array_equal(got.indices, ref.indices)
        assert got.indices.dtype == ref.indices.dtype
        assert np.array_equal(got.data, ref.data)  # the same sums in the same order
