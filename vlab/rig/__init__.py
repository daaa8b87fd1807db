"""The rig: main-load histories and the acquisition chain (gauges, LVDT, ADC).

The names every layer shares (traces, calibration, study, reports) are defined here once.
"""

GAUGES = ("P1", "P2", "P3", "P4")  # the pressure channels under the disc, centre outward (001 App. E)
P_CHANNELS = tuple(f"{g}_kPa" for g in GAUGES)
TRACE_CHANNELS = (*P_CHANNELS, "V_mm")  # what a trace carries besides t_s and F_N
COMPARISON_TIMES = {"T1": 0.8, "T2": 1.72, "T3": 2.5, "T4": 3.5, "T5": 5.0}  # 001 Fig. 12
V_TIME_S = 12.0  # the documents compare the indentation at the end of the 12 s record


def check_value(owner: str, name: str, value: float, *, positive: bool = True) -> float:
    """``value`` as a float if it is finite and > 0 (``positive``) or >= 0; else a ValueError
    naming ``owner.name`` and the allowed range."""
    import math

    if not (math.isfinite(value) and (value > 0 if positive else value >= 0)):
        raise ValueError(f"{owner}.{name} must be finite and {'> 0' if positive else '>= 0'}, got {value!r}")
    return float(value)
