"""services/fusion/chi2.py gives scipy's chi-square quantiles (an independent implementation:
Cephes/xsf gammaincinv) to within 1e-13 relative, over the fusion's degrees of freedom
(1, 3, 6, 3 x window) and beyond, in both tails."""
from __future__ import annotations

import numpy as np
import pytest
from scipy.stats import chi2

from services.fusion.chi2 import chi2_ppf, gamma_tails

PROBS = [1e-10, 1e-6, 1e-3, 5e-3, 0.025, 0.1, 0.3, 0.5, 0.7, 0.9, 0.975, 0.99, 0.999,
         0.9999, 0.99999, 1.0 - 1e-8]


@pytest.mark.parametrize("dof", [1, 2, 3, 5, 6, 10, 19, 20, 21, 60, 120, 300, 1000, 3000])
def test_chi2_ppf_is_scipys_to_1e_13(dof: int):
    ours = [chi2_ppf(p, dof) for p in PROBS]
    np.testing.assert_allclose(ours, chi2.ppf(PROBS, dof), rtol=1e-13, atol=0.0)


def test_gamma_tails_sum_to_one_and_invert_the_quantile():
    for dof, p in ((3, 0.99999), (6, 0.99999), (1, 0.9999), (60, 0.005), (60, 0.995)):
        lower, upper = gamma_tails(0.5 * dof, 0.5 * chi2_ppf(p, dof))
        assert lower + upper == pytest.approx(1.0, abs=1e-15)
        assert lower == pytest.approx(p, rel=1e-13)


@pytest.mark.parametrize("p, dof", [(0.0, 3), (1.0, 3), (0.5, 0)])
def test_chi2_ppf_refuses_probabilities_outside_0_1_and_no_degrees_of_freedom(p: float, dof: int):
    with pytest.raises(ValueError):
        chi2_ppf(p, dof)
