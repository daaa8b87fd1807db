"""Model-class selection: candidate classes fitted on B over every load level, ranked by
information criteria and a leave-one-level-out predictive check, and their predictions of the
meniscus configurations with 95 % bands (:mod:`.classes`, :mod:`.joint`, :mod:`.criteria`,
:mod:`.predict`, :mod:`.study`); the theory: docs/theory/selection.md."""
