"""What a forward solve reuses from the solves before it, and what it makes faster itself: the
rig's meshes by geometry; the stiffness of one region and the contact surfaces' quadrature.  Each
must give what a fresh build gives, and a changed key must miss."""

from __future__ import annotations

from dataclasses import replace

import numpy as np
import pytest
import scipy.sparse as sp
import scipy.sparse.linalg as spla
from conftest import ROOT

from vlab.contact.solver import ContactStepSolver
from vlab.contact.surfaces import SurfaceQuadrature
from vlab.fem.assembly import Basis, assemble, stiffness_local
from vlab.rig import geometry as rg
from vlab.rig.rig_model import model_for
from vlab.scenes import indentation as rig
from vlab.solve import ordering
from vlab.solve.linear import LinearSystem
from vlab.solve.stats import SolverStats
from vlab.workflows.runner import resolve


def test_the_rig_mesh_is_made_once_per_geometry_and_level_and_is_read_only():
    geo = rg.RigGeometry(meniscus=rg.Meniscus())
    mesh = rg.rig_mesh(geo, 0)
    assert rg.rig_mesh(rg.RigGeometry(meniscus=rg.Meniscus()), 0) is mesh  # equal by value
    fresh = rg._build_rig_mesh(geo, 0)
    for name in ("points", "cells", "cell_body", "cell_region"):
        assert np.array_equal(getattr(mesh, name), getattr(fresh, name)), name
        assert not getattr(mesh, name).flags.writeable
    assert mesh.boundaries.keys() == fresh.boundaries.keys()
    assert all(np.array_equal(mesh.boundaries[k], fresh.boundaries[k]) for k in fresh.boundaries)
    with pytest.raises(ValueError):
        mesh.points[0, 0] = 1.0
    taller = rg.rig_mesh(
        replace(geo, disc_height_mm=9.0, indenter_center_z_mm=39.0), 0
    )  # another geometry: another mesh
    assert taller is not mesh and taller.points[:, 1].min() == 0.0
    assert np.isclose(taller.points[taller.boundary_nodes("disc_top_inner"), 1].max(), 9.0)
    assert rg.rig_mesh(geo, 1) is not mesh and rg.rig_mesh(geo, 1).n_cells == 4 * mesh.n_cells


def _same(a, b) -> None:
    """Two sparse arrays are the same array: format, shape, dtypes and every index and value."""
    assert a.format == b.format and a.shape == b.shape
    assert a.indices.dtype == b.indices.dtype and a.data.dtype == b.data.dtype
    for name in ("indptr", "indices", "data"):
        assert np.array_equal(getattr(a, name), getattr(b, name)), name


def _model_B(**over):
    cfg, source = resolve(ROOT / "rig_configs" / "model_B.toml", [f"{k}={v}" for k, v in over.items()])
    return model_for(rig.scene_from_config(cfg, source), 0).model


def test_the_stiffness_of_a_region_is_the_full_stiffness_on_its_cells():
    """On model B's mesh: the blocks of a region's cells are those of the whole mesh's stiffness
    (to round-off), zero elsewhere; the regions' stiffnesses add up to the whole; K is symmetric."""
    model = _model_B()
    basis = Basis(model.mesh)
    rng = np.random.default_rng(7)
    a = rng.standard_normal((4, 4))
    d = a @ a.T + 4 * np.eye(4)
    full = stiffness_local(basis, d)
    parts = []
    for ir in range(len(model.mesh.regions)):
        cells = np.nonzero(model.mesh.cell_region == ir)[0]
        part = stiffness_local(basis, d, cells)
        others = np.setdiff1d(np.arange(model.mesh.n_cells), cells)
        assert np.all(part[others] == 0.0)
        assert np.allclose(part[cells], full[cells], rtol=1e-13, atol=1e-13 * np.abs(full).max())
        parts.append(part)
    assert np.allclose(sum(parts), full, rtol=0, atol=1e-13 * np.abs(full).max())
    assert np.allclose(full, full.transpose(0, 2, 1), rtol=0, atol=1e-13 * np.abs(full).max())
    b = basis.strain_operator()
    ref = np.einsum("egik,ij,egjl,eg->ekl", b, d, b, basis.dV)
    assert np.allclose(full, ref, rtol=0, atol=1e-13 * np.abs(ref).max())
    K = assemble(full, model._cu, model._cu, model.K.shape)
    assert abs(K - K.T).max() <= 1e-13 * abs(K).max()


def test_the_surface_quadrature_integrates_the_disc_top_and_its_hats_partition_unity():
    """Model B's disc top (r 0-26 mm, flat): the points' areas add up to pi r^2, the hats
    sum to one at every point, and each point lies on its edge's chord."""
    mesh = _model_B().mesh
    q = SurfaceQuadrature.on(mesh, mesh.boundary_edges("disc_top"))
    r_max = mesh.points[:, 0].max()
    assert np.isclose(q.q_dA.sum(), np.pi * r_max**2, rtol=1e-13)
    assert np.allclose(q.q_hat.sum(axis=1), 1.0, rtol=0, atol=1e-15)
    assert np.allclose(q.weights().sum(), q.q_dA.sum(), rtol=1e-14)
    assert np.allclose(q.q_X[:, 1], mesh.points[:, 1].max(), rtol=0, atol=1e-12)
    assert np.all(np.diff(mesh.points[q.nodes, 0]) < 0)  # the chain runs inward (counter-clockwise)


@pytest.mark.parametrize("which", ["step block", "drained block"])
def test_the_minimum_degree_ordering_is_superlus_complete_factorisations(which):
    """minimum_degree reads SuperLU's column order off an incomplete factorisation: it must be
    the order its complete factorisation takes (on model B's step block and displacement block)."""
    model = _model_B()
    if which == "step block":
        s = LinearSystem(model, SolverStats())._sum
        pattern = sp.csc_array((np.ones(s.indices.size), s.indices, s.indptr), shape=s.shape)
    else:
        pattern = model.K[model.u_free][:, model.u_free].tocsc()
    ones = sp.csc_array((np.ones(pattern.nnz), pattern.indices, pattern.indptr), shape=pattern.shape)
    sym = ones + ones.T
    sym.data[:] = 1.0
    sym = (sym + sp.diags_array(np.diff(sym.indptr) + 1.0)).tocsc()
    lu = spla.splu(sym, permc_spec="MMD_AT_PLUS_A", diag_pivot_thresh=0.0)
    assert np.array_equal(ordering.minimum_degree(pattern), np.argsort(lu.perm_c))


def test_the_contact_solvers_constraint_rows_stack_as_scipys_vstack():
    """Model G (disc and meniscus): contact rows, drained pressures and pressure ties, all active
    and all released, stack to sp.vstack's arrays."""
    cfg, source = resolve(ROOT / "rig_configs" / "model_G.toml", [])
    rm = model_for(rig.scene_from_config(cfg, source), 0)
    solver = ContactStepSolver(rm.model, SolverStats(), rm.interfaces, lambda t: 1.0)
    for closed in (True, False):
        state = solver.state.copy()
        for name in state.active:
            state.active[name][:] = closed
        ids = solver._ids(state, fluid=True)
        kinds = {cid[0] for cid in ids}
        assert kinds >= ({"c", "t"} if closed else {"d"})
        got = solver._stack(ids)
        ref = sp.vstack([solver._row(cid) for cid in ids], format="csr")
        _same(got, ref)
        assert got.indptr.dtype == ref.indptr.dtype


def test_the_viscous_history_force_skips_the_branches_stored_zeros_and_sums_the_same():
    """Model B's six branches, each assembled on the whole mesh's pattern and zero outside its
    region: the history force from their stored non-zeros is the full matrices' bit for bit."""
    ve = _model_B().viscoelastic
    rng = np.random.default_rng(9)
    u, v = rng.standard_normal(ve.n_u), rng.standard_normal(ve.size)
    for dt in (None, 0.01, 3.0):
        e, g = ve.coefficients(dt)
        ref = np.zeros(ve.n_u)
        for K, ei, gi, vi in zip(ve.K, e, g, ve.split(v)):
            ref -= K @ (ei * vi - gi * u)
        assert np.array_equal(ve.force(dt, u, v), ref)
    assert all(k.nnz < K.nnz for k, K in zip(ve._products(), ve.K))
