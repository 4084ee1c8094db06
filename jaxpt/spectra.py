"""Spectra -> linear sRGB, as Mitsuba 3's RGB variants convert the ``<spectrum>`` of a scene file
(host side, numpy; the CIE tables come from the ``colour-science`` package, imported on first use).

jaxpt renders in linear sRGB (Rec. 709 primaries, D65 white). A spectrum given as wavelength:value
pairs (nm) is integrated against the CIE 1931 2-degree colour matching functions:

* a **reflectance** (or any non-emitter spectrum) is lit by the D65 illuminant, normalised so that
  a constant reflectance ``r`` gives ``(r, r, r)`` up to the tables' rounding; the result is clamped
  to ``[0, 1]``;
* an **emitter's** spectrum is radiance itself (no illuminant), normalised by the integral of the
  luminance curve, so that a constant spectrum ``L`` gives ``L * xyz_to_srgb(1, 1, 1)`` (the
  equal-energy white, slightly purple in sRGB); negative components are clamped to 0.

Like Mitsuba, the integral is a 1,000-point rule over 360-830 nm that skips wavelengths outside
the given range (the spectrum is zero there) and interpolates the given values linearly.
:func:`blackbody_rgb` does the same for Planck's law (W m^-2 sr^-1 nm^-1, as Mitsuba's spectral
variants emit it). Agreement with Mitsuba 3.9's ``spectrum_list_to_srgb``: within 0.1 % on smooth
spectra (``tests/test_spectra.py``; the tables differ in their last digits).
"""

from __future__ import annotations

import functools

import numpy as np
from jaxtyping import Float

__all__ = ["CIE_MAX", "CIE_MIN", "CIE_Y_INTEGRAL", "XYZ_TO_SRGB", "blackbody_rgb", "read_spd",
           "spectrum_to_rgb"]

#: The wavelength range of the integration (nm), Mitsuba's ``MI_CIE_MIN``/``MI_CIE_MAX``.
CIE_MIN, CIE_MAX = 360.0, 830.0
#: The integral of the CIE 1931 luminance curve y-bar over that range as Mitsuba 3 normalises
#: emission spectra (its ``MI_CIE_Y_NORMALIZATION`` is the reciprocal).
CIE_Y_INTEGRAL = 106.7502
#: CIE XYZ -> linear sRGB (IEC 61966-2-1), the matrix of Mitsuba's ``xyz_to_srgb``.
XYZ_TO_SRGB = np.array([[3.240479, -1.537150, -0.498535],
                        [-0.969256, 1.875991, 0.041556],
                        [0.055648, -0.204043, 1.057311]])
_STEPS = 1000
_GRID = CIE_MIN + np.arange(_STEPS) / (_STEPS - 1) * (CIE_MAX - CIE_MIN)


@functools.cache
def _tables() -> tuple[np.ndarray, np.ndarray]:
    """``(cmf, d65)`` on :data:`_GRID`: the CIE 1931 2-degree observer, (1000, 3), and the D65
    illuminant scaled so that its luminance (with ``cmf / CIE_Y_INTEGRAL``) is 1, (1000,)."""
    import warnings

    with warnings.catch_warnings():
        warnings.simplefilter("ignore")  # colour-science warns about optional packages it lacks
        import colour
        cmfs = colour.MSDS_CMFS["CIE 1931 2 Degree Standard Observer"]
        # the D series from its basis functions, which reach 830 nm (the 5 nm table stops at 780)
        d65 = colour.sd_CIE_illuminant_D_series(colour.temperature.CCT_to_xy_CIE_D(6504.0))
    cmf = np.stack([np.interp(_GRID, cmfs.wavelengths, cmfs.values[:, k]) for k in range(3)], axis=1)
    d = np.interp(_GRID, d65.wavelengths, d65.values)
    d = d / (np.sum(d * cmf[:, 1]) * (CIE_MAX - CIE_MIN) / _STEPS / CIE_Y_INTEGRAL)
    return cmf, d


def spectrum_to_rgb(wavelengths: Float[np.ndarray, " n"], values: Float[np.ndarray, " n"], *,
                    emitter: bool) -> tuple[Float[np.ndarray, " 3"], bool]:
    """Linear sRGB of a piecewise-linear spectrum (``wavelengths`` in nm, increasing) and whether
    it was clamped (see the module docstring: ``emitter`` picks radiance or reflectance)."""
    wl, v = np.asarray(wavelengths, np.float64), np.asarray(values, np.float64)
    cmf, d65 = _tables()
    inside = (_GRID >= wl[0]) & (_GRID <= wl[-1])
    weight = np.where(inside, np.interp(_GRID, wl, v), 0.0)
    if not emitter:
        weight = weight * d65
    xyz = (cmf * weight[:, None]).sum(axis=0) * (CIE_MAX - CIE_MIN) / _STEPS / CIE_Y_INTEGRAL
    rgb = XYZ_TO_SRGB @ xyz
    clamped = np.clip(rgb, 0.0, None if emitter else 1.0)
    return clamped, bool(np.any(clamped != rgb))


def blackbody_rgb(temperature: float) -> Float[np.ndarray, " 3"]:
    """Linear sRGB radiance of a black body at ``temperature`` kelvin (Planck's law, per nm)."""
    c, h, k = 2.99792458e8, 6.62607004e-34, 1.38064852e-23  # CODATA 2014, as Mitsuba's constants
    lam = _GRID * 1e-9
    radiance = 2 * h * c * c / lam**5 / np.expm1(h * c / (k * lam * temperature)) * 1e-9
    return spectrum_to_rgb(_GRID, radiance, emitter=True)[0]


def read_spd(text: str) -> tuple[np.ndarray, np.ndarray]:
    """``(wavelengths, values)`` of a Mitsuba ``.spd`` file: one ``wavelength value`` pair per line,
    ``#`` comments; raises ``ValueError`` naming the first bad line."""
    rows = []
    for number, line in enumerate(text.splitlines(), 1):
        line = line.split("#", 1)[0].strip()
        if not line:
            continue
        parts = line.split()
        try:
            if len(parts) != 2:
                raise ValueError
            rows.append((float(parts[0]), float(parts[1])))
        except ValueError:
            raise ValueError(f"line {number}: expected 'wavelength value', got {line!r}") from None
    if len(rows) < 2:
        raise ValueError("expected at least two 'wavelength value' lines")
    data = np.asarray(rows)
    return data[:, 0], data[:, 1]
