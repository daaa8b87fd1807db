"""Geometry and mesh of the indentation rig (001 Fig. 4 and App. F; 000 Fig. 4.1).

Axisymmetric, z up, disc bottom at z = 0.  The disc is r 0-26 x z 0-10 mm; the
indenter is a rigid sphere of radius 30 mm with its centre on the axis at
z = 40, touching the disc top at the axis.  The optional meniscus is a wedge
whose bottom lies flat on the disc between r = 10 and 20 mm and whose top lies
on the indenter sphere (so its inner edge is 1.71573 mm high and its outer
edge 7.63932 mm).  The cavity between indenter, disc and meniscus drains
through the indenter's holes.

The disc mesh is split radially at the contact zone's edge, at the meniscus'
inner and outer radii, and graded toward the top surface (contact and
drainage boundary layers); the meniscus bottom matches the disc top node for
node (small-sliding contact needs a conforming interface).
"""

from __future__ import annotations

from dataclasses import dataclass
from functools import lru_cache

import numpy as np

from vlab.core.errors import GeometryError
from vlab.fem.mesh import Arc, Block, BoundaryLayer, Mesh, build_mesh

GEOMETRY_TOL_MM = 1e-6

# element counts at refine = 0 (doubled per level)
CONTACT_ZONE_MM = 6.0  # the disc's contact zone: r 0-6 mm, finest radial elements
N_CONTACT = 12  # 0.5 mm
N_CAVITY = 4  # r 6-10: 1 mm
N_UNDER_MENISCUS = 10  # r 10-20: 1 mm
N_RIM = 6  # r 20-26: 1 mm
N_THICKNESS = 8
THICKNESS_GRADING = BoundaryLayer(first=0.03, growth=1.3, at="end")  # 0.3 mm under the indenter
N_MENISCUS_HEIGHT = 4
N_LAYER = 3  # elements through each surface layer of a layered disc


@dataclass(frozen=True)
class Meniscus:
    """The wedge-shaped ring: flat bottom on the disc, top on the indenter sphere.

    ``inner_height_mm`` and ``outer_height_mm`` (above the disc top) default to the
    sphere's; given explicitly they must match it: the ring is cut to fit the indenter.
    """

    r_inner_mm: float = 10.0
    r_outer_mm: float = 20.0
    inner_height_mm: float | None = None
    outer_height_mm: float | None = None


@dataclass(frozen=True)
class RigGeometry:
    """The rig's shapes.  ``top_layer_mm`` / ``bottom_layer_mm`` split the disc into surface
    layers and a core (regions disc_top_layer, disc, disc_bottom_layer): the documents
    suspect less permeable surfaces from the casting process (001 §5.1, 000 §4.5)."""

    disc_radius_mm: float = 26.0
    disc_height_mm: float = 10.0
    indenter_radius_mm: float = 30.0
    indenter_center_z_mm: float = 40.0
    meniscus: Meniscus | None = None
    top_layer_mm: float = 0.0
    bottom_layer_mm: float = 0.0

    def sphere_z(self, r: float | np.ndarray) -> np.ndarray:
        """Height of the indenter's lower surface at radius r (undeformed)."""
        r = np.asarray(r, float)
        return self.indenter_center_z_mm - np.sqrt(self.indenter_radius_mm**2 - r**2)

    def validate(self) -> None:
        """Raise GeometryError for geometry the rig cannot have."""
        h, rd, rs = self.disc_height_mm, self.disc_radius_mm, self.indenter_radius_mm
        for key, v in (
            ("geometry.disc_radius_mm", rd),
            ("geometry.disc_height_mm", h),
            ("geometry.indenter_radius_mm", rs),
        ):
            if not v > 0:
                raise GeometryError(key, f"{v!r} is outside the allowed range (0, inf)")
        tip = self.indenter_center_z_mm - rs
        if tip < h - GEOMETRY_TOL_MM:
            raise GeometryError(
                "geometry.indenter_center_z_mm",
                f"the indenter overlaps the disc: its lowest point z = {tip:g} mm is "
                f"below the disc top z = {h:g} mm; allowed: indenter_center_z_mm = "
                f"disc_height_mm + indenter_radius_mm = {h + rs:g}",
            )
        if tip > h + GEOMETRY_TOL_MM:
            raise GeometryError(
                "geometry.indenter_center_z_mm",
                f"the indenter does not touch the disc (gap {tip - h:g} mm); allowed: "
                f"indenter_center_z_mm = disc_height_mm + indenter_radius_mm = {h + rs:g}",
            )
        for key, v in (
            ("disc.top_layer_mm", self.top_layer_mm),
            ("disc.bottom_layer_mm", self.bottom_layer_mm),
        ):
            if v < 0:
                raise GeometryError(key, f"{v!r} is outside the allowed range [0, disc_height_mm)")
        if self.top_layer_mm + self.bottom_layer_mm >= h - GEOMETRY_TOL_MM:
            raise GeometryError(
                "disc.top_layer_mm",
                f"the surface layers ({self.top_layer_mm:g} + "
                f"{self.bottom_layer_mm:g} mm) leave no core in a {h:g} mm disc",
            )
        m = self.meniscus
        if m is None:
            return
        if not 0 < m.r_inner_mm < m.r_outer_mm:
            raise GeometryError(
                "meniscus.r_inner_mm",
                f"meniscus radii must satisfy 0 < r_inner < "
                f"r_outer, got {m.r_inner_mm:g} and {m.r_outer_mm:g}",
            )
        if m.r_outer_mm > rd - GEOMETRY_TOL_MM:
            raise GeometryError(
                "meniscus.r_outer_mm",
                f"{m.r_outer_mm:g} is outside the allowed range (r_inner, disc_radius_mm = {rd:g})",
            )
        if m.r_outer_mm >= rs:
            raise GeometryError(
                "meniscus.r_outer_mm",
                f"{m.r_outer_mm:g} mm reaches beyond the indenter sphere (radius {rs:g} mm)",
            )
        if m.r_inner_mm <= CONTACT_ZONE_MM:
            raise GeometryError(
                "meniscus.r_inner_mm",
                f"{m.r_inner_mm:g} is outside the allowed "
                f"range ({CONTACT_ZONE_MM:g}, r_outer): the meniscus would overlap the "
                "disc's contact zone",
            )
        for key, r, given in (
            ("meniscus.inner_height_mm", m.r_inner_mm, m.inner_height_mm),
            ("meniscus.outer_height_mm", m.r_outer_mm, m.outer_height_mm),
        ):
            if given is None:
                continue
            fit = float(self.sphere_z(r)) - h
            if given > fit + GEOMETRY_TOL_MM:
                raise GeometryError(
                    key,
                    f"{given:g} mm: the meniscus overlaps the indenter at r = "
                    f"{r:g} mm; allowed: {fit:.6g} (the sphere's height there)",
                )
            if given < fit - GEOMETRY_TOL_MM:
                raise GeometryError(
                    key,
                    f"{given:g} mm: the meniscus does not touch the indenter at "
                    f"r = {r:g} mm; allowed: {fit:.6g} (the sphere's height there)",
                )


MESHES_KEPT = 8  # a refine-2 mesh of the rig is under 2 MB


def rig_mesh(geo: RigGeometry, refine: int = 0) -> Mesh:
    """Blocks of the disc (and the meniscus, when there is one), refined 2**refine times.

    Built once per (geometry, level): the mesh depends on nothing else (the geometry is a frozen
    dataclass, compared by value), and a calibration, a sweep or a study solves the same
    geometry again and again with other materials.  The last :data:`MESHES_KEPT` meshes are
    kept and shared, so their arrays are read-only."""
    geo.validate()
    return _shared_mesh(geo, int(refine))


@lru_cache(maxsize=MESHES_KEPT)
def _shared_mesh(geo: RigGeometry, refine: int) -> Mesh:
    return _read_only(_build_rig_mesh(geo, refine))


def _read_only(mesh: Mesh) -> Mesh:
    arrays = [mesh.points, mesh.cells, mesh.cell_body, mesh.cell_region]
    for a in [*arrays, *mesh.boundaries.values(), *mesh.boundary_cells.values()]:
        a.setflags(write=False)
    return mesh


def _build_rig_mesh(geo: RigGeometry, refine: int) -> Mesh:
    h, rd = geo.disc_height_mm, geo.disc_radius_mm
    m = geo.meniscus
    r_in, r_out = (m.r_inner_mm, m.r_outer_mm) if m else (10.0, 20.0)
    r_in, r_out = min(r_in, rd), min(r_out, rd)
    breaks = [0.0, CONTACT_ZONE_MM, r_in, r_out, rd]
    counts = [N_CONTACT, N_CAVITY, N_UNDER_MENISCUS, N_RIM]
    blocks = []
    for i, (a, b, n) in enumerate(zip(breaks[:-1], breaks[1:], counts)):
        if b - a <= GEOMETRY_TOL_MM:
            continue
        names = {"bottom": "disc_bottom"}
        if i == 0:
            names["left"] = "disc_axis"
        if b == rd:
            names["right"] = "disc_outer"
        if m is None:
            names["top"] = "disc_top"
        else:
            names["top"] = {
                0: "disc_top_inner",
                1: "disc_top_inner",
                2: "disc_top_meniscus",
                3: "disc_top_outer",
            }[i]
        for z0, z1, ny, grading, region, on_bottom, on_top in _thickness_blocks(geo):
            nm = {
                k: v
                for k, v in names.items()
                if (k == "bottom" and on_bottom) or (k == "top" and on_top) or k in ("left", "right")
            }
            blocks.append(
                Block(
                    ((a, z0), (b, z0), (b, z1), (a, z1)),
                    n,
                    ny,
                    1.0,
                    grading,
                    names=nm,
                    body="disc",
                    region=region,
                )
            )
    if m is not None:
        zi = float(geo.sphere_z(m.r_inner_mm))
        zo = float(geo.sphere_z(m.r_outer_mm))
        center = (0.0, geo.indenter_center_z_mm)
        blocks.append(
            Block(
                ((m.r_inner_mm, h), (m.r_outer_mm, h), (m.r_outer_mm, zo), (m.r_inner_mm, zi)),
                N_UNDER_MENISCUS,
                N_MENISCUS_HEIGHT,
                curves={"top": Arc(center)},
                names={
                    "bottom": "meniscus_bottom",
                    "right": "meniscus_outer",
                    "top": "meniscus_top",
                    "left": "meniscus_inner",
                },
                body="meniscus",
                region="meniscus",
            )
        )
    return build_mesh([b.refined(refine) for b in blocks])


def _thickness_blocks(geo: RigGeometry) -> list[tuple]:
    """(z0, z1, elements, grading, region, is_bottom, is_top) of the disc's z-layers."""
    h, t, b = geo.disc_height_mm, geo.top_layer_mm, geo.bottom_layer_mm
    if t <= 0 and b <= 0:
        return [(0.0, h, N_THICKNESS, THICKNESS_GRADING, "disc", True, True)]
    out = []
    core_lo, core_hi = b, h - t
    if b > 0:
        out.append((0.0, b, N_LAYER, 1.0, "disc_bottom_layer", True, False))
    out.append((core_lo, core_hi, N_THICKNESS, 1.0 if t > 0 else THICKNESS_GRADING, "disc", b <= 0, t <= 0))
    if t > 0:
        out.append(
            (
                core_hi,
                h,
                N_LAYER,
                BoundaryLayer(first=min(0.3, 0.5 * t) / t, growth=1.3, at="end"),
                "disc_top_layer",
                False,
                True,
            )
        )
    return out


def channel_weights(
    mesh: Mesh, bottom: str, r_center_mm: float, diameter_mm: float, n_samples: int = 64
) -> tuple[np.ndarray, np.ndarray]:
    """Nodes and weights that average the pressure over a circular channel opening.

    The opening is a disc of the given diameter in the bottom plane, centred at
    distance r_center from the axis; an axisymmetric field p(r) averages over it
    with the weight of the arc of radius r inside the opening.  The pressure's
    trace on the bottom is linear between corner nodes (Q1), so the average is
    a fixed combination of corner-node pressures.
    """
    nodes = mesh.boundary_nodes(bottom)
    corners = np.intersect1d(nodes, mesh.vertex_nodes())
    r_nodes = mesh.points[corners, 0]
    order = np.argsort(r_nodes)
    corners, r_nodes = corners[order], r_nodes[order]
    rho = 0.5 * diameter_mm
    lo, hi = max(r_center_mm - rho, 0.0), r_center_mm + rho
    # midpoint samples in r with the arc-length weight of the opening
    edges = np.linspace(lo, hi, n_samples + 1)
    r = 0.5 * (edges[1:] + edges[:-1])
    if r_center_mm <= 1e-12:
        wt = 2 * np.pi * r  # centred on the axis: full circles
    else:
        c = np.clip((r**2 + r_center_mm**2 - rho**2) / (2 * r * r_center_mm), -1.0, 1.0)
        wt = 2 * r * np.arccos(c)
    wt = wt * np.diff(edges)
    j = np.clip(np.searchsorted(r_nodes, r) - 1, 0, r_nodes.size - 2)
    t = (r - r_nodes[j]) / (r_nodes[j + 1] - r_nodes[j])
    weights = np.zeros(corners.size)
    np.add.at(weights, j, wt * (1 - t))
    np.add.at(weights, j + 1, wt * t)
    weights /= weights.sum()
    keep = weights > 0
    return corners[keep], weights[keep]
