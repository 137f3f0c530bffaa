"""Custom GTSAM factors, one measurement type per module (installed as ``gcal.factors``).

Each module has a pure, vectorised prediction function with analytic
Jacobians, a ``residual_*`` function that maps it onto the pose tangent
``[ω, v]`` and the geometry vector (shape ``(n, m)``, ``(n, m, 6)``,
``(n, m, P)``), and a ``make_*_factor`` constructor returning a
``gtsam.CustomFactor`` whose error function calls that same residual.
"""
