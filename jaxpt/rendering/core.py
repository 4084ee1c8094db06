"""The pure render core: plans and the exact-size programs, traceable everywhere.

Everything here is a function of arrays and static settings with no host side effects (no
progress, devices, timing or gathering: that is :mod:`jaxpt.rendering.driver`), so it runs inside
``jax.jit``, ``jax.grad``, ``jax.jvp`` and ``jax.vmap``:

* :func:`plan_render` validates a render's settings (:class:`jaxpt.RenderOptions` over the
  scene's, spp, batches) and cuts it into scheduler calls (:class:`Plan`);
* :func:`group_images` is the exact-size program of one call, ``(G, H, W, 3)``, with the three
  differentiation modes (``grad_mode``): the path-replay adjoint as a ``jax.custom_vjp``
  (reverse mode), forward mode through the scheduler, and the unrolled ``"naive"`` check;
* :func:`render_images` renders all batches of a plan in sequence, ``(B, H, W, 3)``;
* :func:`group_adjoint` and :func:`table_vjp` give the path-replay gradients w.r.t. the scene's
  parameter tables (:class:`Tables`) without a primal image.

Shapes: images ``(B, H, W, 3)`` float32 linear RGB, row 0 = top; a cotangent ``(H, W, 3)``.
"""

from __future__ import annotations

from functools import partial
from typing import NamedTuple, no_type_check

import equinox as eqx
import jax
import jax.numpy as jnp
from jaxtyping import Array, ArrayLike, Float, Int, UInt32

from jaxpt.compile_options import scene_jit
from jaxpt.errors import RenderSettingsError
from jaxpt.integrators._naive import naive_images
from jaxpt.integrators._schedule import (
    PathSettings,
    Work,
    adjoint_gradients,
    alpha_rows,
    emission_rows,
    media_rows,
    primal_images,
    primal_images_and_samples,
    table_rows,
)
from jaxpt.options import ExecutionOptions
from jaxpt.sampling import seed_key
from jaxpt.scene import Scene

GRAD_MODES = ("adjoint", "forward", "naive")


#: Why the path-replay adjoint refuses a parameter (the message of that error).
ADJOINT_PARAMETERS_ONLY = (
    "reverse-mode gradients with grad_mode='adjoint' (the path-replay adjoint, the default) are "
    "w.r.t. the albedos, albedo texels, emission, GGX roughness and media only; for another scene parameter "
    "(environment radiance, delta-light intensities, camera, ...) use grad_mode='naive' (autodiff of the unrolled renderer) "
    "or forward mode (jax.jvp with grad_mode='forward')")


class Tables(NamedTuple):
    """The scene tables the path-replay adjoint differentiates (:meth:`jaxpt.Scene.param_tables`)."""

    albedo: jax.Array    # (M, 3)
    texels: jax.Array    # (T, 3)
    emission: jax.Array  # (N, 3) per triangle
    alpha: jax.Array     # (M,) GGX roughness
    emit_texels: jax.Array  # (E, 3) emission textures' texels
    med_albedo: jax.Array   # (K, 3) media's single-scattering albedo
    med_sigma_t: jax.Array  # (K, 3) media's extinction


def scene_tables(scene: Scene) -> Tables:
    return Tables(scene.albedo, scene.texels, scene.emission, scene.mat_alpha, scene.emit_texels, scene.med_albedo,
                  scene.med_sigma_t)


def _with_tables(scene: Scene, tables: Tables) -> Scene:
    return eqx.tree_at(lambda s: (s.albedo, s.texels, s.emission, s.mat_alpha, s.emit_texels, s.med_albedo,
                                  s.med_sigma_t), scene, tuple(tables))


class _Flag(eqx.Module):
    """A static bool carried through a custom_vjp's residuals (no array leaves)."""

    value: bool = eqx.field(static=True)


def split_table(scene: Scene, grad: Float[Array, "*lead K 3"], with_emission: bool, with_alpha: bool = False
                ) -> Tables:
    """The adjoint's joint-table gradient ``(..., K, 3)`` (rows as in
    :func:`jaxpt.integrators._schedule.adjoint_gradients`) as :class:`Tables` with leading axes
    ``...`` (zeros for the parts it does not hold)."""
    lead = grad.shape[:-2]
    num_mat, num_table = scene.albedo.shape[0], table_rows(scene)
    texels = grad[..., num_mat:num_table, :] if scene.textured else jnp.zeros(lead + scene.texels.shape)
    emission = jnp.zeros(lead + scene.emission.shape, jnp.float32)
    emit_texels = jnp.zeros(lead + scene.emit_texels.shape, jnp.float32)
    num_emission = emission_rows(scene, with_emission)
    if num_emission:
        k = scene.lights.count
        emission = emission.at[..., scene.lights.tri, :].add(grad[..., num_table:num_table + k, :])
        if scene.emission_textured:
            emit_texels = grad[..., num_table + k:num_table + num_emission, :]
    first = num_table + num_emission
    alpha = grad[..., first:first + num_mat, 0] if with_alpha else jnp.zeros(lead + (num_mat,), jnp.float32)
    k = media_rows(scene) // 2
    if k:
        m_first = first + alpha_rows(scene, with_alpha)
        med_albedo, med_sigma = grad[..., m_first:m_first + k, :], grad[..., m_first + k:m_first + 2 * k, :]
    else:
        med_albedo = med_sigma = jnp.zeros(lead + scene.med_albedo.shape, jnp.float32)
    return Tables(grad[..., :num_mat, :], texels, emission, alpha, emit_texels, med_albedo, med_sigma)


@partial(jax.custom_vjp, nondiff_argnums=(0, 1))
def _adjoint_images(work: Work, keep: bool, tables: Tables, scene, root, first_batch):
    return primal_images(_with_tables(scene, tables), root, first_batch, work)


def _adjoint_fwd(work, keep, tables, scene, root, first_batch):
    # symbolic zeros: each input arrives as (value, perturbed); a perturbed scene leaf other than
    # the tables would silently get a zero gradient from this adjoint, so it is an error. The
    # emission and roughness gradients are computed only when they are differentiated. ``keep``:
    # the forward pass keeps each sample's radiance (12 bytes a sample), so that the adjoint
    # replays each path once instead of tracing it again first
    if any(leaf.perturbed for leaf in jax.tree_util.tree_leaves(scene)):
        raise RenderSettingsError(ADJOINT_PARAMETERS_ONLY)
    flags = (_Flag(bool(tables.emission.perturbed or tables.emit_texels.perturbed)), _Flag(bool(tables.alpha.perturbed)),
             _Flag(bool(tables.albedo.perturbed or tables.texels.perturbed)))
    tables, scene, root, first_batch = (
        jax.tree_util.tree_map(lambda x: x.value, a) for a in (tables, scene, root, first_batch))
    full = _with_tables(scene, tables)
    if keep:
        images, samples = primal_images_and_samples(full, root, first_batch, work)
    else:
        images, samples = primal_images(full, root, first_batch, work), None
    return images, (tables, scene, root, first_batch, samples, flags)


def _adjoint_bwd(work, keep, res, ct):
    tables, scene, root, first_batch, samples, (with_emission, with_alpha, with_albedo) = res
    scene = _with_tables(scene, tables)
    grad = adjoint_gradients(scene, root, first_batch, work, ct, with_emission.value, with_alpha.value,
                             radiance=samples, with_albedo=with_albedo.value).sum(axis=0)
    return (split_table(scene, grad, with_emission.value, with_alpha.value), None, None, None)


_adjoint_images.defvjp(_adjoint_fwd, _adjoint_bwd, symbolic_zeros=True)


@scene_jit(static_argnames=("work", "grad_mode", "naive_steps", "keep"))
def group_images(scene: Scene, root: UInt32[Array, " 2"], first_batch: Int[Array, ""], work: Work, grad_mode: str,
                 naive_steps: int, keep: bool = False) -> Float[Array, "G H W 3"]:
    """The images of batches ``first_batch .. first_batch + G - 1`` (``G = work.num_batches``);
    ``keep``: keep each sample's radiance for the reverse pass (:attr:`jaxpt.options.ExecutionOptions.kept_samples`)."""
    if grad_mode == "adjoint":  # the differentiated tables enter once, as their own argument
        tables = scene_tables(scene)
        frozen = _with_tables(scene, jax.tree_util.tree_map(jax.lax.stop_gradient, tables))
        img = _adjoint_images(work, keep, tables, frozen, root, first_batch)
    elif grad_mode == "forward":
        img = primal_images(scene, root, first_batch, work)
    else:
        img = naive_images(scene, root, first_batch, work, naive_steps)
    return img.reshape(work.num_batches, scene.camera.height, scene.camera.width, 3)


@scene_jit(static_argnames=("work", "with_emission", "with_alpha", "with_albedo"))
def group_adjoint(scene: Scene, root: UInt32[Array, " 2"], first_batch: Int[Array, ""], work: Work,
                  cotangent: Float[Array, "G P 3"], with_emission: bool = False, with_alpha: bool = False,
                  with_albedo: bool = True) -> Float[Array, "G K 3"]:
    """The path-replay gradients of batches ``first_batch ..`` w.r.t. the joint parameter table
    (:func:`split_table`); ``cotangent``: d loss / d image per batch (P pixels)."""
    return adjoint_gradients(scene, root, first_batch, work, cotangent, with_emission, with_alpha,
                             with_albedo=with_albedo)


def default_batches(spp: int) -> int:
    """The largest divisor of ``spp`` that is at most 16."""
    return max(d for d in range(1, min(spp, 16) + 1) if spp % d == 0)


class Plan(NamedTuple):
    """How a render is cut into scheduler calls: ``calls`` calls of ``work.num_batches`` batches,
    run with the knobs of ``execution``."""

    work: Work
    batches: int
    calls: int
    execution: ExecutionOptions = ExecutionOptions()


@no_type_check  # the validator of a render's settings: a wrong type gets its one-line message
def plan_render(scene: Scene, spp: int, *, batches: int | None = None, max_depth: int | None = None,
                rr_depth: int | None = None, lanes: int | None = None, group: int | None = None,
                sampler: str | None = None, spread: int = 1, platform: str | None = None) -> Plan:
    """Validate a render's settings and cut it into scheduler calls; raises
    :class:`RenderSettingsError`.

    ``max_depth``, ``rr_depth``, ``lanes``, ``group`` and ``sampler`` override the scene's
    :class:`jaxpt.RenderOptions` (``None`` keeps the scene's; validated there). With no ``group``
    the calls are as large as memory allows but, for ``spread`` devices, at least
    ``min(spread, batches)`` of them (a multiple of ``spread`` where the batch count allows), so
    that every device has work. No ``lanes``: the scene's
    :class:`jaxpt.options.ExecutionOptions` lane count for ``platform`` (default: JAX's default backend)."""
    options = scene.options.replace(max_depth=max_depth, rr_depth=rr_depth, lanes=lanes, group=group,
                                    sampler=sampler)
    if options.integrator == "sppm":
        raise RenderSettingsError(
            f"{scene.source}: integrator 'sppm' (photon mapping) has no batches, standard errors or "
            "gradients: render it with jaxpt.render_sppm (render() dispatches to it), or choose "
            "mis, nee or path")
    if isinstance(spp, bool) or int(spp) != spp or spp < 1:
        raise RenderSettingsError(f"spp must be a positive integer, got {spp!r}")
    spp = int(spp)
    b = default_batches(spp) if batches is None else batches
    if isinstance(b, bool) or int(b) != b or b < 1 or spp % b:
        raise RenderSettingsError(f"batches must be a positive divisor of spp={spp}, got {batches!r}")
    b = int(b)
    n_lanes = options.lanes
    if n_lanes is None:
        n_lanes = options.execution.lanes_on(jax.default_backend() if platform is None else platform)
    per_batch = (spp // b) * scene.camera.num_pixels
    if per_batch >= 2**31:
        raise RenderSettingsError(batch_limit_message(spp, b, scene.camera.num_pixels))
    group = options.group
    if group is None:
        ex = options.execution
        fits = [g for g in range(1, b + 1) if b % g == 0 and g * per_batch <= max(ex.samples_per_call, per_batch)
                and g * scene.camera.num_pixels <= ex.driver_slots]
        if spread > 1:
            fits = ([g for g in fits if (b // g) % spread == 0] or [g for g in fits if b // g >= spread]
                    or [1])
        group = max(fits) if fits else 1
    if b % group:
        raise RenderSettingsError(f"group must divide batches={b}, got {group}")
    paths = PathSettings(lanes=n_lanes, max_depth=options.max_depth, rr_depth=options.rr_depth,
                         stratified=options.sampler == "stratified")
    work = Work(num_batches=group, spp=spp // b, paths=paths)
    return Plan(work, b, b // group, options.execution)


def batch_limit_message(spp: int, batches: int, num_pixels: int) -> str:
    """Why ``spp`` samples per pixel in ``batches`` batches over ``num_pixels`` pixels exceed the
    int32 sample index of one batch (2^31 path samples), and what would fit."""
    pixels = f"{num_pixels:,} pixels"
    if num_pixels >= 2**31:
        return (f"the image has {pixels}, more than the 2^31 path samples one batch can index even at "
                "1 spp; render a smaller image (width/height, --width/--height)")
    fits = [k for k in range(batches, spp + 1) if spp % k == 0 and (spp // k) * num_pixels < 2**31]
    hint = (f"use at least {fits[0]} batches (batches=, --batches; a divisor of spp)" if fits else
            "no divisor of spp fits; render a smaller image")
    return (f"one batch of {spp // batches} spp x {pixels} = {spp // batches * num_pixels:,} path samples "
            f"exceeds the 2^31 that one batch can index; {hint}")


def check_grad_mode(grad_mode: str) -> str:
    """``grad_mode`` if it is one of :data:`GRAD_MODES`; else :class:`RenderSettingsError`."""
    if grad_mode not in GRAD_MODES:
        raise RenderSettingsError(f"grad_mode must be one of {GRAD_MODES}, got {grad_mode!r}")
    return grad_mode


def render_images(scene: Scene, plan: Plan, seed: int | Int[Array, ""], grad_mode: str = "adjoint",
                  naive_steps: int = 64) -> Float[Array, "B H W 3"]:
    """The ``(B, H, W, 3)`` batch images of ``plan`` (:func:`plan_render`), its calls traced in
    sequence on one device: pure and traceable (``seed`` may be traced). Batch ``b`` uses keys
    folded from ``PRNGKey(seed)`` and ``b``; the host driver (:mod:`jaxpt.rendering.driver`) gives the
    same bits. Reverse mode keeps each sample's radiance when the render has at most
    ``plan.execution.kept_samples`` samples (else the adjoint runs each call's primal again)."""
    check_grad_mode(grad_mode)
    root = seed_key(seed)
    g = plan.work.num_batches
    keep = plan.calls * g * plan.work.spp * scene.camera.num_pixels <= plan.execution.kept_samples
    images = [group_images(scene, root, jnp.int32(c * g), plan.work, grad_mode, naive_steps, keep)
              for c in range(plan.calls)]
    return jnp.concatenate(images, axis=0) if len(images) > 1 else images[0]


def table_vjp(scene: Scene, cotangent: Float[ArrayLike, "H W 3"], spp: int, seed: int | Int[Array, ""], *,
              batches: int | None = None,
              max_depth: int | None = None, rr_depth: int | None = None, lanes: int | None = None,
              group: int | None = None, sampler: str | None = None, with_emission: bool = False,
              with_alpha: bool = False, with_albedo: bool = True) -> Tables:
    """``d <cotangent, render(scene, spp, seed, batches=...)> / d`` :class:`Tables` by the
    path-replay adjoint alone (no primal image is rendered); emission and roughness zeros unless
    ``with_emission`` / ``with_alpha``. Traceable (``seed`` may be a traced integer), e.g. inside a
    jitted optimiser step that takes the residual from a render with another seed (a decorrelated
    gradient)."""
    plan = plan_render(scene, spp, batches=batches, max_depth=max_depth, rr_depth=rr_depth, lanes=lanes,
                       group=group, sampler=sampler)
    h, w = scene.camera.height, scene.camera.width
    ct = jnp.broadcast_to(jnp.reshape(jnp.asarray(cotangent, jnp.float32), (1, h * w, 3)),
                          (plan.work.num_batches, h * w, 3))
    root = seed_key(seed)
    table = sum(adjoint_gradients(scene, root, jnp.int32(c * plan.work.num_batches), plan.work, ct,
                                  with_emission, with_alpha, with_albedo=with_albedo).sum(axis=0)
                for c in range(plan.calls)) / plan.batches
    return split_table(scene, table, with_emission, with_alpha)


__all__ = [
    "GRAD_MODES",
    "Plan",
    "Tables",
    "check_grad_mode",
    "default_batches",
    "group_adjoint",
    "group_images",
    "plan_render",
    "render_images",
    "scene_tables",
    "split_table",
    "table_vjp",
]
