"""The traversal interface: the `Rays` a query takes, the `Hit` it returns and the abstract `Accel`.

Every backend (``bruteforce``, ``grid``, ``embree``; see :mod:`jaxpt.accel`) implements the same
contract, and nothing outside ``jaxpt.accel`` asks which one runs:

* **Rays.** ``origin``, ``direction`` (R, 3) float32 world space; ``tmax`` (R,) float32;
  ``skip`` (R,) int32; ``active`` (R,) bool. A lane with ``active`` False is not traced: it
  misses (and is never blocked).
* **Distances** are in units of ``|direction|`` (the direction need not be unit); a triangle
  counts only where ``0 < t < tmax`` (``tmax = inf``: unbounded).
* **Triangles are two-sided**; their ids are the scene's order (``Scene.triangles``);
  degenerate (zero-area) triangles are never hit. ``skip`` is a triangle id that the ray must
  not hit (self-intersection at the ray's origin), ``-1`` for none.
* **Bad data** (non-finite or zero-length rays) miss, without NaN in the results.
* **Transformations.** The results are the same inside ``jax.jit``, ``vmap``,
  ``lax.while_loop``/``cond`` bodies, ``shard_map`` (with ``check_vma=False``, as the render
  driver runs it), the persistent compilation cache and under
  ``jax.grad``/``jax.jvp``: hits carry no derivative (the inputs are wrapped in
  ``stop_gradient``); a differentiable hit point is recomputed by the caller from the triangle
  and the barycentrics.
* **Bounded backends** (:attr:`Accel.bounded`): a backend that iterates in JAX stops each ray
  after at most :attr:`Accel.step_bound` steps; a ray stopped there (a bug: the bound holds by
  construction) has ``Hit.exceeded`` set, and the renderer raises
  :class:`jaxpt.errors.TraversalBoundError`. Unbounded backends never set it, and callers may
  leave the check out of their programs.

DEVICE: `closest_hit` and `any_hit` are jax functions; the structures are built on the HOST
(:func:`jaxpt.accel.build_accel`).
"""

from __future__ import annotations

import abc
from typing import ClassVar, NamedTuple

import equinox as eqx
import jax
import jax.numpy as jnp
from jax import Array, lax
from jaxtyping import ArrayLike, Bool, Float, Int


class Rays(NamedTuple):
    """A batch of R ray queries (see the module docs for the contract). Build it with
    :meth:`make`, which broadcasts scalars."""

    origin: Float[Array, "R 3"]
    direction: Float[Array, "R 3"]
    tmax: Float[Array, " R"]
    skip: Int[Array, " R"]
    active: Bool[Array, " R"]

    @classmethod
    def make(cls, origin: ArrayLike, direction: ArrayLike, tmax: ArrayLike = jnp.inf, skip: ArrayLike = -1,
             active: ArrayLike = True) -> Rays:
        """Rays with ``origin``, ``direction`` (R, 3) and ``tmax``, ``skip``, ``active`` given per ray
        (R,) or once for all (scalars are broadcast); cast to float32 / int32 / bool."""
        o = jnp.asarray(origin, jnp.float32)
        r = o.shape[:-1]
        return cls(o, jnp.asarray(direction, jnp.float32), jnp.broadcast_to(jnp.asarray(tmax, jnp.float32), r),
                   jnp.broadcast_to(jnp.asarray(skip, jnp.int32), r), jnp.broadcast_to(jnp.asarray(active, bool), r))


class Hit(eqx.Module):
    """Closest-hit record, all (R,).

    ``t`` float32 distance along the given direction (in units of ``|direction|``), +inf on
    miss; ``tri`` int32 triangle index (the scene's order), -1 on miss; ``u``, ``v`` float32
    barycentrics of v1 and v2 (point = (1-u-v) v0 + u v1 + v v2), 0 on miss; ``exceeded`` bool:
    the ray was stopped by the traversal bound (bounded backends only; always False elsewhere).
    """

    t: Array
    tri: Array
    u: Array
    v: Array
    exceeded: Array


class Accel(eqx.Module):
    """A ray-query structure over the N triangles of a scene (device pytree; abstract).

    A backend subclasses it, sets :attr:`name`, :attr:`bounded` and :attr:`lean_codegen`, and
    implements :meth:`_closest` and :meth:`_any` (the registry, :mod:`jaxpt.accel._registry`,
    builds it). Callers use the module functions `closest_hit` and `any_hit`, which stop
    gradients once for every backend, and the static properties below, never the class.
    """

    num_triangles: int = eqx.field(static=True)
    #: bounding-box diagonal of the non-degenerate triangles, world units
    scene_scale: float = eqx.field(static=True)

    #: the registry name of the backend
    name: ClassVar[str] = ""
    #: rays may be stopped at an iteration bound (`Hit.exceeded`); see the module docs
    bounded: ClassVar[bool] = False
    #: the traversal is a few small fused loops: XLA:CPU's lean loop emitters compile the
    #: programs around it faster at the same speed (`jaxpt.compile_options`)
    lean_codegen: ClassVar[bool] = False

    @property
    def step_bound(self) -> int:
        """Most traversal steps per ray of a bounded backend (0: unbounded)."""
        return 0

    def describe(self) -> str:
        """One line for logs: the backend and its size (e.g. ``grid 20x21x20``)."""
        return self.name

    @abc.abstractmethod
    def _closest(self, rays: Rays) -> Hit:
        """The closest hit of every ray (inputs already detached from autodiff)."""

    @abc.abstractmethod
    def _any(self, rays: Rays) -> tuple[Array, Array]:
        """``(blocked, exceeded)``, each (R,) bool: whether any triangle is hit within the range,
        and whether the ray was stopped by the bound (inputs already detached)."""


def _stop(x):
    """stop_gradient on traced values only (an eager call on concrete arrays costs ~40 us of
    dispatch per array and changes nothing: ~1 ms per eager query)."""
    return lax.stop_gradient(x) if isinstance(x, jax.core.Tracer) else x


def _detached(accel: Accel, rays: Rays) -> tuple[Accel, Rays]:
    """The accel and the rays wrapped in stop_gradient OUTSIDE the backends' jitted kernels:
    under jax.grad / jax.jvp the kernels then see symbolic-zero tangents only, so they are not
    differentiated and reuse the executables compiled for plain calls."""
    o = jnp.asarray(rays.origin, jnp.float32)
    r = o.shape[:-1]
    rays = Rays(o, jnp.asarray(rays.direction, jnp.float32),
                jnp.broadcast_to(jnp.asarray(rays.tmax, jnp.float32), r),
                jnp.broadcast_to(jnp.asarray(rays.skip, jnp.int32), r),
                jnp.broadcast_to(jnp.asarray(rays.active, bool), r))
    return jax.tree.map(_stop, accel), jax.tree.map(_stop, rays)


def closest_hit(accel: Accel, rays: Rays) -> Hit:
    """DEVICE, batched closest hit of ``rays`` (:class:`Rays`, R rays) over ``accel``: a
    :class:`Hit` of (R,) arrays (contract: the module docs)."""
    accel, rays = _detached(accel, rays)
    return accel._closest(rays)


def any_hit(accel: Accel, rays: Rays, *, return_exceeded: bool = False
            ) -> Bool[Array, " R"] | tuple[Bool[Array, " R"], Bool[Array, " R"]]:
    """DEVICE, batched occlusion test: (R,) bool, True where a triangle other than ``skip`` is hit
    with ``0 < t < tmax`` (contract: the module docs); each ray may stop at its first hit. With
    ``return_exceeded``: also the (R,) bool flags of rays stopped by the traversal bound."""
    accel, rays = _detached(accel, rays)
    blocked, exceeded = accel._any(rays)
    return (blocked, exceeded) if return_exceeded else blocked


__all__ = ["Accel", "Hit", "Rays", "any_hit", "closest_hit"]
