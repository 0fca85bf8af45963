"""Gradient-based refinement of gaits and materials through the differentiable XPBD rollout.

The GA of the gait-material scheme treats `physics.simulate` as a black box. The rollout is
also differentiable (every stage of `physics.step` is a pure `jnp` function), so the same
fitness, the horizontal distance travelled by the centroid, can be climbed by gradient
ascent. Three things make that practical:

* **Smooth relaxations.** The hard square wave of a muscle has zero derivative in its
  period, phase and duty almost everywhere; `SimConfig(smooth_wave=True)` swaps in a
  sigmoid-smoothed wave (edges about `wave_temperature` steps wide), which `refine` requires
  whenever it trains gaits. Bounded parameters are optimised as unbounded logits `z`,
  `value = lower + (upper - lower) * sigmoid(z)`, so every iterate stays inside the paper's
  material ranges (`physics.MATERIAL_BOUNDS`) and the GA's gait bounds (`softjax.gait.bounds`)
  without projection. Contact and friction need no relaxation: the ground projection and the
  positional Coulomb friction of `physics` are continuous in the positions (static and
  kinetic friction agree at the switch when `static_friction_scale = 1`), so the objective
  is piecewise smooth; the centroid distance uses a where-guarded norm with a zero
  gradient at zero displacement.
* **Rematerialisation.** Reverse mode through an `N`-step `lax.scan` keeps every step's
  intermediates (each step holds `substeps x colours` solver passes), O(N) memory. The
  rollout here runs `physics.init`/`physics.step` itself in segments of `checkpoint_every`
  steps, each wrapped in `jax.checkpoint`: the backward pass keeps only the state at every
  segment boundary and recomputes one segment at a time, so memory is
  O(N / checkpoint_every + checkpoint_every) states' worth, for about one extra forward pass.
* **Truncated windows** (optional, `window=W`). Contact-rich rollouts are chaotic, and the
  exact gradient grows exponentially with the horizon: on caterpillar("med") with the
  best-guess gait its norm grows about a thousandfold per 100 steps (it overflows float32
  before 1000 steps), on "low" far more slowly. It is correct (it matches central
  differences with 1e-8 steps in float64) but describes the objective only at that scale;
  with steps of 1e-2 the same difference quotient has the other sign. Truncation trades
  that exactness for a gradient that stays O(1) and tracks the trend:

  - `window_mode="last"`: the first `N - W` steps run with the parameters held constant
    (no gradient flows through them); the gradient is that of the full distance with the
    state at step `N - W` treated as fixed, i.e. it credits only the last `W` steps.
  - `window_mode="sum"`: the horizon is cut into consecutive windows of `W` steps (the
    last one shorter if `W` does not divide `N`); each window starts from a stop-gradient
    copy of the state its predecessor reached, and the displacements `d_k` of the windows
    are summed. The value is exactly the distance `|sum_k d_k|` of the full rollout; the
    gradient is `u . sum_k grad d_k` with `u` the direction of travel: a sum of windowed
    objectives, truncated backpropagation through time with truncation length `W`.

  With `window=None` (default) or `W = N` both give the exact gradient.

Everything runs in the population layout of `physics.init` (bodies innermost), so a batch of
elites is refined in one rollout: the bodies do not interact, the objective is the sum of
their distances and each body has its own optimiser state (the optax update is vmapped over
bodies), so refining `B` elites together gives what refining each alone gives.
"""

from __future__ import annotations

import functools

import jax
import jax.numpy as jnp
import optax
from jaxtyping import Array, Float, Int

from softjax import compiler, physics
from softjax import gait as gaitlib
from softjax.mesh.tetmesh import TetMesh

MATERIAL_FIELDS = tuple(physics.MATERIAL_BOUNDS)
OBJECTIVES = ("distance", "forward_distance")
WINDOW_MODES = ("last", "sum")
TRAINABLE = ("gait", "material")
SMOOTH_CONFIG = physics.SimConfig(smooth_wave=True)

_MATERIAL_LOWER = tuple(lo for lo, _ in physics.MATERIAL_BOUNDS.values())
_MATERIAL_UPPER = tuple(hi for _, hi in physics.MATERIAL_BOUNDS.values())


# ------------------------------------------------------------------ reparametrisation
def _logit(u):
    return jnp.log(u) - jnp.log1p(-u)


def _fraction(value, lower, upper, margin):
    if not 0.0 < margin < 0.5:
        raise ValueError(f"margin must be in (0, 0.5), got {margin!r}")
    span = upper - lower
    u = (value - lower) / jnp.where(span > 0, span, 1.0)
    # values at a bound map to a finite logit `margin` inside it (sigmoid never reaches 0, 1)
    return jnp.clip(u, margin, 1.0 - margin)


def material_from_logits(z: Float[Array, "... 4"]) -> physics.Material:
    """Material values `lower + (upper - lower) * sigmoid(z)` in `MATERIAL_BOUNDS` order.

    Args:
        z: unbounded logits `f[..., 4]` (volume_stiffness, stretching_stiffness, friction,
            damping).

    Returns:
        A `physics.Material` with leaves `f[...]`, each inside its range.
    """
    return physics.Material.from_array(_material_values(z))


def _material_values(z):
    """`material_from_logits` as an array `f[..., 4]`, in the dtype of `z`."""
    z = jnp.asarray(z)
    if z.shape[-1:] != (4,):
        raise ValueError(f"material logits must have a last axis of 4, got shape {z.shape}")
    lower = jnp.asarray(_MATERIAL_LOWER, z.dtype)
    upper = jnp.asarray(_MATERIAL_UPPER, z.dtype)
    return lower + (upper - lower) * jax.nn.sigmoid(z)


def material_to_logits(material, margin: float = 1e-3) -> Float[Array, "... 4"]:
    """Inverse of `material_from_logits`.

    Args:
        material: a `physics.Material` (scalar or batched leaves) or its array form
            `f[..., 4]` (`Material.as_array`).
        margin: a value closer than `margin` (a fraction of its range) to a bound is moved
            to that distance first, since a bound itself has an infinite logit. The paper's
            best-guess material sits on the upper stiffness bounds; the default 1e-3 keeps
            its Young's modulus within 1 % while leaving the logit a usable gradient
            (`sigmoid'` = 1e-3; Adam is insensitive to that scale).

    Returns:
        Logits `f[..., 4]` (the material's dtype, float32 for Python floats).
    """
    if isinstance(material, physics.Material):
        values = jnp.stack([jnp.asarray(getattr(material, n)) for n in MATERIAL_FIELDS], -1)
        if not jnp.issubdtype(values.dtype, jnp.floating):
            values = values.astype(jnp.float32)
    else:
        values = jnp.asarray(material)
        if values.shape[-1:] != (4,):
            raise ValueError(f"material must be a physics.Material or f[..., 4], got shape "
                             f"{values.shape}")
    lower = jnp.asarray(_MATERIAL_LOWER, values.dtype)
    upper = jnp.asarray(_MATERIAL_UPPER, values.dtype)
    return _logit(_fraction(values, lower, upper, margin))


def gait_from_logits(z: Float[Array, "... M 3"], lower, upper) -> Float[Array, "... M 3"]:
    """Gait `(period, phase, duty)` per muscle: `lower + (upper - lower) * sigmoid(z)`.

    Args:
        z: logits `f[..., M, 3]`.
        lower, upper: bounds `f[M, 3]` (`softjax.gait.bounds`).
    """
    z = jnp.asarray(z)
    lower, upper = jnp.asarray(lower, z.dtype), jnp.asarray(upper, z.dtype)
    return lower + (upper - lower) * jax.nn.sigmoid(z)


def gait_to_logits(gait: Float[Array, "... M 3"], lower, upper,
                   margin: float = 1e-3) -> Float[Array, "... M 3"]:
    """Inverse of `gait_from_logits`; values within `margin` of a bound are moved inside
    first (as in `material_to_logits`)."""
    gait = jnp.asarray(gait)
    if not jnp.issubdtype(gait.dtype, jnp.floating):
        gait = gait.astype(jnp.float32)
    lower, upper = jnp.asarray(lower, gait.dtype), jnp.asarray(upper, gait.dtype)
    return _logit(_fraction(gait, lower, upper, margin))


# ------------------------------------------------------------------ the rollout
def _segments(model, state, num_steps: int, checkpoint_every: int | None):
    """Advance `num_steps` frames; with `checkpoint_every`, in rematerialised segments."""
    def run(model, state, n):
        body = lambda s, _: (physics.step(model, s), None)
        return jax.lax.scan(body, state, None, length=n)[0]

    if num_steps == 0:
        return state
    if checkpoint_every is None or checkpoint_every >= num_steps:
        if checkpoint_every is None:
            return run(model, state, num_steps)
        return jax.checkpoint(run, static_argnums=2, prevent_cse=False)(model, state, num_steps)
    num_segments, rest = divmod(num_steps, checkpoint_every)
    # Only the segment inputs are saved for the backward pass; each segment's steps are
    # recomputed there, one segment at a time.
    segment = jax.checkpoint(run, static_argnums=2, prevent_cse=False)
    state = jax.lax.scan(lambda s, _: (segment(model, s, checkpoint_every), None), state,
                         None, length=num_segments)[0]
    if rest:
        state = segment(model, state, rest)
    return state


def _safe_norm(v):
    """Euclidean norm over the last axis with a zero (not NaN) gradient at zero."""
    sq = jnp.sum(v * v, axis=-1)
    return jnp.where(sq > 0, jnp.sqrt(jnp.where(sq > 0, sq, 1.0)), 0.0)


def _population_distance(gaits, materials, mesh, pairs, num_steps, config, checkpoint_every,
                         window, window_mode, objective, initial_velocity=None):
    """Per-body objective `f[B]` and failure flags `bool[B]`, differentiable (see module).

    gaits `f[B, M, 3]` or None (no muscles), materials `f[B, 4]`, pairs `i[B, M, 2]`.
    """
    num_bodies = materials.shape[0]

    def build(gaits, materials):
        muscles = None if gaits is None else gaitlib.to_muscles(pairs, gaits)
        return physics.init(mesh, physics.Material.from_array(materials), muscles, None,
                            config, initial_velocity, num_bodies=num_bodies)

    model, state = build(gaits, materials)
    start = physics.centroid(model, state.positions)  # [B, 3]
    if window is None or window >= num_steps:
        state = _segments(model, state, num_steps, checkpoint_every)
        displacement = physics.centroid(model, state.positions) - start
    elif window_mode == "last":
        frozen, _ = build(*jax.lax.stop_gradient((gaits, materials)))
        state = _segments(frozen, state, num_steps - window, None)
        # a copy of the state's values starts the live window; its history is constant
        state = jax.lax.stop_gradient(state)
        state = _segments(model, state, window, checkpoint_every)
        displacement = physics.centroid(model, state.positions) - start
    else:  # "sum"
        def one_window(carry, _, n=window):
            state, total = carry
            state = jax.lax.stop_gradient(state)
            before = physics.centroid(model, state.positions)
            state = _segments(model, state, n, checkpoint_every)
            return (state, total + physics.centroid(model, state.positions) - before), None

        num_windows, rest = divmod(num_steps, window)
        total = jnp.zeros_like(start)
        (state, total), _ = jax.lax.scan(one_window, (state, total), None, length=num_windows)
        if rest:
            (state, total), _ = one_window((state, total), None, n=rest)
        displacement = total
    if objective == "distance":
        value = _safe_norm(displacement[:, :2])
    else:
        value = displacement[:, 0]
    return value, state.failed


def _check_int(name, value, minimum, allow_none=False):
    if allow_none and value is None:
        return
    if isinstance(value, bool) or not isinstance(value, int) or value < minimum:
        extra = " or None" if allow_none else ""
        raise ValueError(f"{name} must be an int >= {minimum}{extra}, got {value!r}")


def _check_options(num_steps, checkpoint_every, window, window_mode, objective):
    _check_int("num_steps", num_steps, 1)
    _check_int("checkpoint_every", checkpoint_every, 1, allow_none=True)
    _check_int("window", window, 1, allow_none=True)
    if window is not None and window > num_steps:
        raise ValueError(f"window must be at most num_steps={num_steps}, got {window}")
    if window_mode not in WINDOW_MODES:
        raise ValueError(f"window_mode must be one of {WINDOW_MODES}, got {window_mode!r}")
    if objective not in OBJECTIVES:
        raise ValueError(f"objective must be one of {OBJECTIVES}, got {objective!r}")


def _material_array(material, dtype=None):
    if isinstance(material, physics.Material):
        material = jnp.stack([jnp.asarray(getattr(material, n), dtype) for n in MATERIAL_FIELDS],
                             -1)
    material = jnp.asarray(material, dtype)
    if material.shape[-1:] != (4,):
        raise ValueError(f"material must be a physics.Material or f[..., 4], got shape "
                         f"{material.shape}")
    return material


def _check_gait(gait, pairs, batched):
    want = 3 if batched else 2
    if gait.ndim != want or gait.shape[-1] != 3:
        raise ValueError(f"gait must have shape {'(B, M, 3)' if batched else '(M, 3)'} "
                         f"(period, phase, duty), got {gait.shape}")
    if pairs.shape[-1:] != (2,) or pairs.shape[-2] != gait.shape[-2]:
        raise ValueError(f"muscles_pairs must have shape (M, 2) with M = {gait.shape[-2]} "
                         f"muscles of the gait, got {pairs.shape}")


def distance(
    gait: Float[Array, "M 3"] | None,
    material,
    mesh: TetMesh,
    muscles_pairs: Int[Array, "M 2"] | None,
    num_steps: int,
    config: physics.SimConfig = SMOOTH_CONFIG,
    *,
    checkpoint_every: int | None = None,
    window: int | None = None,
    window_mode: str = "last",
    objective: str = "distance",
    initial_velocity=None,
) -> tuple[Float[Array, ""], Array]:
    """The differentiable objective of `refine` for one robot, in raw (not logit) values.

    The value is the fitness of `coevo.fitness`: the horizontal distance of the centroid
    between step 0 and step `num_steps` (or its +x component), metres; only its gradient
    depends on `checkpoint_every` (not at all, to rounding) and `window` (see the module).

    Args:
        gait: `f[M, 3]` (period, phase, duty) per muscle, steps; None for no muscles.
        material: `physics.Material` with scalar leaves, or `f[4]`.
        mesh: one TetMesh on the ground; its vertex dtype sets the precision.
        muscles_pairs: `i[M, 2]` attachment vertices (equal ends: inactive); None with gait.
        num_steps: horizon, frames (static).
        config: simulator settings; gait gradients need `smooth_wave=True`.
        checkpoint_every: rematerialise segments of this many steps (None: plain scan).
        window, window_mode: truncated gradients (see the module docstring).
        objective: "distance" (horizontal norm) or "forward_distance" (along +x).
        initial_velocity: optional `f[3]` or `f[V, 3]`, m/s.

    Returns:
        `(value f[], failed bool[])`.
    """
    _check_options(num_steps, checkpoint_every, window, window_mode, objective)
    dtype = mesh.vertices.dtype
    mat = _material_array(material, dtype)
    if mat.ndim != 1:
        raise ValueError(f"distance takes one robot: material must be f[4], got {mat.shape}")
    if (gait is None) != (muscles_pairs is None):
        raise ValueError("gait and muscles_pairs must be given together (or both None)")
    gaits = pairs = None
    if gait is not None:
        gait, pairs = jnp.asarray(gait, dtype), jnp.asarray(muscles_pairs)
        _check_gait(gait, pairs, batched=False)
        gaits, pairs = gait[None], pairs[None]
    if initial_velocity is not None:
        initial_velocity = jnp.asarray(initial_velocity, dtype)
        if initial_velocity.ndim == 2:
            initial_velocity = initial_velocity[None]
        else:
            initial_velocity = initial_velocity[None, :]  # one body: (1, 3)
    value, failed = _population_distance(gaits, mat[None], mesh, pairs, num_steps, config,
                                         checkpoint_every, window, window_mode, objective,
                                         initial_velocity)
    return value[0], failed[0]


# ------------------------------------------------------------------ the optimiser
def _where_body(ok, new, old):
    """Per body: `new` where `ok[b]`, else `old` (leaves with a leading body axis)."""
    def pick(n, o):
        if jnp.ndim(n) == 0:
            return n
        return jnp.where(ok.reshape(ok.shape + (1,) * (jnp.ndim(n) - 1)), n, o)

    return jax.tree.map(pick, new, old)


def _finite_per_body(tree, num_bodies):
    leaves = [jnp.all(jnp.isfinite(x.reshape(num_bodies, -1)), axis=1)
              for x in jax.tree.leaves(tree)]
    return functools.reduce(jnp.logical_and, leaves)


@functools.partial(compiler.jit, static_argnames=(
    "num_steps", "steps", "optimizer", "checkpoint_every", "window", "window_mode", "objective",
    "train", "margin"))
def _refine_batch(gaits, materials, mesh, pairs, lower, upper, learning_rate, config, masks, *,
                  num_steps, steps, optimizer, checkpoint_every, window, window_mode,
                  objective, train, margin):
    num_bodies = materials.shape[0]
    z0 = {"gait": gait_to_logits(gaits, lower, upper, margin),
          "material": material_to_logits(materials, margin)}
    fixed = {k: v for k, v in z0.items() if k not in train}
    opt = optax.adam(learning_rate) if optimizer is None else optimizer

    def values(z):
        z = {**fixed, **z}
        g = gait_from_logits(z["gait"], lower, upper)
        m = _material_values(z["material"])
        return _population_distance(g, m, mesh, pairs, num_steps, config, checkpoint_every,
                                    window, window_mode, objective)

    def total(z):
        value, failed = values(z)
        # bodies are independent, so the gradient of the sum is each body's own gradient
        return jnp.sum(jnp.where(failed, 0.0, value)), (value, failed)

    grad_fn = jax.value_and_grad(total, has_aux=True)
    z = {k: v for k, v in z0.items() if k in train}
    opt_state = jax.vmap(opt.init)(z)
    minus_inf = jnp.full((num_bodies,), -jnp.inf, materials.dtype)

    def iteration(carry, _):
        z, opt_state, best_z, best_value = carry
        (_, (value, failed)), grad = grad_fn(z)
        ok = ~failed & jnp.isfinite(value) & _finite_per_body(grad, num_bodies)
        # the raw norm, so that an overflowing gradient (a skipped step) shows in the history
        gnorm = jnp.sqrt(sum(jnp.sum(g.reshape(num_bodies, -1) ** 2, 1)
                             for g in jax.tree.leaves(grad)))
        value = jnp.where(ok, value, -jnp.inf)
        better = value > best_value
        best_z = _where_body(better, z, best_z)
        best_value = jnp.where(better, value, best_value)
        grad = _where_body(ok, grad, jax.tree.map(jnp.zeros_like, grad))
        # a body that does not train a kind gets a zero gradient and keeps its values exactly
        grad = {k: _where_body(masks[k], g, jnp.zeros_like(g)) for k, g in grad.items()}
        ascent = jax.tree.map(jnp.negative, grad)  # optax minimises
        updates, new_state = jax.vmap(opt.update)(ascent, opt_state, z)
        new_z = _where_body(ok, optax.apply_updates(z, updates), z)
        new_z = {k: _where_body(masks[k], v, z[k]) for k, v in new_z.items()}
        opt_state = _where_body(ok, new_state, opt_state)
        return (new_z, opt_state, best_z, best_value), (value, gnorm, z)

    (z, _, best_z, best_value), (trace, gnorm, path) = jax.lax.scan(
        iteration, (z, opt_state, z, minus_inf), None, length=steps)
    last_value, last_failed = values(z)
    last_value = jnp.where(last_failed | ~jnp.isfinite(last_value), -jnp.inf, last_value)
    better = last_value > best_value
    best_z = _where_body(better, z, best_z)
    best_step = jnp.where(better, steps, jnp.argmax(trace, axis=0) if steps else 0)
    best_value = jnp.where(better, last_value, best_value)

    # iterates 0..steps of every parameter, the fixed ones repeated
    path = {k: jnp.concatenate([v, z[k][None]], 0) for k, v in path.items()}
    path = {**{k: jnp.broadcast_to(v, (steps + 1,) + v.shape) for k, v in fixed.items()},
            **path}
    best = {**fixed, **best_z}
    history = {
        "distance": jnp.moveaxis(jnp.concatenate([trace, last_value[None]], 0), 0, 1),
        "grad_norm": jnp.moveaxis(gnorm, 0, 1),
        "best": best_value,
        "best_step": best_step.astype(jnp.int32),
        "gait": jnp.moveaxis(gait_from_logits(path["gait"], lower, upper), 0, 1),
        "material": jnp.moveaxis(_material_values(path["material"]), 0, 1),
    }
    out_gaits = gait_from_logits(best["gait"], lower, upper)
    out_materials = _material_values(best["material"])
    return out_gaits, out_materials, history


def refine_elites(
    gaits: Float[Array, "B M 3"],
    materials: Float[Array, "B 4"],
    mesh: TetMesh,
    muscles_pairs: Int[Array, "M 2"] | Int[Array, "B M 2"],
    num_steps: int,
    steps: int = 10,
    learning_rate: float = 0.05,
    optimizer: optax.GradientTransformation | None = None,
    checkpoint_every: int | None = 100,
    window: int | None = None,
    window_mode: str = "last",
    *,
    config: physics.SimConfig = SMOOTH_CONFIG,
    train: tuple[str, ...] = TRAINABLE,
    train_mask: dict | None = None,
    bounds=None,
    objective: str = "distance",
    margin: float = 1e-3,
):
    """Refine a batch of GA elites by `steps` gradient-ascent steps each (pure, jitted).

    The `B` robots share `mesh` and are rolled out together (population layout); each has
    its own optimiser state, and each returns the best iterate it visited (by the objective,
    the starting point included), so a refined elite is never worse than the one given
    under the smoothed objective. A rollout that fails (or a non-finite gradient) leaves
    its body's parameters and optimiser state unchanged for that step.

    Args:
        gaits: `f[B, M, 3]` (period, phase, duty) in the GA's layout, inside `bounds`.
        materials: `f[B, 4]` in `physics.MATERIAL_BOUNDS` order (`Material.as_array`).
        mesh: the shared TetMesh, on the ground.
        muscles_pairs: `i[M, 2]` shared or `i[B, M, 2]` per elite.
        num_steps: rollout horizon, frames (static).
        steps: gradient steps (static); 0 returns the inputs (clipped into the margin).
        learning_rate: Adam's step size in logit space (traced: no recompilation).
        optimizer: any optax transformation (static; its update is vmapped over elites);
            default `optax.adam(learning_rate)`.
        checkpoint_every: rollout segment length for `jax.checkpoint` (None: none).
        window, window_mode: truncated gradients (module docstring); None = exact.
        config: simulator settings; must have `smooth_wave=True` when gaits are trained.
        train: which of ("gait", "material") to optimise; the other is held fixed (the
            gait-material scheme refines gaits with the reference material and vice versa).
        train_mask: optional per-elite choice within `train`: `{kind: bool[B]}`, elite `b`
            trains `kind` only where `train_mask[kind][b]` (kinds not named: every elite).
            An elite that does not train a kind keeps it exactly, so a batch of gait elites
            (with a fixed material) and material elites (with a fixed gait) is refined in
            one rollout and one compilation, as if each had been refined alone.
        bounds: `(lower, upper)` gait bounds `f[M, 3]`; default `softjax.gait.bounds(M)`.
        objective: "distance" (the gait-material fitness) or "forward_distance".
        margin: see `material_to_logits`.

    Returns:
        `(gaits f[B, M, 3], materials f[B, 4], history)`, `history` a dict of
        `distance f[B, steps + 1]` (objective at each iterate, -inf where failed),
        `grad_norm f[B, steps]` (in logit space; inf or NaN where the step was skipped),
        `best f[B]`, `best_step i32[B]`, and the
        iterates `gait f[B, steps + 1, M, 3]`, `material f[B, steps + 1, 4]`.
    """
    _check_options(num_steps, checkpoint_every, window, window_mode, objective)
    _check_int("steps", steps, 0)
    train = tuple(train)
    if not train or any(t not in TRAINABLE for t in train) or len(set(train)) != len(train):
        raise ValueError(f"train must be a non-empty subset of {TRAINABLE}, got {train!r}")
    if "gait" in train and not config.smooth_wave:
        raise ValueError("config.smooth_wave is False: the hard square wave has no gradient "
                         "in period, phase or duty; use SimConfig(smooth_wave=True)")
    dtype = mesh.vertices.dtype
    gaits, materials = jnp.asarray(gaits, dtype), _material_array(materials, dtype)
    pairs = jnp.asarray(muscles_pairs)
    _check_gait(gaits, pairs, batched=True)
    if materials.ndim != 2 or materials.shape[0] != gaits.shape[0]:
        raise ValueError(f"materials must have shape ({gaits.shape[0]}, 4), got "
                         f"{materials.shape}")
    if pairs.ndim == 2:
        pairs = jnp.broadcast_to(pairs, (gaits.shape[0],) + pairs.shape)
    elif pairs.shape[0] != gaits.shape[0]:
        raise ValueError(f"muscles_pairs has {pairs.shape[0]} rows of muscles, expected "
                         f"{gaits.shape[0]} elites")
    lower, upper = gaitlib.bounds(gaits.shape[1]) if bounds is None else bounds
    lower, upper = jnp.asarray(lower, dtype), jnp.asarray(upper, dtype)
    if lower.shape != gaits.shape[1:] or upper.shape != gaits.shape[1:]:
        raise ValueError(f"bounds must be two arrays of shape {gaits.shape[1:]}, got "
                         f"{lower.shape}, {upper.shape}")
    num_elites = gaits.shape[0]
    masks = {k: jnp.ones((num_elites,), bool) for k in train}
    for k, m in (train_mask or {}).items():
        if k not in train:
            raise ValueError(f"train_mask names {k!r}, which is not trained; train={train!r}")
        m = jnp.asarray(m)
        if m.dtype != bool or m.shape != (num_elites,):
            raise ValueError(f"train_mask[{k!r}] must be bool of shape ({num_elites},), one "
                             f"per elite, got {m.dtype} {m.shape}")
        masks[k] = m
    return _refine_batch(gaits, materials, mesh, pairs, lower, upper,
                         jnp.asarray(learning_rate, dtype), config, masks, num_steps=num_steps,
                         steps=steps, optimizer=optimizer, checkpoint_every=checkpoint_every,
                         window=window, window_mode=window_mode, objective=objective,
                         train=train, margin=margin)


def refine(
    gait: Float[Array, "M 3"],
    material,
    mesh: TetMesh,
    muscles_pairs: Int[Array, "M 2"],
    num_steps: int,
    steps: int = 20,
    learning_rate: float = 0.05,
    optimizer: optax.GradientTransformation | None = None,
    checkpoint_every: int | None = 100,
    window: int | None = None,
    window_mode: str = "last",
    **options,
):
    """Maximise the distance one robot travels by gradient ascent on its gait and material.

    `refine_elites` for a single robot (see it for every argument and for `options`:
    `config`, `train`, `bounds`, `objective`, `margin`).

    Args:
        gait: `f[M, 3]` (period, phase, duty), steps.
        material: `physics.Material` (scalar leaves) or `f[4]`.

    Returns:
        `(gait f[M, 3], material, history)`: the best iterate, the material of the same
        type as given (`Material` or array), and the history of `refine_elites` for the one
        robot (leading axis dropped).
    """
    as_material = isinstance(material, physics.Material)
    mat = _material_array(material, mesh.vertices.dtype)
    gait = jnp.asarray(gait)
    if gait.ndim != 2 or mat.ndim != 1:
        raise ValueError(f"refine takes one robot: gait (M, 3) and material (4,), got "
                         f"{gait.shape} and {mat.shape} (use refine_elites for a batch)")
    gaits, mats, history = refine_elites(gait[None], mat[None], mesh, muscles_pairs, num_steps,
                                         steps, learning_rate, optimizer, checkpoint_every,
                                         window, window_mode, **options)
    history = jax.tree.map(lambda a: a[0], history)
    out = physics.Material.from_array(mats[0]) if as_material else mats[0]
    return gaits[0], out, history


__all__ = [
    "MATERIAL_FIELDS",
    "SMOOTH_CONFIG",
    "distance",
    "gait_from_logits",
    "gait_to_logits",
    "material_from_logits",
    "material_to_logits",
    "refine",
    "refine_elites",
]
