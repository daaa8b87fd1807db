"""The report layer: multi-page vector PDFs of what runs, studies and the benchmark wrote: reading
run and study folders (:mod:`~vlab.report.readers`), the layout primitives (:mod:`~vlab.report.layout`,
imported as ``rp``), the page sets (study, rig run, verification run, benchmark) and
:func:`vlab.report.build.build_report`, which dispatches a run folder on its scene kind's page set
(:data:`vlab.report.build.PAGE_SETS`).  May import everything below it: ``core``, ``io``, ``fem``,
``physics``, ``solve``, ``contact``, ``rig``, ``scenes``, ``workflows``.  Report functions take
results read from folders (or a record already returned) and never run solves: meshes and load
histories are rebuilt from configurations, nothing is solved.
"""
