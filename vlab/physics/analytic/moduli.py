"""Drained moduli of an isotropic linear elastic solid matrix."""

from __future__ import annotations

from dataclasses import dataclass

from vlab.core.ranges import POISSON, POSITIVE

__all__ = ["ElasticModuli", "elastic_moduli"]


@dataclass(frozen=True)
class ElasticModuli:
    """Drained moduli of an isotropic linear elastic solid matrix (MPa)."""

    E_MPa: float
    nu: float
    HA_MPa: float
    mu_MPa: float
    lambda_MPa: float


def elastic_moduli(E_MPa: float, nu: float) -> ElasticModuli:
    """Aggregate, shear and Lame moduli from Young's modulus and Poisson's ratio."""
    E = POSITIVE.check("E_MPa", E_MPa)
    v = POISSON.check("nu", nu)
    return ElasticModuli(
        E_MPa=E,
        nu=v,
        HA_MPa=E * (1 - v) / ((1 + v) * (1 - 2 * v)),
        mu_MPa=E / (2 * (1 + v)),
        lambda_MPa=E * v / ((1 + v) * (1 - 2 * v)),
    )
