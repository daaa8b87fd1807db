"""vlab's rules for the materials the documents never fitted, and the study's like-with-like measures.

**The correction rule is ours, not the documents'.**  The documents fitted only the 15 % material
(on experiment B: E 0.25 -> 0.4 MPa, k 85 -> 22.5 mm^4/Ns, 001 §3.2); "for the 10% and 20%
materials the parameters were not determined" (001 §4), and their meniscus variants H and I are
"more or less arbitrarily chosen" factor-2 changes (001 §3.2).  To predict C and D vlab needs
10 % and 20 % materials, so it states a rule of its own: the 15 % fit's correction factors
E_fit / E_ref and k_fit / k_ref applied to the 10 % and 20 % characterisation values (001
Table 1, App. C).  Which 15 % value is the reference is itself a choice, because App. C measured
two 15 % discs a factor 2 apart and warns that the 10 % and 20 % discs were cast like the softer
one (:data:`RULES`):

* ``block_cut`` -- the block-cut 15 % disc the experiments used (``PU15``, 0.25 MPa);
* ``cast`` -- the cast 15 % disc, made like the 10 % and 20 % discs (``PU15_cast``, 0.13 MPa);
* ``none`` -- no correction: the characterisation values as measured.

Under every rule the 15 % meniscus is the fitted disc material itself (the documents' assumption,
000 §4.5: "the material properties of the 15% meniscus ... are assumed equal to those of the
tibial cartilage").  The study predicts with its chosen rule and reports the spread of each
prediction over all three.

Like with like: a prediction's error is shown beside B's own fit residual, the same measure
(model - measured at T1-T5, and V at 12 s) at the same times, in per cent of the measured value and
in units of the sensors' accuracy (:data:`ACCURACY`: P +- 0.06 kPa, V +- 0.0074 mm, 001 App. E).
"""

from __future__ import annotations

from vlab.rig.library import material_parameters

RULE_STATEMENT = (
    "vlab's rule (an assumption of ours, not the documents'): the 15 % fit's correction factors "
    "E_fit/E_ref and k_fit/k_ref applied to each meniscus material's characterisation values; the "
    "15 % meniscus is the fitted disc material"
)
RULES = {
    "block_cut": "PU15",  # the block-cut 15 % disc of the experiments, 0.25 MPa (001 App. C, 15% (2))
    "cast": "PU15_cast",  # the cast 15 % disc, 0.13 MPa, made like the 10 / 20 % discs (001 App. C, 15% (1))
    "none": None,  # characterisation values, no correction
}
RULE_OF_REFERENCE = {ref: rule for rule, ref in RULES.items() if ref is not None}
ACCURACY = {"P": 0.06, "V_mm": 0.0074}  # kPa, mm (001 App. E)


def accuracy_of(channel: str) -> float:
    """The sensor's accuracy of a trace column (``P1_kPa`` ... ``V_mm``)."""
    return ACCURACY["V_mm"] if channel == "V_mm" else ACCURACY["P"]


def rule_factors(
    rule: str, e_fit: float, k_fit: float, reference: dict[str, float] | None = None
) -> tuple[float, float]:
    """(E factor, k factor) of a rule for the fitted 15 % values; ``reference`` (E_MPa, k_mm4_Ns)
    replaces the rule's library reference, e.g. by a virtual characterisation of the disc."""
    if rule not in RULES:
        raise ValueError(f"unknown correction rule {rule!r}; expected one of {', '.join(RULES)}")
    if RULES[rule] is None:
        return 1.0, 1.0
    p = reference or material_parameters(RULES[rule])
    return e_fit / p["E_MPa"], k_fit / p["k_mm4_Ns"]


def derived_meniscus(
    rule: str,
    material: str,
    e_fit: float,
    k_fit: float,
    fitted_material: str = "PU15",
    characterised: dict[str, dict[str, float]] | None = None,
) -> dict[str, float]:
    """E, k and nu of a meniscus of library material ``material`` under ``rule``.

    ``characterised`` ({"disc": {E_MPa, k_mm4_Ns}, "meniscus": {...}}) holds the values a
    virtual characterisation measured (the study's ``start = "characterised"``): they replace
    the library's characterisation values of the meniscus and, for every correcting rule, the
    reference (the disc's own characterisation is then the like-with-like reference)."""
    char = dict(material_parameters(material))
    ref = None
    if characterised:
        char.update({k: characterised["meniscus"][k] for k in ("E_MPa", "k_mm4_Ns")})
        ref = {k: characterised["disc"][k] for k in ("E_MPa", "k_mm4_Ns")}
    if material == fitted_material:  # the 15 % meniscus: the fitted disc material itself
        return {"E_MPa": float(e_fit), "k_mm4_Ns": float(k_fit), "nu": char["nu"]}
    f_e, f_k = rule_factors(rule, e_fit, k_fit, ref)
    return {"E_MPa": char["E_MPa"] * f_e, "k_mm4_Ns": char["k_mm4_Ns"] * f_k, "nu": char["nu"]}
