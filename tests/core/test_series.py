# SPDX-FileCopyrightText: 2026 MVC Cage Deform developers
#
# SPDX-License-Identifier: GPL-3.0-or-later

"""The eq_k helpers: closed forms and series agree across the switch-over and with mpmath."""

import mpmath
import numpy as np
import pytest

from mvc_cage_addon.core import series
from mvc_cage_addon.core.tolerances import SERIES_SWITCH_ANGLE

EXACT = {
    "eq1": lambda x: (mpmath.cos(x) * mpmath.sin(x) - x) / mpmath.sin(x) ** 3,
    "eq2": lambda x: x / mpmath.sin(x),
    "eq4": lambda x: (3 * (mpmath.cos(x) * mpmath.sin(x) - x) / mpmath.sin(x) ** 3
                      + 2 * mpmath.cos(x)) / mpmath.sin(x) ** 2,
}
# Relative accuracy expected from float64 at the switch-over (closed forms lose eps/x^2, eps/x^4).
SWITCH_TOLERANCE = 1e-13


def exact(name, theta):
    with mpmath.workdps(150):  # the exact closed forms cancel too: 1e-30^4 needs > 120 digits
        return np.array([float(EXACT[name](mpmath.mpf(float(t)))) for t in theta])


@pytest.mark.parametrize("name", ["eq1", "eq2", "eq4"])
def test_series_and_closed_form_agree_across_switch(name):
    below = np.linspace(0.8, 1.0, 9) * SERIES_SWITCH_ANGLE
    above = np.linspace(1.0, 1.2, 9) * SERIES_SWITCH_ANGLE
    series_fn = getattr(series, name + "_series")
    closed_fn = getattr(series, name + "_closed")
    for theta in (below, above):
        reference = exact(name, theta)
        np.testing.assert_allclose(series_fn(theta), reference, rtol=SWITCH_TOLERANCE)
        np.testing.assert_allclose(closed_fn(theta), reference, rtol=SWITCH_TOLERANCE)


@pytest.mark.parametrize("name", ["eq1", "eq2", "eq4"])
def test_blended_function_is_accurate_on_whole_range(name):
    theta = np.concatenate([[0.0, 1e-8, 1e-4, 1e-2], np.linspace(0.05, 3.1, 40)])
    reference = exact(name, np.where(theta == 0, 1e-30, theta))
    np.testing.assert_allclose(getattr(series, name)(theta), reference, rtol=5e-15)


def test_closed_form_fails_where_series_is_needed():
    # Guards the reason for the series: at 1e-3 the closed eq4 has lost about eps/x^4 = 2e-4.
    theta = np.array([1e-3])
    error = abs(series.eq4_closed(theta) - exact("eq4", theta)) / abs(exact("eq4", theta))
    assert error > 1e-8
