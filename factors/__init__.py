"""Custom GTSAM factors, one measurement type per module (installed as ``gcal.factors``).

Each module has a pure, vectorised prediction function with analytic
Jacobians, a ``residual_*`` function that maps it onto the pose tangent
``[ω, v]`` and the geometry vector (shape ``(n, m)``, ``(n, m, 6)``,
``(n, m, P)``), a ``make_*_factor`` constructor returning a
``gtsam.CustomFactor`` whose error function calls that same residual, and a
``MEASUREMENT``: the :class:`gcal.factors.measurement.Measurement` that
declares its CSV columns, noise keys, method ids, labels, batched blocks,
factors and simulator. :mod:`gcal.factors.registry` lists them; a new
measurement type is one module here and one line there.
"""
