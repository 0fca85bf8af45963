"""Fitness of a rollout, computed from its centroid path alone.

Every function here takes the per-step centroid `f32[num_steps + 1, 3]` of one rollout
(`physics.Rollout.centroid`, metres; z up, ground at z = 0), so fitness needs no physics
and is tested on synthetic paths. Batch with `jax.vmap`. A failed rollout (`failed`
set, or a non-finite centroid) scores `FAILED` (-inf), which every selection operator in
`softjax.coevo.operators` ranks last.

Gait fitness (paper sections 3 and 4): the horizontal distance of the centroid between the
first and the last step (`distance`, the paper's). `steady` scores only sustained motion:
the least-squares horizontal velocity after a settle time, times the time it is measured
over, so that a lean or a finish timed on an upswing earns almost nothing, and `locomotion`
says of a path whether it is a gait or a transient.

Developmental fitness (paper section 5.3): "the displacement vector over each [stiffness]
cycle recorded ... passed through a low-pass filter, which effectively ignores short term
high velocities associated with toppling ... Total distance ... computed by adding the
displacement vectors." The filter is the one real choice, and the obvious ones do not work:

* Any linear, time-invariant filter with unit gain at zero frequency (a first-order
  exponential filter, a moving average) preserves the sum of its input: summed over the
  horizon, a filtered one-off burst still adds up to the burst, minus only what the filter
  delays past the end of the horizon. Since a steady crawl is delayed just as much, a body
  that topples 0.1 m at once scores *higher* than one that crawls 0.1 m steadily. (See
  `filter="exponential"`, kept to show this; `tests/test_fitness.py` checks it.)
* So the default is a nonlinear low-pass, the moving median (Tukey's running median), of
  the per-cycle displacement vectors, componentwise over a centred window of `window`
  cycles, zero-padded at both ends (the body is at rest before the run; after its end
  nothing is known, and a zero is the conservative guess). A burst that lasts fewer than
  half a window, `(window - 1) / 2` cycles, is removed wherever it happens; a steady
  per-cycle displacement passes unchanged, also in the first and last cycles, since every
  window then holds a majority of real, equal samples. The default `window = 5` rejects
  bursts of up to 2 cycles = 400 steps = 6.7 s at the paper's 200-step period, more than
  a topple takes (a body falls over in well under a second, so within one or two cycles),
  yet needs only 3 cycles = 600 steps of horizon to pass steady motion; the paper's 4000
  steps hold 20 cycles.
"""

from __future__ import annotations

import jax.numpy as jnp
from jax import Array

from softjax.coevo.operators import FAILED

__all__ = ["FILTERS", "GAIT_MIN_DISTANCE", "GAIT_SECOND_HALF", "STEADY_SETTLE",
           "cycle_displacements", "cycle_distance", "distance", "exponential_filter",
           "filtered_cycle_displacements", "forward_distance", "locomotion", "running_median",
           "steady"]

FILTERS = ("median", "exponential", "none")


def _check_centroid(centroid):
    centroid = jnp.asarray(centroid, jnp.float32)
    if centroid.ndim != 2 or centroid.shape[1] != 3 or centroid.shape[0] < 2:
        raise ValueError(
            f"centroid must have shape (num_steps + 1, 3) with num_steps >= 1, "
            f"got {centroid.shape}"
        )
    return centroid


def _or_failed(value, centroid, failed):
    bad = ~jnp.all(jnp.isfinite(centroid))
    if failed is not None:
        bad = bad | jnp.asarray(failed, bool)
    return jnp.where(bad, FAILED, value)


def distance(centroid, failed=None) -> Array:
    """Horizontal distance travelled: `|(centroid[-1] - centroid[0])[x, y]|` in metres.

    Args:
        centroid: `f32[num_steps + 1, 3]`.
        failed: optional bool; a failed rollout scores -inf.

    Returns:
        `f32[]`, non-negative unless failed.
    """
    c = _check_centroid(centroid)
    d = c[-1, :2] - c[0, :2]
    return _or_failed(_norm(d), c, failed)


def forward_distance(centroid, failed=None) -> Array:
    """Signed distance travelled along +x (the caterpillar's front), metres."""
    c = _check_centroid(centroid)
    return _or_failed(c[-1, 0] - c[0, 0], c, failed)


STEADY_SETTLE = 60
"""Steps (1 s at the default frame) that `steady` leaves out at the start: the body settling
under its own weight and the first strokes' lean."""


def steady(centroid, failed=None, settle: int = STEADY_SETTLE) -> Array:
    """Steady-locomotion fitness: the speed of the body's sustained horizontal motion times
    the time it is measured over, metres.

    The velocity is the least-squares slope of the horizontal centroid against the step
    over steps `settle .. num_steps`. Every part of an actuation cycle then counts with
    about equal weight, and a cycle cut at either end of the window moves the slope by at
    most its amplitude over the window's length: a lean, a transient that stops, or a final
    step timed on an upswing (which `distance` rewards in full) earn almost nothing, while a
    steady crawl scores its distance over the window.

    Raises:
        ValueError: `settle` leaves fewer than 2 steps to measure.
    """
    c = _check_centroid(centroid)
    n = c.shape[0] - 1
    if not isinstance(settle, int) or isinstance(settle, bool) or not 0 <= settle <= n - 2:
        raise ValueError(f"settle must be an int in [0, num_steps - 2 = {n - 2}] steps, got "
                         f"{settle!r}")
    xy = c[settle:, :2]
    t = jnp.arange(xy.shape[0], dtype=c.dtype)
    t = t - jnp.mean(t)
    slope = jnp.sum(t[:, None] * (xy - jnp.mean(xy, 0)), 0) / jnp.sum(t * t)  # m per step
    return _or_failed(_norm(slope) * (n - settle), c, failed)


# `locomotion`'s rule: a path is a gait when its second half carries at least this share
# of its distance and it moves at least `GAIT_MIN_DISTANCE` (m).
GAIT_SECOND_HALF = 0.4
GAIT_MIN_DISTANCE = 0.002


def locomotion(centroid, dt: float, settle: int = STEADY_SETTLE) -> dict:
    """How a centroid path moves (host): `{"distance", "second_half", "steady_speed",
    "steady_distance", "kind"}`, metres and m/s. `second_half` is the horizontal distance
    covered from the middle step to the end, projected on the whole run's direction;
    `kind` is "gait" when the second half carries at least `GAIT_SECOND_HALF` of the
    distance (and the distance is at least `GAIT_MIN_DISTANCE`), else "transient"."""
    import numpy as np

    c = np.asarray(centroid, np.float64)
    net = c[-1, :2] - c[0, :2]
    dist = float(np.linalg.norm(net))
    half = (c.shape[0] - 1) // 2
    direction = net / dist if dist > 0 else np.zeros(2)
    second = float((c[-1, :2] - c[half, :2]) @ direction)
    fit = float(steady(c.astype(np.float32), settle=settle))
    n = c.shape[0] - 1
    gait = dist >= GAIT_MIN_DISTANCE and second >= GAIT_SECOND_HALF * dist
    return {"distance": dist, "second_half": second, "steady_speed": fit / ((n - settle) * dt),
            "steady_distance": fit, "kind": "gait" if gait else "transient"}


def _norm(v):
    # A where-guarded sqrt: finite gradient at zero displacement.
    sq = jnp.sum(v * v, axis=-1)
    return jnp.where(sq > 0, jnp.sqrt(jnp.where(sq > 0, sq, 1.0)), 0.0)


def cycle_displacements(centroid, period: int = 200) -> Array:
    """Horizontal displacement over each whole cycle: `c[(k+1) P] - c[k P]`, `f32[K, 2]`.

    `K = num_steps // period`; steps after the last whole cycle are not counted.

    Raises:
        ValueError: `period` is not a positive int, or the horizon holds no whole cycle.
    """
    c = _check_centroid(centroid)
    if not isinstance(period, int) or period < 1:
        raise ValueError(f"period must be a positive int (steps), got {period!r}")
    num_cycles = (c.shape[0] - 1) // period
    if num_cycles < 1:
        raise ValueError(
            f"a horizon of {c.shape[0] - 1} steps holds no whole cycle of {period} steps"
        )
    samples = c[: num_cycles * period + 1 : period, :2]
    return samples[1:] - samples[:-1]


def running_median(x, window: int) -> Array:
    """Centred running median along axis 0, zero-padded at both ends.

    Args:
        x: `f[K, ...]`.
        window: odd number of samples.

    Returns:
        `f[K, ...]`.
    """
    if not isinstance(window, int) or window < 1 or window % 2 == 0:
        raise ValueError(f"window must be a positive odd int, got {window!r}")
    half = window // 2
    pad = [(half, half)] + [(0, 0)] * (x.ndim - 1)
    padded = jnp.pad(x, pad)
    index = jnp.arange(x.shape[0])[:, None] + jnp.arange(window)[None, :]
    return jnp.median(padded[index], axis=1)


def exponential_filter(x, alpha) -> Array:
    """First-order low-pass `y_k = y_{k-1} + alpha (x_k - y_{k-1})`, `y_{-1} = 0`, axis 0."""
    k = jnp.arange(x.shape[0])
    # Closed form of the recursion: y_k = sum_j alpha (1 - alpha)^(k - j) x_j, j <= k.
    lag = k[:, None] - k[None, :]
    weight = jnp.where(lag >= 0, alpha * (1.0 - alpha) ** jnp.maximum(lag, 0), 0.0)
    return jnp.tensordot(weight.astype(x.dtype), x, axes=1)


def filtered_cycle_displacements(
    centroid, period: int = 200, filter: str = "median", window: int = 5, alpha: float = 0.2
) -> Array:
    """Per-cycle horizontal displacements after the low-pass filter, `f32[K, 2]`.

    Args:
        centroid: `f32[num_steps + 1, 3]`.
        period: stiffness-cycle period in steps (the paper's 200).
        filter: "median" (default, see the module docstring), "exponential" (first-order,
            constant `alpha`; does not reject bursts, for comparison) or "none".
        window: running-median window in cycles (odd).
        alpha: exponential filter constant in (0, 1].

    Raises:
        ValueError: unknown filter, bad window, or a horizon too short for the median
            filter to pass steady motion (fewer than `(window + 1) / 2` cycles).
    """
    d = cycle_displacements(centroid, period)
    if filter == "median":
        if d.shape[0] < (window + 1) // 2:
            raise ValueError(
                f"a median window of {window} cycles needs at least {(window + 1) // 2} "
                f"cycles of {period} steps, the horizon holds {d.shape[0]}"
            )
        return running_median(d, window)
    if filter == "exponential":
        return exponential_filter(d, alpha)
    if filter == "none":
        return d
    raise ValueError(f"filter must be one of {FILTERS}, got {filter!r}")


def cycle_distance(
    centroid,
    period: int = 200,
    filter: str = "median",
    window: int = 5,
    alpha: float = 0.2,
    failed=None,
) -> Array:
    """Developmental fitness: horizontal length of the sum of filtered per-cycle displacements.

    Args:
        centroid: `f32[num_steps + 1, 3]`, metres.
        period: stiffness-cycle period in steps.
        filter, window, alpha: see `filtered_cycle_displacements`.
        failed: optional bool; a failed rollout scores -inf.

    Returns:
        `f32[]` metres; for steady straight motion over whole cycles it equals `distance`.
    """
    c = _check_centroid(centroid)
    d = filtered_cycle_displacements(c, period, filter, window, alpha)
    return _or_failed(_norm(jnp.sum(d, axis=0)), c, failed)
