"""What the rig's model is asked at every output time: the instruments' physical quantities
(pore pressure over each gauge's opening, the indenter's travel), the applied force and the
contact record (forces on disc and meniscus, the bottom reaction, the contact radius).

A probe is a function of the state (model dofs, then the contact solver's extra state: the
indenter travel w and the contact pressures) and the time.
"""

from __future__ import annotations

from collections.abc import Callable

import numpy as np

from vlab.rig.instruments import INSTRUMENTS
from vlab.rig.rig_model import RigModel
from vlab.solve.integrate import LinearProbe, LinearSensitivityProbe

Probe = Callable[[np.ndarray, float], float]

CONTACT_COLUMNS = (
    "F_applied_N",
    "F_contact_disc_N",
    "F_contact_meniscus_N",
    "F_reaction_bottom_N",
    "meniscus_load_percent",
    "contact_radius_mm",
    "contact_edge_mm",
)


def contact_radius(contact, lam: np.ndarray) -> float:
    """Contact radius of the pressure distribution around the axis: the radius a of the
    Hertzian distribution p0 sqrt(1 - r^2/a^2) with the same force and second moment,
    a = sqrt(5/2 int p r^2 dA / int p dA).  Unlike the outermost loaded node it varies
    smoothly with the load."""
    q = contact.quad
    p = np.einsum("qa,qa->q", q.q_hat, lam[q.q_hat_pos])
    f = float(np.sum(p * q.q_dA))
    if f <= 0:
        return 0.0
    m2 = float(np.sum(p * q.q_X[:, 0] ** 2 * q.q_dA))
    return float(np.sqrt(2.5 * m2 / f))


def contact_edge(r: np.ndarray, lam: np.ndarray) -> float:
    """Radius of the outermost node carrying contact pressure (a mesh-resolution measure)."""
    loaded = lam > 0
    return float(r[loaded].max()) if loaded.any() else 0.0


def hertz_radius_mm(force_N: float, R_mm: float, E_MPa: float, nu: float) -> float:
    """Contact radius of a sphere on an elastic half-space: a = (3 F R / (4 E*))^(1/3)."""
    e_star = E_MPa / (1 - nu**2)
    return (3 * force_N * R_mm / (4 * e_star)) ** (1.0 / 3.0)


def trace_probes(
    rig: RigModel, slices: dict[str, slice], w_start: float, force: Callable[[float], float]
) -> dict[str, Probe]:
    """``F_N`` (the main-load increment) and one probe per registered instrument: a gauge reads
    the pore pressure (kPa) averaged over its opening, the LVDT the indenter's travel down
    since ``w_start``."""
    probes: dict[str, Probe] = {"F_N": lambda x, t: float(force(t))}
    for inst in INSTRUMENTS.values():
        if inst.quantity == "indenter_travel":
            probes[inst.column] = LinearProbe(_w_index(slices), np.ones(1), 1.0, -w_start)
        elif inst.quantity == "pore_pressure":
            dofs, w = rig.channels[inst.name]
            probes[inst.column] = LinearProbe(np.asarray(dofs), np.asarray(w, float), 1000.0)
        else:
            raise ValueError(f"instrument {inst.name}: no probe reads the quantity {inst.quantity!r}")
    return probes


def contact_probes(
    rig: RigModel, slices: dict[str, slice], indenter_force: Callable[[float], float]
) -> dict[str, Probe]:
    """The contact record (:data:`CONTACT_COLUMNS`)."""
    model = rig.model
    nu = model.dofs.n_u

    def force_on(name: str) -> Probe:
        c = next((s for s in rig.interfaces.spheres if s.name == name), None)
        if c is None:
            return lambda x, t: 0.0
        return lambda x, t: c.force_z_N(x[:nu].reshape(-1, 2), float(x[slices["w"]][0]), x[slices[name]])

    f_disc, f_men = force_on("disc"), force_on("meniscus_top")
    base = rig.interfaces.bases[0] if rig.interfaces.bases else None

    def reaction(x, t):
        if base is not None:  # the floor is a contact: its reaction is the contact force
            return base.force_z_N(x[slices[base.name]])
        return float(np.sum(model.reaction(x, t, rig.bottom_uz)))

    disc_c = rig.interfaces.spheres[0]
    return {
        "F_applied_N": lambda x, t: indenter_force(t),
        "F_contact_disc_N": f_disc,
        "F_contact_meniscus_N": f_men,
        # the whole state: a viscoelastic solid's branch displacements (its last entries) carry load too
        "F_reaction_bottom_N": reaction,
        "meniscus_load_percent": lambda x, t: 100.0 * f_men(x, t) / max(indenter_force(t), 1e-300),
        "contact_radius_mm": lambda x, t: contact_radius(disc_c, x[slices[disc_c.name]]),
        "contact_edge_mm": lambda x, t: contact_edge(disc_c.r, x[slices[disc_c.name]]),
    }


def trace_sensitivity_probes(rig: RigModel, slices: dict[str, slice], s_w_start: np.ndarray) -> dict:
    """The sensitivities of :func:`trace_probes`: a gauge's pressure is linear in the state; the
    travel subtracts the start's travel, whose sensitivity to parameter j is ``s_w_start[j]``;
    the applied force does not depend on material parameters."""
    none = np.zeros(0, int)
    probes = {"F_N": LinearSensitivityProbe(none, np.zeros(0))}
    for inst in INSTRUMENTS.values():
        if inst.quantity == "indenter_travel":
            offsets = np.asarray(s_w_start, float)
            probes[inst.column] = LinearSensitivityProbe(_w_index(slices), np.ones(1), 1.0, offsets)
        elif inst.quantity == "pore_pressure":
            dofs, w = rig.channels[inst.name]
            probes[inst.column] = LinearSensitivityProbe(np.asarray(dofs), np.asarray(w, float), 1000.0)
    return probes


def _w_index(slices: dict[str, slice]) -> np.ndarray:
    """The indenter travel's entry of the state."""
    return np.array([slices["w"].start])
