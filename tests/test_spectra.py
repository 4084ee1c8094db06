"""Spectra -> linear sRGB (jaxpt.spectra) against closed forms, a published chromaticity and
Mitsuba 3's own conversion (where Mitsuba is installed)."""

from __future__ import annotations

import numpy as np
import pytest

from jaxpt.spectra import XYZ_TO_SRGB, blackbody_rgb, read_spd, spectrum_to_rgb

#: Agreement with Mitsuba 3.9's tables (measured: 0.06-0.6 %, the larger on small components):
#: |ours - mitsuba| <= ATOL + RTOL |mitsuba|; a 3 % change in a value is outside it.
ATOL, RTOL = 1e-3, 3e-3
#: The Cornell box spectra of Mitsuba's scene repository (data/mitsuba_scenes/cbox/cbox.xml), thinned.
RED = ([400, 440, 480, 520, 560, 580, 600, 620, 660, 700],
       [0.04, 0.059, 0.06, 0.057, 0.067, 0.099, 0.287, 0.513, 0.638, 0.642])
GREEN = ([400, 440, 480, 500, 520, 540, 560, 600, 660, 700],
         [0.092, 0.097, 0.125, 0.285, 0.472, 0.441, 0.337, 0.16, 0.12, 0.159])
LIGHT = ([400, 500, 600, 700], [0.0, 8.0, 15.6, 18.4])


@pytest.mark.parametrize("r", [0.05, 0.2, 0.78, 1.0])
def test_a_constant_reflectance_is_grey(r):
    rgb, clamped = spectrum_to_rgb(np.array([360.0, 830.0]), np.array([r, r]), emitter=False)
    np.testing.assert_allclose(rgb, r, rtol=2e-3)
    assert not clamped or r == 1.0


def test_a_constant_emission_is_the_equal_energy_white():
    rgb, clamped = spectrum_to_rgb(np.array([360.0, 830.0]), np.array([2.0, 2.0]), emitter=True)
    np.testing.assert_allclose(rgb, 2.0 * XYZ_TO_SRGB.sum(axis=1), rtol=2e-3)
    assert not clamped


def test_outside_the_given_range_the_spectrum_is_zero():
    full = spectrum_to_rgb(np.array([360.0, 830.0]), np.array([1.0, 1.0]), emitter=True)[0]
    half = spectrum_to_rgb(np.array([360.0, 595.0]), np.array([1.0, 1.0]), emitter=True)[0]
    assert half[2] > 0.95 * full[2] and half[0] < 0.6 * full[0]  # blue kept, most red gone


def test_reflectances_clamp_to_one_and_emission_does_not():
    wl, v = np.array([360.0, 830.0]), np.array([3.0, 3.0])
    refl, clamped = spectrum_to_rgb(wl, v, emitter=False)
    assert clamped and np.all(refl <= 1.0)
    emit, clamped = spectrum_to_rgb(wl, v, emitter=True)
    assert not clamped and emit.max() > 3.0


def test_blackbody_at_2856_k_has_the_chromaticity_of_illuminant_a():
    xyz = np.linalg.solve(XYZ_TO_SRGB, blackbody_rgb(2856.0))
    xy = xyz[:2] / xyz.sum()
    np.testing.assert_allclose(xy, [0.44757, 0.40745], atol=5e-4)  # CIE 15: illuminant A


def test_blackbody_luminance_follows_planck():
    # in the visible, hotter is brighter, far faster than T^4 at these temperatures
    y = [np.linalg.solve(XYZ_TO_SRGB, blackbody_rgb(t))[1] for t in (2000.0, 4000.0)]
    assert y[1] / y[0] > 16


def test_spd_files():
    wl, v = read_spd("# comment\n400 0.5\n 500 0.25 # trailing\n\n600 0.1\n")
    np.testing.assert_array_equal(wl, [400, 500, 600])
    np.testing.assert_array_equal(v, [0.5, 0.25, 0.1])
    with pytest.raises(ValueError, match="line 2: expected 'wavelength value', got '500'"):
        read_spd("400 0.5\n500\n")


@pytest.mark.parametrize("spectrum", [RED, GREEN, LIGHT, ([360, 830], [0.5, 0.5])], ids=["red", "green", "light",
                                                                                         "grey"])
@pytest.mark.parametrize("emitter", [False, True])
def test_agrees_with_mitsuba(spectrum, emitter):
    mi = pytest.importorskip("mitsuba")
    mi.set_variant("scalar_rgb")
    wl, v = (np.asarray(x, np.float64) for x in spectrum)
    ref = np.array(mi.spectrum_list_to_srgb(wl.tolist(), v.tolist(), not emitter, not emitter))
    ours = spectrum_to_rgb(wl, v, emitter=emitter)[0]
    np.testing.assert_allclose(ours, ref, atol=ATOL, rtol=RTOL)
    # and the tolerance is tight enough to see a 3 % change in the spectrum
    changed = spectrum_to_rgb(wl, 1.03 * v, emitter=emitter)[0]
    if not np.all(ref >= 1.0 - 1e-6):  # (a reflectance clamped to white stays white)
        assert np.any(np.abs(changed - ref) > ATOL + RTOL * np.abs(ref))
