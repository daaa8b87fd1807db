"""What a forward solve reuses from the solves before it, and what it makes faster itself: the
stiffness of one region and the contact surfaces' quadrature.  Each must give what the plain
computation gives."""

from __future__ import annotations

import numpy as np
from conftest import ROOT

from vlab.contact.surfaces import SurfaceQuadrature
from vlab.fem.assembly import Basis, assemble, stiffness_local
from vlab.rig.rig_model import model_for
from vlab.scenes import indentation as rig
from vlab.workflows.runner import resolve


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
