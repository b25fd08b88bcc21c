"""(J Jᵀ + λ I)⁻¹ for a 3-row Jacobian, in closed form.

Both the impedance law (J^#) and the observer's Cartesian force need the inverse of this
symmetric positive-definite 3×3 matrix at every 1 kHz tick; ``np.linalg.inv`` and
``np.linalg.solve`` spend most of their ~15 µs each on argument handling at this size.
The adjugate over the determinant, in plain floats, is the same inverse to round-off for
a well-conditioned J (relative ~1e-15); its error grows with the condition number, like
any inverse, and near a singularity (rank-2 J, λ = 1e-6) it reaches ~1e-5 relative, i.e.
µN on the forces computed with it.
"""

from __future__ import annotations

import numpy as np
from numpy.typing import NDArray

Mat = NDArray[np.float64]


def damped_gram_inverse(J: Mat, damping: float) -> Mat:
    """(J Jᵀ + ``damping`` I)⁻¹ (3, 3) for ``J`` (3, n); ``damping`` > 0 in [m²] keeps the
    matrix positive definite, so its determinant never vanishes."""
    A = J @ J.T  # (3, 3), symmetric
    (a, b, c), (_, d, e), (_, _, f) = A.tolist()
    a += damping
    d += damping
    f += damping
    # Cofactors of the symmetric matrix [[a b c] [b d e] [c e f]].
    c00 = d * f - e * e
    c01 = c * e - b * f
    c02 = b * e - c * d
    det = a * c00 + b * c01 + c * c02
    s = 1.0 / det
    c11 = (a * f - c * c) * s
    c12 = (b * c - a * e) * s
    c22 = (a * d - b * b) * s
    c00 *= s
    c01 *= s
    c02 *= s
    return np.array([[c00, c01, c02], [c01, c11, c12], [c02, c12, c22]])
