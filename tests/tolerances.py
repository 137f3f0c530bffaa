"""Tolerances for tests that compare two computations of one quantity, derived from the arithmetic.

Two routes to the same number (a batched and a single evaluation, gcal's
formula and GTSAM's, LAPACK's inverse and gcal's) agree only to rounding, and
how they round depends on the build: the BLAS kernel chosen for the CPU, the
order of a sum, whether multiply-adds are fused. A tolerance is therefore the
scale of the quantities × machine epsilon × a stated factor, never a number
that one build happened to meet (``OPENBLAS_CORETYPE=Haswell`` or ``Prescott``
shows other builds' rounding on one machine).
"""
import numpy as np

EPS = float(np.finfo(float).eps)

# A residual or Jacobian entry of a factor is a few dozen floating-point operations (a rotation, a
# cross product, a norm); each rounds by at most EPS relative to its operands, and different builds
# may round each one the other way: 64 EPS is that count with room to spare.
FEW_OPERATIONS = 64


def rounding(scale: float = 1.0, factor: float = FEW_OPERATIONS) -> float:
    """Absolute tolerance for two computations of quantities of size ``scale`` that differ only by rounding.

    ``scale`` 1 suits metres and radians on a robot about a metre across.
    """
    return factor * EPS * scale


ROUNDING = rounding()
