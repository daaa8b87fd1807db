"""Solving a model in time: sparse linear systems and their factorisation cache (``linear``), the
bordered update (``bordered``), step solvers (``step_solvers``: linear, Newton), BDF integrators,
schedules and output times (``integrators``, ``schedules``), the time stepper object and its
step controls (``stepper``, ``adaptive``), the thin driver with dense output (``integrate``) and
the effort counters (``stats``).

May import: ``core``, ``io``, ``fem``, ``physics``.
"""
