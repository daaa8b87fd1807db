"""The finite-element machinery: reference elements and quadrature (``element``), structured
block meshes with named boundaries (``mesh``), the bases and assembly of the axisymmetric forms
(``assembly``) and nodal field output for ParaView (``fields``).

May import: ``core``, ``io``.
"""
