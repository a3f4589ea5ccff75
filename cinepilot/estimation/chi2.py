"""Chi-square distribution in closed form: the gate of every Kalman channel.

Pure and dependency-free (no scipy): the filter only needs the CDF and its quantile for
small integer degrees of freedom (1 to 3 measurement axes), which have closed forms.
"""

from __future__ import annotations

import functools
import math

from cinepilot.estimation.types import EstimationError


def chi2_cdf(x: float, dof: int) -> float:
    """Chi-square cumulative distribution for an integer number of degrees of freedom.

    Closed forms (no scipy): the regularised lower incomplete gamma P(k/2, x/2) starts from
    P(1, y) = 1 - exp(-y) or P(1/2, y) = erf(sqrt(y)) and climbs with
    P(a + 1, y) = P(a, y) - y^a exp(-y) / Gamma(a + 1).
    """
    if dof < 1:
        raise EstimationError(f"chi-square needs dof >= 1, got {dof}")
    if x <= 0.0:
        return 0.0
    y = 0.5 * x
    if dof % 2 == 0:
        a, p = 1.0, 1.0 - math.exp(-y)
    else:
        a, p = 0.5, math.erf(math.sqrt(y))
    while a < 0.5 * dof:
        p -= math.exp(a * math.log(y) - y - math.lgamma(a + 1.0))
        a += 1.0
    return min(max(p, 0.0), 1.0)


@functools.lru_cache(maxsize=64)
def chi2_quantile(probability: float, dof: int) -> float:
    """The x with ``chi2_cdf(x, dof) == probability`` (bisection to 1e-10 relative)."""
    if not 0.0 < probability < 1.0:
        raise EstimationError(f"probability must be in (0, 1), got {probability}")
    lo, hi = 0.0, 10.0 * dof + 100.0
    while chi2_cdf(hi, dof) < probability:
        hi *= 2.0
    for _ in range(200):
        mid = 0.5 * (lo + hi)
        if chi2_cdf(mid, dof) < probability:
            lo = mid
        else:
            hi = mid
        if hi - lo < 1e-10 * hi:
            break
    return 0.5 * (lo + hi)
