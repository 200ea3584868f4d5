"""Batch evaluation: per-formation metrics of a rollout, reduced inside the scan (no trajectories stored).

:func:`sweep` vmaps one formation's metric rollout over a batch of formations (and, optionally, of initial
junction angles and of profiles, e.g. different peak speeds), jit-compiles it once per shape, and shards the
batch axis over all JAX devices with a 1-D ``NamedSharding`` — the same code on one CPU, several GPUs or
several hosts after ``jax.distributed.initialize()``.
"""

from __future__ import annotations

import math
from functools import partial

import jax
import jax.numpy as jnp
import numpy as np
from jax.sharding import Mesh, NamedSharding, PartitionSpec

from jaxbeam import _checks
from jaxbeam._compile import bucket, device_array, persistent_jit
from jaxbeam.formation import Formation
from jaxbeam.geometry import Corridor, Footprint, check_space
from jaxbeam.grid import Grid
from jaxbeam.integrators import resolve
from jaxbeam.limits import TracedLimits, WheelLimits
from jaxbeam.metrics import JACKKNIFE_BOUND, Metrics, empty, fold, sample_metrics
from jaxbeam.motion import PathMotion
from jaxbeam.profile import Profile
from jaxbeam.rollout import count, streamed
from jaxbeam.track import Track

__all__ = ["SweepMetrics", "sweep"]

SweepMetrics = Metrics  # the per-formation result of a sweep: jaxbeam.metrics.Metrics with (B,) arrays
SHORTEST_BATCH = 8  # the smallest padded batch of a sweep without chunk_size


def _metrics_one(formation, motion, beta_f0, dt, limits, space, *, n_steps, integrator, jerk):
    """One formation's metrics: :func:`jaxbeam.rollout.streamed` with the emulator beside it, each sample's
    :func:`~jaxbeam.metrics.sample_metrics` folded into running reductions (no trajectory is stored)."""

    def reduce(acc, sample, emulated):
        metrics = sample_metrics(
            formation,
            sample,
            emulated,
            limits=limits,
            beta_bound=JACKKNIFE_BOUND,
            corridor=space[0],
            footprint=space[1],
        )
        return fold(acc, metrics)

    init = empty(beta_f0.dtype)
    return streamed(formation, motion, beta_f0, dt, n_steps, integrator, reduce, init, order=2 if jerk else 1)


@persistent_jit(static_argnames=("integrator", "jerk", "profile_batched"))
def _sweep_batch(
    formations, track, profile, beta_f0, dt, limits, space=(None, None), *, n_steps, integrator, jerk, profile_batched
):
    """The compiled batch: ``n_steps``, ``dt`` and the limits are traced (:class:`~jaxbeam.limits.TracedLimits`),
    so a new step count, step or limit value reuses the compilation; only whether a jerk limit exists is static.
    ``space``: (corridor, footprint), traced too (a new corridor of the same size or another footprint reuses
    it)."""

    def one(formation, profile, beta_f0):
        motion = PathMotion(track, profile)
        return _metrics_one(
            formation, motion, beta_f0, dt, limits, space, n_steps=n_steps, integrator=integrator, jerk=jerk
        )

    return jax.vmap(one, in_axes=(0, 0 if profile_batched else None, 0))(formations, profile, beta_f0)


def _shard(tree, mesh):
    sharding = NamedSharding(mesh, PartitionSpec("batch"))
    return jax.tree.map(lambda x: jax.device_put(x, sharding), tree)


def _rows(x, take):
    """Rows ``take`` of a concrete array, gathered by NumPy (a JAX gather compiles a program per shape)."""
    return device_array(np.asarray(x)[take])


def sweep(
    formations: Formation,
    track: Track,
    profile: Profile,
    dt: float = 0.01,
    limits: WheelLimits | None = None,
    *,
    beta_f0=None,
    n_steps: int | None = None,
    integrator="rk4",
    jerk: bool | None = None,
    devices=None,
    chunk_size: int | None = None,
    progress=None,
    corridor: Corridor | None = None,
    footprint: Footprint | None = None,
) -> SweepMetrics:
    """Metrics of the IK-driven rollout and its FK emulation for every formation of a batch.

    Each formation's metrics equal those of ``jb.assess(f, traj, jb.emulate(f, traj), limits=limits).metrics``
    for ``traj = jb.simulate(f, track, profile, dt)``: the same rollout, the same emulator and the same metric
    definitions (:mod:`jaxbeam.metrics`), here folded inside the scan so that memory does not grow with the
    number of steps.

    Args:
        formations: a batched :class:`Formation` (leading axis B; see :func:`jaxbeam.stack`), or a
            :class:`~jaxbeam.grid.Grid` from :func:`jaxbeam.grid` (its formations; ``grid.table(result)`` then gives
            the result as columns with the geometry).
        track: the path. profile: one profile, or a batch of B profiles with the same number of pieces
            (e.g. from ``jax.tree.map(lambda *x: jnp.stack(x), *profiles)``); its pieces are padded to their size
            bucket (:meth:`~jaxbeam.profile.Profile.padded`), so profiles of similar size share one program.
        dt: step, s. limits: optional :class:`WheelLimits` to check. beta_f0: (n,) or (B, n) initial β_f.
        n_steps: default covers the longest profile. integrator: ``"rk4"`` (default), ``"heun"``, ``"euler"``.
        jerk: compute the peak wheel jerk (default: when ``limits.max_jerk`` is set).
        devices: devices to shard the batch over (default all ``jax.devices()``).
        chunk_size: evaluate the batch in chunks of this many formations (bounds memory; drives progress).
            Default: the whole batch at once, padded by repeating its last formation to the next size of the
            series 8, 10, 12, 14, 16, 20, 24, … (at most 1.25× B), so that every batch size in one step of the
            series shares one compiled program (a notebook's next grid resolution compiles nothing new).
        progress: optional callable ``progress(done, total)`` called after each chunk.
        corridor: optional walls (:class:`~jaxbeam.geometry.Corridor`): fills ``min_clearance``, the least signed
            distance of any body from any wall over the rollout (m; negative = overlap). footprint: the bodies
            (:class:`~jaxbeam.geometry.Footprint`, default AmigoBot).

    Returns:
        :class:`SweepMetrics` (:class:`jaxbeam.metrics.Metrics`) with (B,) arrays.
    """
    dt = _checks.positive("dt", dt, "the time step in seconds")
    if isinstance(formations, Grid):
        formations = formations.formations
    if not isinstance(formations, Formation) or jnp.ndim(formations.beam_length) != 1:
        raise ValueError("formations must be a batched Formation with leading axis B (use jaxbeam.stack)")
    if not isinstance(track, Track):
        raise ValueError(f"track={_checks.describe(track)} must be a jaxbeam Track (see jaxbeam.make_track)")
    if not isinstance(profile, Profile):
        raise ValueError(f"profile={_checks.describe(profile)} must be a jaxbeam Profile (see jaxbeam.speed_profile)")
    if limits is not None and not isinstance(limits, WheelLimits):
        raise ValueError(f"limits={_checks.describe(limits)} must be a jaxbeam.WheelLimits or None")
    b, n = formations.beam_length.shape[0], formations.n_robots
    profile_batched = jnp.ndim(profile.knots) == 2
    if profile_batched and profile.knots.shape[0] != b:
        raise ValueError(f"profile batch has {profile.knots.shape[0]} entries but formations has {b}")
    n_steps = PathMotion(track, profile).n_steps(dt) if n_steps is None else count("n_steps", n_steps)
    profile = profile.padded()  # its pieces to their bucket: profiles of similar size share the program
    dtype = formations.beam_length.dtype
    beta_f0 = np.zeros((n,), dtype) if beta_f0 is None else _checks.as_float("beta_f0", beta_f0)
    if beta_f0.shape == (n,):
        beta_f0 = np.broadcast_to(np.asarray(beta_f0), (b, n))
    if beta_f0.shape != (b, n):
        raise ValueError(f"beta_f0 has shape {beta_f0.shape}; expected ({n},) or ({b}, {n})")
    check_space(corridor, footprint)
    space = (corridor, None if corridor is None else Footprint() if footprint is None else footprint)
    jerk = bool(limits is not None and limits.max_jerk is not None) if jerk is None else bool(jerk)
    devices = list(jax.devices() if devices is None else devices)
    mesh = Mesh(np.array(devices), ("batch",))
    # the whole batch, padded to a bucket (at most 1.25x, at least 8): nearby batch sizes share one program
    chunk = bucket(b, SHORTEST_BATCH, 4) if chunk_size is None else count("chunk_size", chunk_size)
    chunk = math.ceil(chunk / len(devices)) * len(devices)
    traced = None if limits is None else TracedLimits.of(limits, dtype)
    run = partial(
        _sweep_batch,
        n_steps=device_array(n_steps),
        integrator=resolve(integrator),
        jerk=jerk,
        profile_batched=profile_batched,
    )
    outputs = []
    for start in range(0, b, chunk):
        stop = min(start + chunk, b)
        take = np.arange(start, start + chunk).clip(max=b - 1)  # pad the last chunk by repeating its end
        rows = partial(_rows, take=take)
        part = jax.tree.map(rows, (formations, beta_f0))
        prof = jax.tree.map(rows, profile) if profile_batched else profile
        if len(devices) > 1:
            part = _shard(part, mesh)
            prof = _shard(prof, mesh) if profile_batched else prof
        out = run(part[0], track, prof, part[1], device_array(dt, dtype), traced, space)
        outputs.append(jax.tree.map(lambda x, m=stop - start: np.asarray(x)[:m], out))
        if progress is not None:
            progress(stop, b)
    return jax.tree.map(lambda *xs: device_array(np.concatenate(xs)), *outputs)
