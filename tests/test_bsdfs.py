"""The BSDFs of :mod:`jaxpt.materials`: sampling against pdf (chi-square, with power checks), pdf
normalisation, eval / pdf / weight consistency, energy (white furnace), Fresnel, reflection and
refraction laws, reciprocity, and finite values / gradients at the numerical extremes.

All lanes go through the full closed set ``ALL`` (so the per-lane type selection is exercised too).
World frame of the statistical tests: normal ``N0`` near the equator of the test sphere and the plane
of incidence spanned by ``N0`` and ``T0``, so that the lobes stay away from the poles of the
(cos theta, phi) binning.
"""

from __future__ import annotations

import functools

import jax
import jax.numpy as jnp
import numpy as np
import pytest
from scipy import stats

from jaxpt.materials import (
    DELTA,
    DIELECTRIC,
    GGX,
    LAMBERTIAN,
    MIRROR,
    TWO_SIDED,
    bsdf_eval,
    bsdf_pdf,
    bsdf_sample,
    fresnel_dielectric,
    ggx_reflected_pdf,
)
from jaxpt.testing import check_pdf_normalised, chi2_direction_test, mean_test_from_stats

ALL = (LAMBERTIAN, MIRROR, DIELECTRIC, GGX)
N = 200_000  # samples per statistical test (one lane count: one compilation)
N0 = np.array([1.0, 0.0, 0.2]) / np.linalg.norm([1.0, 0.0, 0.2])
T0 = np.array([0.0, 1.0, 0.0])
B0 = np.cross(N0, T0)

GGX_ALPHAS = (0.05, 0.2, 0.6)
COS_WI = (1.0, 0.5, 0.05)
LAMBERT_COS = (1.0, 0.05)
N_CHI2 = len(LAMBERT_COS) + len(GGX_ALPHAS) * len(COS_WI)  # consistency chi-square tests (Sidak)
CHI2 = {"n_samples": N, "theta_bins": 32, "phi_bins": 64, "subdivisions": 8, "n_tests": N_CHI2}
ALPHA_MEAN = 1e-3  # family-wise level of each group of mean tests below

_sample = jax.jit(bsdf_sample, static_argnums=0)
_eval = jax.jit(bsdf_eval, static_argnums=0)
_pdf = jax.jit(bsdf_pdf, static_argnums=0)
_full_pdf = jax.jit(ggx_reflected_pdf)


def _wi(cos: float) -> np.ndarray:
    """Unit direction at cos(theta) = ``cos`` from ``N0`` in the (N0, T0) plane."""
    return cos * N0 + np.sqrt(max(0.0, 1.0 - cos * cos)) * T0


def _lanes(m: int, mtype: int, alpha: float = 0.2, ior: float = 1.5, n: np.ndarray = N0,
           wi: np.ndarray | None = None, albedo: object = 1.0) -> dict:
    """Keyword arguments (all but ``types`` and ``u`` / ``wo``) for ``m`` identical lanes."""
    wi = N0 if wi is None else wi
    return {
        "mtype": jnp.full((m,), mtype, jnp.int32),
        "albedo": jnp.broadcast_to(jnp.asarray(albedo, jnp.float32), (m, 3)),
        "alpha": jnp.full((m,), alpha, jnp.float32),
        "ior": jnp.full((m,), ior, jnp.float32),
        "n": jnp.broadcast_to(jnp.asarray(n, jnp.float32), (m, 3)),
        "wi": jnp.broadcast_to(jnp.asarray(wi, jnp.float32), (m, 3)),
    }


def _draw(key: jax.Array, m: int, **kw) -> tuple[object, dict]:
    lanes = _lanes(m, **kw)
    return _sample(ALL, u=jax.random.uniform(key, (m, 3)), **lanes), lanes


def _sampler(**kw):
    return lambda key, m: _draw(key, m, **kw)[0].wo


def _pdf_fn(**kw):
    """bsdf_pdf over world directions; for GGX plus the density below the surface (see module doc)."""

    def pdf(w):
        w = jnp.asarray(w, jnp.float32)
        lanes = _lanes(w.shape[0], **kw)
        p = _pdf(ALL, wo=w, **lanes)
        if kw["mtype"] == GGX:
            below = w @ jnp.asarray(N0, jnp.float32) <= 0.0
            p = p + jnp.where(below, _full_pdf(lanes["alpha"], lanes["n"], lanes["wi"], w), 0.0)
        return p

    return pdf


@functools.cache
def _quad_grid(n_z: int, n_phi: int, rows: int) -> tuple[list[np.ndarray], np.ndarray]:
    """Nodes and weights of :func:`_quad`, in chunks of ``rows`` z rows."""
    x = (np.arange(n_z) + 0.5) * 2.0 / n_z - 1.0
    z, dz = x**3, 3.0 * x**2 * (2.0 / n_z)
    ph = (np.arange(n_phi) + 0.5) * 2.0 * np.pi / n_phi
    w = np.repeat(dz * (2.0 * np.pi / n_phi), n_phi)
    r = np.sqrt(1.0 - z * z)[:, None]
    d = (r * np.cos(ph))[..., None] * T0 + (r * np.sin(ph))[..., None] * N0 + z[:, None, None] * B0
    d = d.reshape(-1, 3).astype(np.float32)
    k = rows * n_phi
    return [d[i:i + k] for i in range(0, len(d), k)], w


def _quad(f, n_z: int = 1024, n_phi: int = 1024) -> np.ndarray:
    """Integral over the sphere of ``f(dirs (m, 3)) -> (m,) or (m, k)``, float64 accumulation.

    Midpoint rule in (x, phi) with pole ``B0`` (normal to the plane of incidence), z = x^3 (nodes
    dense near the plane of incidence, where a grazing GGX lobe is only ~1e-3 rad thick) and phi the
    angle in the plane of incidence from ``T0`` (the horizon of ``N0`` is a cell edge)."""
    chunks, w = _quad_grid(n_z, n_phi, 32)
    vals = np.concatenate([np.asarray(f(jnp.asarray(c)), np.float64) for c in chunks])
    return np.tensordot(w, vals, axes=(0, 0))


# --------------------------------------------------------------------------------------------------
# sampling against pdf
# --------------------------------------------------------------------------------------------------


@pytest.mark.parametrize("cos", LAMBERT_COS)
def test_lambertian_sampling_matches_pdf(cos):
    kw = {"mtype": LAMBERTIAN, "wi": _wi(cos)}
    key = jax.random.PRNGKey(10)
    res = chi2_direction_test(_sampler(**kw), _pdf_fn(**kw), key, **CHI2)
    assert res.consistent, str(res)
    assert abs(res.pdf_total - 1.0) < 1e-4, str(res)
    if cos == 1.0:  # power: cos^1.15 / normalisation instead of cos / pi is rejected
        k = 1.15
        wrong = lambda w: (k + 1) / (2 * np.pi) * np.maximum(np.asarray(w) @ N0, 0.0) ** k
        bad = chi2_direction_test(_sampler(**kw), wrong, key, **CHI2)
        assert not bad.consistent, str(bad)


@pytest.mark.parametrize("cos", COS_WI)
@pytest.mark.parametrize("alpha", GGX_ALPHAS)
def test_ggx_sampling_matches_pdf(alpha, cos):
    kw = {"mtype": GGX, "alpha": alpha, "wi": _wi(cos)}
    key = jax.random.PRNGKey(int(1000 * alpha + 100 * cos))
    res = chi2_direction_test(_sampler(**kw), _pdf_fn(**kw), key, **CHI2)
    assert res.consistent, str(res)
    if cos == 0.5:  # power: the same sampler against the pdf of a 10 % larger alpha is rejected
        bad = chi2_direction_test(_sampler(**kw), _pdf_fn(**{**kw, "alpha": 1.1 * alpha}), key, **CHI2)
        assert not bad.consistent, str(bad)


def test_lambertian_pdf_normalisation():
    """The Lambertian pdf integrates to 1."""
    check_pdf_normalised(_pdf_fn(mtype=LAMBERTIAN, wi=_wi(0.3)))
    assert abs(_quad(_pdf_fn(mtype=LAMBERTIAN, wi=_wi(0.3))) - 1.0) < 1e-4


GGX_PDF_CASES = [(a, c) for a in GGX_ALPHAS for c in (1.0, 0.05)]


@pytest.mark.parametrize("i, alpha, cos", [(i, a, c) for i, (a, c) in enumerate(GGX_PDF_CASES)])
def test_ggx_pdf_normalisation(i, alpha, cos):
    """GGX: the sampler's density over the whole sphere (``ggx_reflected_pdf``) integrates to 1,
    and ``bsdf_pdf`` (0 below the surface) integrates to 1 - P(wo below the surface), P estimated
    from the samples (their fraction with weight 0); Sidak over the cases."""
    kw = {"mtype": GGX, "alpha": alpha, "wi": _wi(cos)}
    s, _ = _draw(jax.random.PRNGKey(20 + i), N, **kw)
    frac = float(jnp.mean((s.wo @ jnp.asarray(N0, jnp.float32)) <= 0.0))
    assert bool(jnp.all((s.pdf > 0) == (s.weight[:, 0] > 0)))
    se_frac = np.sqrt(max(frac * (1 - frac), 1.0 / N) / N)
    full = lambda w: _full_pdf(*(_lanes(w.shape[0], **kw)[k] for k in ("alpha", "n", "wi")), w)
    upper = lambda w: _pdf(ALL, wo=w, **_lanes(w.shape[0], **kw))
    # deterministic quadrature: the upper part to ~1e-5; the full density jumps (to 0) where
    # h = normalize(wi + wo) crosses the horizon, a curve off the grid: error up to ~5e-4
    q_full, q_upper = _quad(full), _quad(upper)
    assert abs(q_full - 1.0) < 1e-3, (alpha, cos, q_full)
    r = mean_test_from_stats(1.0 - q_upper, se_frac, frac, alpha=ALPHA_MEAN / (2 * len(GGX_PDF_CASES)))
    assert r.consistent, f"alpha {alpha} cos {cos}: integral of bsdf_pdf {q_upper}\n{r}"


@pytest.mark.parametrize("cos", [1.0, 0.7, 0.3, 0.05, 1e-3])
def test_white_furnace_energy(cos):
    """Albedo 1: directional albedo <= 1 for every opaque BSDF at this wi (and every single GGX
    weight <= 1); Lambertian and mirror exactly 1."""
    key = jax.random.PRNGKey(80)
    m = 1 << 16
    for mtype in (LAMBERTIAN, MIRROR, GGX):
        for alpha in (GGX_ALPHAS if mtype == GGX else (0.2,)):
            s, _ = _draw(key, m, mtype=mtype, alpha=alpha, wi=_wi(cos))
            w = np.asarray(s.weight)
            assert np.all(w >= 0) and np.all(w <= 1.0 + 1e-6) and w.mean() <= 1.0
            if mtype in (LAMBERTIAN, MIRROR):
                assert np.all(w == 1.0)
                assert np.all(np.asarray(s.is_delta) == DELTA[mtype])


DIELECTRIC_CASES = [(ior, c) for ior in (1.5, 1 / 1.33) for c in (1.0, 0.6, 0.2, 0.02, -1.0, -0.9, -0.5, -0.02)]


def test_dielectric_cases_test_the_fresnel_split():
    """Most of the dielectric cases below have 0 < F < 1, so their reflected fraction is tested."""
    f = [float(fresnel_dielectric(jnp.asarray([c], jnp.float32), jnp.asarray([ior], jnp.float32))[0][0])
         for ior, c in DIELECTRIC_CASES]
    assert sum(0.0 < x < 1.0 for x in f) >= 10


@pytest.mark.parametrize("i, ior, cos", [(i, ior, c) for i, (ior, c) in enumerate(DIELECTRIC_CASES)])
def test_dielectric_white_furnace_energy(i, ior, cos):
    """Dielectric, both sides, ior > 1 and < 1: every weight * eta^2 is exactly 1 (importance
    transport conserves energy), refraction weights are 1 / eta^2, and the reflected fraction is F
    (a binomial z-test, Sidak over the cases)."""
    m = 1 << 16
    wi = _wi(abs(cos)) * np.sign(cos)  # back side: the mirror image through the surface
    s, _ = _draw(jax.random.fold_in(jax.random.PRNGKey(80), i), m, mtype=DIELECTRIC, ior=ior, wi=wi)
    w = np.asarray(s.weight[:, 0], np.float64)
    eta = ior if cos > 0 else 1.0 / ior
    refl = np.asarray(s.wo @ jnp.asarray(N0, jnp.float32)) * cos > 0
    np.testing.assert_allclose(w[refl], 1.0, rtol=1e-6)
    np.testing.assert_allclose(w[~refl], 1.0 / eta**2, rtol=1e-5)
    np.testing.assert_allclose(np.where(refl, w, w * eta**2).mean(), 1.0, rtol=1e-5)
    if eta > 1:
        assert w.mean() <= 1.0
    f = float(fresnel_dielectric(jnp.asarray([cos], jnp.float32), jnp.asarray([ior], jnp.float32))[0][0])
    if f in (0.0, 1.0):
        assert np.all(refl == (f == 1.0))
    else:
        z = (refl.sum() - m * f) / np.sqrt(m * f * (1 - f))
        assert 2 * stats.norm.sf(abs(z)) > ALPHA_MEAN / len(DIELECTRIC_CASES), (ior, cos, f, refl.mean())


def _fresnel_reference(theta_i: np.ndarray, eta: float) -> np.ndarray:
    """Unpolarised Fresnel reflectance from the angle forms (float64), theta_i in (0, pi/2)."""
    st = np.sin(theta_i) / eta
    out = np.ones_like(theta_i)
    ok = st < 1
    tt = np.arcsin(st[ok])
    ti = theta_i[ok]
    rs = -np.sin(ti - tt) / np.sin(ti + tt)
    rp = np.tan(ti - tt) / np.tan(ti + tt)
    out[ok] = 0.5 * (rs**2 + rp**2)
    return out


def test_fresnel_known_values():
    fr = lambda c, ior: np.asarray(fresnel_dielectric(jnp.asarray(c, jnp.float32),
                                                      jnp.full(np.shape(c), ior, jnp.float32))[0])
    # normal incidence ((n - 1) / (n + 1))^2 = 0.04 for n = 1.5, from either side
    np.testing.assert_allclose(fr([1.0, -1.0], 1.5), [0.04, 0.04], rtol=1e-5)
    # Brewster angle (tan theta_B = n): r_p = 0, F = r_s^2 / 2 = sin^2(theta_i - theta_t) / 2
    tb = np.arctan(1.5)
    np.testing.assert_allclose(fr([np.cos(tb)], 1.5), [0.5 * np.sin(tb - (np.pi / 2 - tb)) ** 2], rtol=1e-4)
    # total internal reflection from inside beyond the critical angle asin(1 / 1.5) = 41.81 deg
    crit = np.arcsin(1 / 1.5)
    assert np.all(fr(-np.cos(crit + np.array([1e-3, 0.1, 0.5, 0.8])), 1.5) == 1.0)
    assert np.all(fr(-np.cos(crit - np.array([1e-2, 0.1, 0.5])), 1.5) < 1.0)
    # grazing incidence from outside: F -> 1; index matched: F = 0
    assert fr([0.0], 1.5)[0] == 1.0 and np.all(fr([1.0, 0.5, 1e-3], 1.0) == 0.0)
    # against the angle forms at many angles, both sides and ior below / above 1
    th = np.linspace(0.01, np.pi / 2 - 0.01, 97)
    for ior in (1.5, 1.33, 2.4, 1 / 1.5):
        np.testing.assert_allclose(fr(np.cos(th), ior), _fresnel_reference(th, ior), rtol=2e-4, atol=2e-6)
        np.testing.assert_allclose(fr(-np.cos(th), ior), _fresnel_reference(th, 1 / ior), rtol=2e-4, atol=2e-6)


# --------------------------------------------------------------------------------------------------
# GGX formula, reciprocity
# --------------------------------------------------------------------------------------------------


def _random_pairs(key: jax.Array, m: int, min_cos: float = 0.02) -> tuple[np.ndarray, np.ndarray]:
    """Unit (wi, wo) pairs in world space, both on the front of N0 with cos >= min_cos."""
    d = np.asarray(jax.random.normal(key, (2, 4 * m, 3)), np.float64)
    d /= np.linalg.norm(d, axis=-1, keepdims=True)
    d *= np.sign(d @ N0)[..., None]
    ok = np.all(d @ N0 >= min_cos, axis=0)
    return d[0, ok][:m], d[1, ok][:m]


def _ggx_reference(alpha: float, ci: np.ndarray, co: np.ndarray, ch: np.ndarray) -> np.ndarray:
    """f cos(wo) from the textbook forms: D = alpha^2 / (pi cos^4 (alpha^2 + tan^2)^2),
    Lambda = (sqrt(1 + alpha^2 tan^2) - 1) / 2, G2 = G1(wi) G1(wo) (separable), f = D G2 / (4 ci co)."""
    t2h = (1 - ch**2) / ch**2
    d = alpha**2 / (np.pi * ch**4 * (alpha**2 + t2h) ** 2)
    g1 = lambda c: 1.0 / (1.0 + 0.5 * (np.sqrt(1.0 + alpha**2 * (1 - c**2) / c**2) - 1.0))
    return d * g1(ci) * g1(co) / (4 * ci * co) * co


@pytest.mark.parametrize("alpha", [1e-3, 0.05, 0.2, 0.6, 1.0])
def test_ggx_eval_matches_reference_formula(alpha):
    m = 4096
    wi, wo = _random_pairs(jax.random.PRNGKey(90), m)
    lanes = _lanes(m, GGX, alpha=alpha)
    lanes["wi"] = jnp.asarray(wi, jnp.float32)
    e = np.asarray(_eval(ALL, wo=jnp.asarray(wo, jnp.float32), albedo=lanes.pop("albedo") * 0.5,
                         **{k: v for k, v in lanes.items()}))
    h = (wi + wo) / np.linalg.norm(wi + wo, axis=-1, keepdims=True)
    ref = 0.5 * _ggx_reference(alpha, wi @ N0, wo @ N0, h @ N0)
    np.testing.assert_allclose(e[:, 1], ref, rtol=2e-3, atol=1e-30, err_msg=f"alpha {alpha}")
    assert np.all(e[:, 0] == e[:, 2])


@pytest.mark.parametrize("mtype, alpha", [(LAMBERTIAN, 0.2)] + [(GGX, a) for a in (1e-3, 0.05, 0.2, 0.6, 1.0)])
def test_reciprocity(mtype, alpha):
    """f(wi, wo) = f(wo, wi): eval_cos / cos(wo) is symmetric."""
    m = 4096
    wi, wo = _random_pairs(jax.random.PRNGKey(91), m)
    ci, co = wi @ N0, wo @ N0
    lanes = _lanes(m, mtype, alpha=alpha)
    lanes.pop("wi")
    fwd = np.asarray(_eval(ALL, wi=jnp.asarray(wi, jnp.float32), wo=jnp.asarray(wo, jnp.float32), **lanes))
    bwd = np.asarray(_eval(ALL, wi=jnp.asarray(wo, jnp.float32), wo=jnp.asarray(wi, jnp.float32), **lanes))
    assert np.all(fwd > 0)
    np.testing.assert_allclose(fwd / co[:, None], bwd / ci[:, None], rtol=1e-4, err_msg=f"{mtype} {alpha}")


@pytest.mark.parametrize("mtype", [LAMBERTIAN, GGX])
def test_one_sided(mtype):
    """Either direction on the back side gives 0 (eval and pdf)."""
    m = 4096
    wi, wo = _random_pairs(jax.random.PRNGKey(91), m)
    lanes = _lanes(m, mtype)
    lanes.pop("wi")
    for a, b in ((-wi, wo), (wi, -wo), (-wi, -wo)):
        e = _eval(ALL, wi=jnp.asarray(a, jnp.float32), wo=jnp.asarray(b, jnp.float32), **lanes)
        p = _pdf(ALL, wi=jnp.asarray(a, jnp.float32), wo=jnp.asarray(b, jnp.float32), **lanes)
        assert not np.any(np.asarray(e)) and not np.any(np.asarray(p))


# --------------------------------------------------------------------------------------------------
# specular: reflection and refraction laws
# --------------------------------------------------------------------------------------------------


def _directions(m: int, seed: int) -> np.ndarray:
    d = np.asarray(jax.random.normal(jax.random.PRNGKey(seed), (m, 3)), np.float64)
    return d / np.linalg.norm(d, axis=-1, keepdims=True)


def test_mirror_law_of_reflection():
    m = 4096
    n, wi = _directions(m, 1), _directions(m, 2)
    lanes = dict(_lanes(m, MIRROR, albedo=[0.9, 0.6, 0.3]), n=jnp.asarray(n, jnp.float32),
                 wi=jnp.asarray(wi, jnp.float32))
    s = _sample(ALL, u=jax.random.uniform(jax.random.PRNGKey(3), (m, 3)), **lanes)
    wo = np.asarray(s.wo, np.float64)
    ci = np.sum(n * wi, -1)
    np.testing.assert_allclose(np.sum(n * wo, -1), ci, atol=1e-5)  # equal angles, same side
    np.testing.assert_allclose(np.cross(wi + wo, n), 0.0, atol=1e-5)  # wi + wo along n (coplanar)
    np.testing.assert_allclose(np.linalg.norm(wo, axis=-1), 1.0, atol=1e-5)
    front = ci > 0
    np.testing.assert_array_equal(np.asarray(s.weight)[front], np.broadcast_to([0.9, 0.6, 0.3], (front.sum(), 3))
                                  .astype(np.float32))
    assert not np.any(np.asarray(s.weight)[~front])  # one-sided
    assert np.all(np.asarray(s.is_delta)) and not np.any(np.asarray(s.pdf))
    assert not np.any(np.asarray(_eval(ALL, wo=s.wo, **lanes))) and not np.any(np.asarray(_pdf(ALL, wo=s.wo, **lanes)))


def test_dielectric_snell_law_and_two_sidedness():
    m = 4096
    n, wi = _directions(m, 4), _directions(m, 5)
    ci = np.sum(n * wi, -1)
    for ior in (1.5, 1 / 1.33):
        lanes = dict(_lanes(m, DIELECTRIC, ior=ior), n=jnp.asarray(n, jnp.float32), wi=jnp.asarray(wi, jnp.float32))
        f = np.asarray(fresnel_dielectric(jnp.asarray(ci, jnp.float32), lanes["ior"])[0])
        for u0 in (0.0, 1.0 - 2.0**-24):
            u = jnp.full((m, 3), u0, jnp.float32)
            s = _sample(ALL, u=u, **lanes)
            wo = np.asarray(s.wo, np.float64)
            co = np.sum(n * wo, -1)
            refl = u0 < f
            assert np.all(np.asarray(s.is_delta)) and not np.any(np.asarray(s.pdf))
            np.testing.assert_allclose(np.linalg.norm(wo, axis=-1), 1.0, atol=1e-5)
            # everything is in the plane of incidence
            np.testing.assert_allclose(np.sum(wo * np.cross(wi, n), -1), 0.0, atol=2e-5)
            # reflection: law of reflection, weight 1
            np.testing.assert_allclose(co[refl], ci[refl], atol=1e-5)
            np.testing.assert_allclose(np.cross(wi + wo, n)[refl], 0.0, atol=1e-5)
            # refraction: other side, tangential parts opposed, Snell: sin_t = sin_i / eta
            t = ~refl
            eta = np.where(ci > 0, ior, 1 / ior)[t]  # two-sided: from the back the inverse eta
            assert t.sum() > (m // 3 if u0 > 0 else -1)
            assert np.all(co[t] * ci[t] < 0)
            tan_i, tan_o = wi - ci[:, None] * n, wo - co[:, None] * n
            assert np.all(np.sum(tan_i * tan_o, -1)[t] <= 1e-6)
            np.testing.assert_allclose(np.linalg.norm(tan_o, axis=-1)[t], np.linalg.norm(tan_i, axis=-1)[t] / eta,
                                       atol=2e-5)
            np.testing.assert_allclose(np.asarray(s.weight)[t], np.broadcast_to((1 / eta**2)[:, None], (t.sum(), 3)),
                                       rtol=1e-5)
            np.testing.assert_allclose(np.asarray(s.weight)[refl], 1.0)
            if u0 > 0:
                # reversibility: the reversed path (wi' = wo, from the other side) refracts into wo' = wi
                back = dict(lanes, wi=jnp.asarray(wo, jnp.float32))
                s2 = _sample(ALL, u=u, **back)
                # (ill-conditioned where the exit is grazing: d theta_out / d theta_in = eta cos_i / cos_t)
                good = t & (np.abs(ci) > 0.05)
                np.testing.assert_allclose(np.asarray(s2.wo)[good], wi[good], atol=5e-5)
                np.testing.assert_allclose(np.asarray(s2.weight)[t, 0] * np.asarray(s.weight)[t, 0], 1.0, rtol=1e-5)
        assert not np.any(np.asarray(_eval(ALL, wo=s.wo, **lanes))) and not np.any(np.asarray(_pdf(ALL, wo=s.wo, **lanes)))
    assert TWO_SIDED[DIELECTRIC] and not any(TWO_SIDED[t] for t in (LAMBERTIAN, MIRROR, GGX))


# --------------------------------------------------------------------------------------------------
# structure: albedo factorisation, type selection, numerical extremes
# --------------------------------------------------------------------------------------------------


def _mixed_lanes(m: int, seed: int = 0) -> dict:
    rng = np.random.default_rng(seed)
    n = _directions(m, seed + 100)
    wi = _directions(m, seed + 200)
    return {
        "mtype": jnp.asarray(rng.integers(0, 4, m), jnp.int32),
        "albedo": jnp.asarray(rng.uniform(0, 1, (m, 3)), jnp.float32),
        "alpha": jnp.asarray(rng.choice([1e-3, 0.05, 0.3, 1.0], m), jnp.float32),
        "ior": jnp.asarray(rng.choice([1.5, 1 / 1.33, 2.4], m), jnp.float32),
        "n": jnp.asarray(n, jnp.float32),
        "wi": jnp.asarray(wi, jnp.float32),
    }


def test_albedo_factorisation_and_type_selection():
    m = 4096
    lanes = _mixed_lanes(m)
    u = jax.random.uniform(jax.random.PRNGKey(7), (m, 3))
    s = _sample(ALL, u=u, **lanes)
    s1 = _sample(ALL, u=u, **dict(lanes, albedo=jnp.ones((m, 3))))
    np.testing.assert_allclose(np.asarray(s.weight), np.asarray(lanes["albedo"] * s1.weight[:, :1]), rtol=1e-6)
    np.testing.assert_array_equal(np.asarray(s.wo), np.asarray(s1.wo))
    e = _eval(ALL, wo=s.wo, **lanes)
    e1 = _eval(ALL, wo=s.wo, **dict(lanes, albedo=jnp.ones((m, 3))))
    np.testing.assert_allclose(np.asarray(e), np.asarray(lanes["albedo"] * e1[:, :1]), rtol=1e-6)
    mt = np.asarray(lanes["mtype"])
    np.testing.assert_array_equal(np.asarray(s.is_delta), np.asarray(DELTA)[mt])
    # each type alone gives the same lanes as the full set; lanes of absent types get 0
    for t in ALL:
        st = _sample((t,), u=u, **lanes)
        sel = mt == t
        for a, b in zip(st, s, strict=True):  # (differently fused graphs: float round-off differs)
            np.testing.assert_allclose(np.asarray(a)[sel], np.asarray(b)[sel], rtol=1e-5, atol=1e-6)
        assert not np.any(np.asarray(st.weight)[~sel]) and not np.any(np.asarray(st.pdf)[~sel])
        np.testing.assert_allclose(np.asarray(_eval((t,), wo=s.wo, **lanes))[sel], np.asarray(e)[sel], rtol=1e-5)
        assert not np.any(np.asarray(_eval((t,), wo=s.wo, **lanes))[~sel])
    with pytest.raises(ValueError, match="unknown material type"):
        bsdf_sample((0, 7), u=u, **lanes)


def test_finite_values_and_gradients_at_extremes():
    """Grazing and exactly-normal wi (and the pole of the tangent-frame construction), alpha from 0 to
    2, u at 0 and 1 - ulp, ior 1: all outputs finite, wo unit, and d/d albedo (also alpha and ior) of
    sum(weight), sum(eval) and sum(pdf) finite."""
    cos = np.array([1.0, 0.999999, 0.5, 0.05, 1e-4, 1e-7, 0.0, -1e-7, -0.05, -0.5, -1.0])
    normals = np.array([[0.0, 0.0, 1.0], [0.0, 0.0, -1.0], [1.0, 0.0, 0.0], N0])
    alphas = np.array([0.0, 1e-4, 1e-3, 0.05, 1.0, 2.0])
    iors = np.array([1.0, 1.5, 1 / 1.5])
    one = 1.0 - 2.0**-24
    us = np.array([[0.0, 0.0, 0.0], [one, one, one], [0.0, one, 0.5], [one, 0.0, 0.5], [0.5, 0.25, 0.5]])
    g = np.stack(np.meshgrid(np.arange(len(cos)), np.arange(len(normals)), np.arange(len(alphas)),
                             np.arange(len(iors)), np.arange(len(us)), np.arange(4), indexing="ij"), -1).reshape(-1, 6)
    nn = normals[g[:, 1]] / np.linalg.norm(normals[g[:, 1]], axis=-1, keepdims=True)
    tang = np.cross(nn, [0.3, 0.7, 0.1])
    tang /= np.linalg.norm(tang, axis=-1, keepdims=True)
    c = cos[g[:, 0]]
    wi = c[:, None] * nn + np.sqrt(1 - c * c)[:, None] * tang
    wi = np.where((np.abs(c) == 1.0)[:, None], np.sign(c)[:, None] * nn, wi)  # exactly along +-n
    m = len(g)
    lanes = {"mtype": jnp.asarray(g[:, 5], jnp.int32), "albedo": jnp.full((m, 3), 0.7, jnp.float32),
                 "alpha": jnp.asarray(alphas[g[:, 2]], jnp.float32), "ior": jnp.asarray(iors[g[:, 3]], jnp.float32),
                 "n": jnp.asarray(nn, jnp.float32), "wi": jnp.asarray(wi, jnp.float32)}
    u = jnp.asarray(us[g[:, 4]], jnp.float32)
    s = _sample(ALL, u=u, **lanes)
    for x in s:
        assert np.all(np.isfinite(np.asarray(x)))
    np.testing.assert_allclose(np.linalg.norm(np.asarray(s.wo), axis=-1), 1.0, atol=1e-5)
    assert np.all(np.asarray(s.weight) >= 0) and np.all(np.asarray(s.pdf) >= 0)
    # eval / pdf at the sampled wo, at wo = wi, wo = -wi (no half vector) and a grazing wo
    wos = [s.wo, lanes["wi"], -lanes["wi"], jnp.asarray(tang, jnp.float32)]
    for wo in wos:
        assert np.all(np.isfinite(np.asarray(_eval(ALL, wo=wo, **lanes))))
        assert np.all(np.isfinite(np.asarray(_pdf(ALL, wo=wo, **lanes))))

    def total(albedo, alpha, ior):
        kw = dict(lanes, albedo=albedo, alpha=alpha, ior=ior)
        out = jnp.sum(bsdf_sample(ALL, u=u, **kw).weight)
        for wo in wos:
            out = out + jnp.sum(bsdf_eval(ALL, wo=wo, **kw)) + jnp.sum(bsdf_pdf(ALL, wo=wo, **kw))
        return out

    grads = jax.jit(jax.grad(total, argnums=(0, 1, 2)))(lanes["albedo"], lanes["alpha"], lanes["ior"])
    for name, gr in zip(("albedo", "alpha", "ior"), grads, strict=True):
        bad = ~np.isfinite(np.asarray(gr))
        assert not np.any(bad), f"non-finite d/d {name} in {bad.sum()} lanes, e.g. {g[np.argwhere(bad)[0][0]]}"
