"""The gait genome: one square wave per muscle, `(period, phase, duty)`.

A gait is `f32[..., M, 3]`: per muscle its period and phase in simulation steps (60 steps
= 1 s) and its duty, the fraction of the period the muscle pulls. The gait schemes evolve
it, `softjax.gradient` refines it, the app prints and replays it; all of them take its
bounds, its printable form and its muscles from here.
"""

from __future__ import annotations

import jax
import jax.numpy as jnp
import numpy as np

from softjax import physics

FIELDS = ("period", "phase", "duty")

PERIOD_MIN = 20.0
"""Shortest period, steps (1/3 s): faster square waves only shake the body."""
PERIOD_MAX = 200.0
"""Longest period, steps (3.3 s); the phase spans the same range, a delay of up to one
longest period."""
DUTY_MIN = 0.1
DUTY_MAX = 0.9
"""Duty bounds: a muscle always on or always off is no gait."""


def check_bounds(period_min, period_max, duty_min, duty_max) -> None:
    """Raise a ValueError naming the values unless `0 < period_min <= period_max` and
    `0 <= duty_min <= duty_max <= 1` (host; the configs call it on construction)."""
    if not 0 < period_min <= period_max:
        raise ValueError(f"need 0 < period_min <= period_max, got {period_min}, {period_max}")
    if not 0 <= duty_min <= duty_max <= 1:
        raise ValueError(f"need 0 <= duty_min <= duty_max <= 1, got {duty_min}, {duty_max}")


def bounds(num_muscles: int, period_min: float = PERIOD_MIN, period_max: float = PERIOD_MAX,
           duty_min: float = DUTY_MIN, duty_max: float = DUTY_MAX):
    """Per-locus bounds `(lower, upper)`, each `f32[num_muscles, 3]`; the phase in
    `[0, period_max]`.

    Raises:
        ValueError: bounds that are empty or out of their domain (`check_bounds`).
    """
    check_bounds(period_min, period_max, duty_min, duty_max)
    lower = jnp.tile(jnp.array([period_min, 0.0, duty_min], jnp.float32), (num_muscles, 1))
    upper = jnp.tile(jnp.array([period_max, period_max, duty_max], jnp.float32),
                     (num_muscles, 1))
    return lower, upper


def uniform(key, num: int, lower, upper):
    """`f32[num, *lower.shape]` genomes uniform within `(lower, upper)` (any real genome:
    gaits, or materials within their bounds)."""
    u = jax.random.uniform(key, (num,) + jnp.shape(lower))
    return lower + u * (upper - lower)


def peristaltic(mesh, pairs, period: float = 60.0, duty: float = 0.5):
    """A hand-made gait `f32[M, 3]`: a rear-to-front wave, both sides in step (host).

    Every muscle fires with `period` steps and `duty`; its phase grows with the x of its
    midpoint from 0 at the rearmost muscle to 3/4 of a period at the frontmost, the wave a
    caterpillar crawls with. It is the schemes' reference gait before any has evolved.
    """
    vertices = np.asarray(mesh.vertices, np.float64)
    x = vertices[np.asarray(pairs)].mean(axis=1)[:, 0]
    span = x.max() - x.min()
    frac = (x - x.min()) / span if span > 0 else np.zeros_like(x)
    gait = np.stack([np.full_like(x, period), 0.75 * period * frac, np.full_like(x, duty)], 1)
    return jnp.asarray(gait, jnp.float32)


def to_muscles(pairs, gaits) -> physics.Muscles:
    """Muscles from attachment pairs `i32[..., M, 2]` and gaits `f32[..., M, 3]` (one robot
    or a batch). A muscle with both ends on one vertex is inactive: that is how the
    attachment genome switches a muscle off."""
    pairs = jnp.asarray(pairs, jnp.int32)
    gaits = jnp.asarray(gaits)
    if pairs.shape[:-1] != gaits.shape[:-1] or pairs.shape[-1] != 2 or gaits.shape[-1] != 3:
        raise ValueError(f"pairs must be [..., M, 2] and gaits [..., M, 3] with the same "
                         f"leading shape, got {pairs.shape} and {gaits.shape}")
    return physics.Muscles(pairs=pairs, period=gaits[..., 0], phase=gaits[..., 1],
                           duty=gaits[..., 2], active=pairs[..., 0] != pairs[..., 1])


def to_table(gait) -> list[dict]:
    """A gait `[M, 3]` as printable rows `{"period", "phase", "duty"}` (host)."""
    return [dict(zip(FIELDS, map(float, row), strict=True)) for row in np.asarray(gait)]


def from_table(rows) -> np.ndarray:
    """`to_table`'s rows back as `f32[M, 3]`.

    Raises:
        ValueError: a row without one of `FIELDS`.
    """
    try:
        return np.array([[row[f] for f in FIELDS] for row in rows], np.float32)
    except (KeyError, TypeError) as error:
        raise ValueError(f"a gait row must have the fields {FIELDS}, got {rows!r:.200}") \
            from error


# `classify`'s thresholds, in periods: left and right are "in step" below IN_STEP of a
# period apart and "alternating" above ALTERNATING; a wave travels when neighbouring
# segments are more than WAVE apart; periods within SAME_PERIOD (a ratio) share a rhythm.
IN_STEP, ALTERNATING, WAVE, SAME_PERIOD = 1.0 / 8.0, 3.0 / 8.0, 1.0 / 16.0, 1.1


def _circular(d):
    """Phase differences in periods, wrapped to (-1/2, 1/2]."""
    return -((0.5 - np.asarray(d, np.float64)) % 1.0) + 0.5


def classify(mesh, pairs, gait) -> dict:
    """The type of a gait of muscles in left-right pairs along the body (Gait-Material's 8):
    a stated rule on its muscles' phases (host).

    Each muscle's side is the sign of its midpoint's y about the body's mid-plane, its
    segment the rank of its midpoint's x on that side (front: +x). Phases are in periods,
    `phase / period`. Then:

    * `rhythm`: "common" when every period is within `SAME_PERIOD` of the others, else
      "mixed" (no common rhythm: the lags below are then not defined and are None);
    * `left_right`: the mean over segments of the circular lag between the left and the
      right muscle, in [0, 1/2]; "in step" below `IN_STEP`, "alternating" above
      `ALTERNATING`, else "offset";
    * `wave`: the mean circular lag from each segment to the one in front of it, both sides,
      in (-1/2, 1/2]; "to the head" above `WAVE` (the front fires later: a wave travelling
      forwards, as `peristaltic`'s), "to the tail" below `-WAVE`, else "synchronous".

    Returns `{"rhythm", "left_right", "left_right_lag", "wave", "wave_lag", "kind"}`,
    `kind` joining the classes ("in step, to the head"; "mixed rhythm")."""
    x = np.asarray(mesh.vertices, np.float64)
    ends = x[np.asarray(pairs)]  # [M, 2, 3]
    mid = ends.mean(1)
    gait = np.asarray(gait, np.float64)
    side = mid[:, 1] > x[:, 1].mean()
    left, right = np.flatnonzero(side), np.flatnonzero(~side)
    if len(left) != len(right) or len(left) < 2:
        raise ValueError(f"classify: expected muscles in left-right pairs along the body, got "
                         f"{len(left)} left and {len(right)} right")
    left, right = left[np.argsort(mid[left, 0])], right[np.argsort(mid[right, 0])]
    period = gait[:, 0]
    out = {"rhythm": "common" if period.max() <= SAME_PERIOD * period.min() else "mixed",
           "left_right": None, "left_right_lag": None, "wave": None, "wave_lag": None}
    if out["rhythm"] == "mixed":
        out["kind"] = "mixed rhythm"
        return out
    phase = gait[:, 1] / period
    lr = float(np.mean(np.abs(_circular(phase[left] - phase[right]))))
    wave = float(np.mean(np.concatenate([_circular(np.diff(phase[s])) for s in (left, right)])))
    out["left_right_lag"], out["wave_lag"] = lr, wave
    out["left_right"] = ("in step" if lr < IN_STEP else "alternating" if lr > ALTERNATING
                         else "offset")
    out["wave"] = "to the head" if wave > WAVE else "to the tail" if wave < -WAVE else \
        "synchronous"
    out["kind"] = f"{out['left_right']}, {out['wave']}"
    return out


# `motion`'s threshold: a net displacement more than SIDEWAYS degrees off the long axis is
# sideways.
SIDEWAYS = 45.0


def motion(centroid) -> dict:
    """The type of a body's motion from its centroid path `f[T, 3]` (host): a stated rule on
    the net horizontal displacement from the first point to the last.

    * `angle`: from the body's long axis x, degrees in [0, 90] (NaN for no displacement);
    * `direction`: "sideways" past `SIDEWAYS`, else "along the axis";
    * `heading`: along the axis, "head first" when the body moves to +x (its front, as in
      `classify`), else "tail first"; None when sideways or still.

    Returns `{"distance", "angle", "direction", "heading"}`, distance in the path's units."""
    c = np.asarray(centroid, np.float64)
    if c.ndim != 2 or c.shape[1] != 3 or c.shape[0] < 2:
        raise ValueError(f"centroid must have shape (T, 3) with T >= 2, got {c.shape}")
    dx, dy = c[-1, :2] - c[0, :2]
    distance = float(np.hypot(dx, dy))
    if distance == 0.0:
        return {"distance": 0.0, "angle": float("nan"), "direction": None, "heading": None}
    angle = float(np.degrees(np.arctan2(abs(dy), abs(dx))))
    sideways = angle > SIDEWAYS
    return {"distance": distance, "angle": angle,
            "direction": "sideways" if sideways else "along the axis",
            "heading": None if sideways else ("head first" if dx > 0 else "tail first")}


__all__ = ["ALTERNATING", "DUTY_MAX", "DUTY_MIN", "FIELDS", "IN_STEP", "PERIOD_MAX",
           "PERIOD_MIN", "SAME_PERIOD", "SIDEWAYS", "WAVE", "bounds", "check_bounds", "classify",
           "from_table", "motion", "peristaltic", "to_muscles", "to_table", "uniform"]
