# SPDX-FileCopyrightText: 2026 MVC Cage Deform developers
#
# SPDX-License-Identifier: GPL-3.0-or-later

"""The eq_k helper functions of the note, accurate for theta in [0, pi).

Closed forms cancel catastrophically near theta = 0, so below SERIES_SWITCH_ANGLE a Taylor series
in theta^2 is used (coefficients from sympy, exact rationals rounded to float64).  Every function
takes theta : (...) float array-like (optional sin and cos of the same shape) and returns a
(...) float64 array of that shape.

Example:

    >>> import numpy as np
    >>> from mvc_cage_addon.core import series
    >>> series.eq2(np.array([0.0, np.pi / 2])).tolist()  # theta / sin(theta)
    [1.0, 1.5707963267948966]
    >>> float(series.eq1(np.array(0.0)))  # the limit of (cos x sin x - x) / sin^3 x
    -0.6666666666666666
"""

import numpy as np

from .tolerances import SERIES_SWITCH_ANGLE, SERIES_TERMS

# Coefficients of theta^(2k), k = 0, 1, ...
_EQ1_SERIES = (
    -0.6666666666666666, -0.2, -0.04047619047619048, -0.006904761904761905,
    -0.0010651154401154401, -0.00015344895404419213, -2.1031850644945883e-05,
    -2.7752880591932877e-06, -3.5547438979914857e-07, -4.4455088383492994e-08,
    -5.451608923746391e-09, -6.577162419890202e-10, -7.82638894546464e-11,
    -9.203614011768182e-12, -1.0713272058734766e-12, -1.235990903462564e-13,
)
_EQ2_SERIES = (
    1.0, 0.16666666666666666, 0.019444444444444445, 0.00205026455026455,
    0.0002099867724867725, 2.1336045641601196e-05, 2.1633474427786596e-06,
    2.192327134456764e-07, 2.2213930853920414e-08, 2.2507674795567867e-09,
    2.280510770721821e-10, 2.3106421580996967e-11, 2.3411704028931947e-12,
    2.3721016693292245e-13, 2.4034415154237358e-14, 2.435195398382432e-15,
)
_EQ4_SERIES = (
    -1.6, -0.5714285714285714, -0.14285714285714285, -0.03044733044733045,
    -0.005849111206254063, -0.0010393112178826464, -0.00017359727064442283,
    -2.7572861521133814e-05, -4.200631638385298e-06, -6.179267966187663e-07,
    -8.823234602816122e-08, -1.2280278289216499e-08, -1.671681028185284e-09,
    -2.2318897343656548e-10, -2.9293288363526086e-11, -3.786847799350341e-12,
)


def _horner(coefficients: tuple, x2: np.ndarray) -> np.ndarray:
    result = np.full_like(x2, coefficients[SERIES_TERMS - 1])
    for c in coefficients[SERIES_TERMS - 2::-1]:
        result *= x2
        result += c
    return result


def _trig(theta, sin, cos):
    theta = np.asarray(theta, dtype=np.float64)
    if sin is None:
        sin = np.sin(theta)
    if cos is None:
        cos = np.cos(theta)
    return theta, np.asarray(sin, dtype=np.float64), np.asarray(cos, dtype=np.float64)


def _blend(theta, closed, series_coefficients):
    """Series where theta < switch, closed form elsewhere; closed is a callable on a mask."""
    small = theta < SERIES_SWITCH_ANGLE
    out = np.empty_like(theta)
    if small.any():
        out[small] = _horner(series_coefficients, theta[small] ** 2)
    large = ~small
    if large.any():
        out[large] = closed(large)
    return out


def eq1_closed(theta, sin=None, cos=None) -> np.ndarray:
    """(cos x sin x - x) / sin^3 x, closed form only.  theta : (...) float."""
    theta, sin, cos = _trig(theta, sin, cos)
    return (cos * sin - theta) / sin**3


def eq2_closed(theta, sin=None, cos=None) -> np.ndarray:
    """x / sin x, closed form only.  theta : (...) float."""
    theta, sin, cos = _trig(theta, sin, cos)
    return theta / sin


def eq4_closed(theta, sin=None, cos=None) -> np.ndarray:
    """3 eq1 - eq6 = (3 eq1 + 2 cos x) / sin^2 x, closed form only.  theta : (...) float."""
    theta, sin, cos = _trig(theta, sin, cos)
    return (3.0 * eq1_closed(theta, sin, cos) + 2.0 * cos) / sin**2


def eq1_series(theta) -> np.ndarray:
    """Taylor series of eq1 in theta^2 (accurate for theta <= SERIES_SWITCH_ANGLE).
    theta : (...) float."""
    return _horner(_EQ1_SERIES, np.asarray(theta, dtype=np.float64) ** 2)


def eq2_series(theta) -> np.ndarray:
    """Taylor series of eq2 in theta^2 (accurate for theta <= SERIES_SWITCH_ANGLE).
    theta : (...) float."""
    return _horner(_EQ2_SERIES, np.asarray(theta, dtype=np.float64) ** 2)


def eq4_series(theta) -> np.ndarray:
    """Taylor series of eq4 in theta^2 (accurate for theta <= SERIES_SWITCH_ANGLE).
    theta : (...) float."""
    return _horner(_EQ4_SERIES, np.asarray(theta, dtype=np.float64) ** 2)


def eq1(theta, sin=None, cos=None) -> np.ndarray:
    """eq1(theta) on [0, pi), series below the switch.  theta : (...) float; sin, cos :
    optional, same shape as theta."""
    theta, sin, cos = _trig(theta, sin, cos)
    return _blend(theta, lambda mask: eq1_closed(theta[mask], sin[mask], cos[mask]), _EQ1_SERIES)


def eq2(theta, sin=None, cos=None) -> np.ndarray:
    """eq2(theta) = theta / sin(theta) on [0, pi).  theta : (...) float; sin, cos as eq1."""
    theta, sin, cos = _trig(theta, sin, cos)
    return _blend(theta, lambda mask: eq2_closed(theta[mask], sin[mask], cos[mask]), _EQ2_SERIES)


def eq4(theta, sin=None, cos=None) -> np.ndarray:
    """eq4(theta) = 3 eq1 - eq6 on [0, pi).  theta : (...) float; sin, cos as eq1."""
    theta, sin, cos = _trig(theta, sin, cos)
    return _blend(theta, lambda mask: eq4_closed(theta[mask], sin[mask], cos[mask]), _EQ4_SERIES)
