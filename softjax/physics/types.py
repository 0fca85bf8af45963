"""The physics pytrees: what a user passes in (`Material`, `Muscles`, `StiffnessCycle`,
`SimConfig`), what the solver carries (`Model`, `SimState`) and what it returns (`Rollout`).

Inside the solver the population is the innermost array axis (positions `[V, 3, P]`):
every gather and scatter then moves `3 P` contiguous floats, which vectorises on a CPU.
"""

from __future__ import annotations

import dataclasses
from typing import NamedTuple

import jax
import jax.numpy as jnp
import numpy as np
from jaxtyping import Array, Bool, Float, Int

from softjax.mesh.tetmesh import TetMesh

__all__ = ["CONTRACTION_MAX", "MATERIAL_BOUNDS", "MUSCLE_MODELS", "Material", "Model", "Muscles",
           "Rollout", "SOLVERS", "STATIC_CONFIG", "SimConfig", "SimState", "StiffnessCycle",
           "is_concrete_float"]

MATERIAL_BOUNDS: dict[str, tuple[float, float]] = {
    "volume_stiffness": (0.1, 1.0),
    "stretching_stiffness": (0.3, 1.0),
    "friction": (0.5, 1.0),
    "damping": (0.0, 1.0),
}

SOLVERS = ("auto", "gauss_seidel", "hybrid")
MUSCLE_MODELS = ("contract", "force")
CONTRACTION_MAX = 0.5  # the most a muscle may shorten its tissue (a fraction of its length)


def is_concrete_float(x) -> bool:
    """Whether `x` is a concrete float value that can be range-checked on the host."""
    if isinstance(x, jax.core.Tracer) or isinstance(x, bool):
        return False
    if isinstance(x, float | np.floating):
        return True
    if isinstance(x, np.ndarray | jax.Array):
        return np.issubdtype(x.dtype, np.floating)
    return False


@jax.tree_util.register_dataclass
@dataclasses.dataclass(frozen=True)
class Material:
    """The paper's four unit-less material parameters (scalars, or arrays for a batch).

    Concrete (host) values outside `MATERIAL_BOUNDS` raise `ValueError`; traced values are
    not checked (the GA keeps them in range). How each maps to physics: `docs/physics.md`.
    """

    volume_stiffness: Float[Array, "..."] | float = 1.0
    stretching_stiffness: Float[Array, "..."] | float = 1.0
    friction: Float[Array, "..."] | float = 0.8
    damping: Float[Array, "..."] | float = 0.1

    def __post_init__(self):
        for name, (lo, hi) in MATERIAL_BOUNDS.items():
            value = getattr(self, name)
            if not is_concrete_float(value):
                continue
            arr = np.asarray(value)
            bad = ~((arr >= lo) & (arr <= hi))
            if np.any(bad):
                raise ValueError(
                    f"Material.{name}={arr[bad].ravel()[0]!r} is outside its range [{lo}, {hi}]"
                )

    @classmethod
    def best_guess(cls) -> Material:
        """A sensible hand-picked material: stiff, grippy, lightly damped."""
        return cls(volume_stiffness=1.0, stretching_stiffness=1.0, friction=0.8, damping=0.1)

    def as_array(self) -> Float[Array, "... 4"]:
        """The four values stacked on a last axis, in `MATERIAL_BOUNDS` order."""
        return jnp.stack([jnp.asarray(getattr(self, n), jnp.float32) for n in MATERIAL_BOUNDS], -1)

    @classmethod
    def from_array(cls, values) -> Material:
        """Inverse of `as_array` (no range check when traced)."""
        return cls(*(values[..., i] for i in range(len(MATERIAL_BOUNDS))))


@jax.tree_util.register_dataclass
@dataclasses.dataclass(frozen=True)
class Muscles:
    """Linear actuators between vertex pairs, each driven by a square wave.

    Times are counted in simulator steps (`dt` each). A muscle is on at step `t` when
    `t >= phase` and `(t - phase) mod period < duty * period`; with `SimConfig.smooth_wave`
    (the gait schemes') it rises and falls over a few steps around those edges.

    Attributes:
        pairs: attachment vertices `i32[num_muscles, 2]`.
        period: steps between rising edges, `f32[num_muscles]` (> 0).
        phase: delay before the first rising edge, steps, `f32[num_muscles]`.
        duty: fraction of the period that the muscle is on, `f32[num_muscles]` in [0, 1].
        active: which muscles exist (padding), `bool[num_muscles]`.
    """

    pairs: Int[Array, "num_muscles 2"]
    period: Float[Array, " num_muscles"]
    phase: Float[Array, " num_muscles"]
    duty: Float[Array, " num_muscles"]
    active: Bool[Array, " num_muscles"]

    @classmethod
    def create(cls, pairs, period, phase, duty, active=None, num_vertices=None) -> Muscles:
        """Validated host-side constructor; scalars broadcast over the muscles.

        Raises:
            ValueError: wrong shapes, a period that is not positive, a duty outside [0, 1],
                a muscle whose two ends coincide, or (with `num_vertices`) an index out of range.
        """
        pairs = np.asarray(pairs)
        if pairs.ndim != 2 or pairs.shape[1] != 2 or not np.issubdtype(pairs.dtype, np.integer):
            raise ValueError(f"pairs must be integers of shape (num_muscles, 2), got "
                             f"{pairs.shape} {pairs.dtype}")
        m = len(pairs)
        vals = {}
        for name, v in (("period", period), ("phase", phase), ("duty", duty)):
            v = np.broadcast_to(np.asarray(v, dtype=np.float32), (m,))
            if not np.all(np.isfinite(v)):
                raise ValueError(f"Muscles.{name} must be finite, got {v}")
            vals[name] = v
        if np.any(vals["period"] <= 0):
            raise ValueError(f"Muscles.period must be > 0 steps, got {vals['period']}")
        if np.any((vals["duty"] < 0) | (vals["duty"] > 1)):
            raise ValueError(f"Muscles.duty must be in [0, 1], got {vals['duty']}")
        if np.any(pairs[:, 0] == pairs[:, 1]):
            i = int(np.argmax(pairs[:, 0] == pairs[:, 1]))
            raise ValueError(f"muscle {i} attaches both ends to vertex {pairs[i, 0]}")
        if np.any(pairs < 0) or (num_vertices is not None and np.any(pairs >= num_vertices)):
            raise ValueError(f"muscle pairs index vertices {pairs.min()}..{pairs.max()}, "
                             f"expected 0..{'?' if num_vertices is None else num_vertices - 1}")
        active = np.ones(m, bool) if active is None else np.asarray(active, bool)
        return cls(jnp.asarray(pairs, jnp.int32), jnp.asarray(vals["period"]),
                   jnp.asarray(vals["phase"]), jnp.asarray(vals["duty"]), jnp.asarray(active))


@jax.tree_util.register_dataclass
@dataclasses.dataclass(frozen=True)
class StiffnessCycle:
    """Stiffness cycling (developmental scheme): full stiffness for the first half of each
    period, `low` times it for the second half (paper: 200 steps, 80 %)."""

    period: float = 200.0
    low: float = 0.8


@dataclasses.dataclass(frozen=True)
class SimConfig:
    """Simulator settings. `substeps`, `viscosity`, `ground`, `smooth_wave`, `solver` and
    `fail_on_inversion` shape the computation and are static (part of the pytree
    structure); the others are traced leaves, so a sweep over them does not recompile.

    Why the defaults are what they are is measured in `bench/fidelity.py` (BENCHMARKS.md,
    "Fidelity") and explained in `docs/physics.md`.

    Attributes:
        dt: frame length, s (PhysX's 1/60).
        substeps: small steps per frame (static); the cheapest count at which the measured
            sag and motion agree with 4x as many (`docs/physics.md`).
        gravity: m/s², along -z.
        density: kg/m³.
        muscle_model: how a firing muscle acts (static). "contract": it shortens the
            tissue around the segment between its two attachment vertices (an isochoric
            active strain of the tets' rest shape, solved inside the tets' own constraints,
            so it is bounded by the material's energy and cannot outrun the step;
            `actuation.active_rest`, docs/physics.md "Muscles"). "force": the paper's
            PhysX muscles, equal and opposite forces of `muscle_force` on the two ends.
        contraction: with "contract", the fraction by which a fully firing muscle shortens
            the tissue on its axis, in [0, 0.5].
        contraction_radius: with "contract", the radius (m) of the capsule of tissue around
            the muscle's segment that it contracts: in full within half of it, tapering
            smoothly to nothing at it.
        muscle_force: with "force", the force of one firing muscle, N.
        young_max: Young's modulus at stiffness 1, Pa.
        young_soft: modulus scale of the soft end of the stiffness mapping, Pa.
        poisson: Poisson's ratio of the material (at equal stretching and volume stiffness).
        damping_rate: at damping 1, the rate (1/s) at which each body's deformation
            velocity (its velocity less the rigid motion carrying its momentum) decays.
        viscosity: the material's kinematic viscosity nu, m²/s (static): each substep a
            tet of size l loses its strain rate at nu / l² per second
            (`damping.strain_rate_decay`); 0 leaves it out.
        static_friction_scale: static / kinetic friction ratio.
        omega: Jacobi relaxation factor (the averaged corrections are scaled by
            `omega / n`, `n` the most tets at any of a tet's vertices).
        ground: whether the z = 0 ground plane exists (static).
        smooth_wave: the muscles' square waves and the stiffness cycle's switches with
            smoothed edges (`actuation.smooth_square_wave`) instead of jumps: the gait
            schemes' setting (docs/physics.md, "Wave edges") and what
            gradients in period, phase and duty need (static).
        wave_temperature: width of the smoothed edges, steps (10 to 90 % in about 4x it).
        solver: "gauss_seidel" (graph-coloured, needs a complete `mesh.tet_colours`),
            "hybrid" (Gauss-Seidel over the colour table, then averaged Jacobi over the
            valid tets missing from it, for colourings made in `jit`, which can overflow) or
            "auto": Gauss-Seidel over the mesh's own colouring, or, for a mesh without one
            (a grown body), colour it in `init` and run "hybrid" (static). There is no
            all-Jacobi solver: its averaging moves the rest state (docs/physics.md).
        fail_on_inversion: a body with a real tet turned inside out (negative volume) at the
            end of a frame has failed: it is frozen and flagged like a non-finite one
            (static).
        muscle_radius: with "force" only: 0 (a muscle pulls on its two vertices), or the radius
            (m) of the patch of tissue each muscle end pulls on: the vertices whose rest
            positions lie within it of the end's vertex share the pull in proportion to
            their mass times a smooth kernel `(1 - (d / r)^2)^2`, so the patch accelerates
            as one region of the body, the same on any mesh fine enough to resolve it
            (docs/physics.md, "Force muscles") (static).
    """

    dt: float = 1.0 / 60.0
    substeps: int = 24
    gravity: float = 9.81
    density: float = 1000.0
    muscle_model: str = "contract"
    contraction: float = 0.3
    contraction_radius: float = 0.05
    muscle_force: float = 1.0
    young_max: float = 2.8e5
    young_soft: float = 2.0e4
    poisson: float = 0.4
    damping_rate: float = 30.0
    viscosity: float = 0.0
    static_friction_scale: float = 1.0
    omega: float = 1.0
    ground: bool = True
    smooth_wave: bool = False
    wave_temperature: float = 2.0
    solver: str = "auto"
    fail_on_inversion: bool = False
    muscle_radius: float = 0.0

    def __post_init__(self):
        if isinstance(self.substeps, bool) or not isinstance(self.substeps, int | np.integer) \
                or self.substeps < 1:
            raise ValueError(f"SimConfig.substeps must be a positive int, got {self.substeps!r}")
        for name in ("dt", "density", "young_max", "young_soft", "wave_temperature"):
            v = getattr(self, name)
            if is_concrete_float(v) and not float(v) > 0:
                raise ValueError(f"SimConfig.{name} must be > 0, got {v!r}")
        if isinstance(self.viscosity, bool) or not isinstance(self.viscosity,
                                                               int | float | np.floating):
            raise ValueError("SimConfig.viscosity is static: it must be a Python float, got "
                             f"{self.viscosity!r}")
        if self.muscle_model not in MUSCLE_MODELS:
            raise ValueError(f"SimConfig.muscle_model must be one of {MUSCLE_MODELS}, got "
                             f"{self.muscle_model!r}")
        if is_concrete_float(self.contraction) and not (
                0.0 <= float(self.contraction) <= CONTRACTION_MAX):
            raise ValueError(f"SimConfig.contraction must be in [0, {CONTRACTION_MAX}] (a "
                             f"fraction of the tissue's length), got {self.contraction!r}")
        if is_concrete_float(self.contraction_radius) and not float(self.contraction_radius) > 0:
            raise ValueError(f"SimConfig.contraction_radius must be > 0 (m), got "
                             f"{self.contraction_radius!r}")
        for name in ("damping_rate", "muscle_force", "viscosity"):
            v = getattr(self, name)
            if is_concrete_float(v) and not float(v) >= 0:
                raise ValueError(f"SimConfig.{name} must be >= 0, got {v!r}")
        if self.solver == "jacobi":
            raise ValueError("SimConfig.solver='jacobi' was removed: averaged Jacobi rests a "
                             "body as if its material were several times softer, at any "
                             "substep count (docs/physics.md); 'auto' colours a mesh that "
                             f"has no colouring. Expected one of {SOLVERS}")
        if self.solver not in SOLVERS:
            raise ValueError(f"SimConfig.solver must be one of {SOLVERS}, got {self.solver!r}")
        if is_concrete_float(self.poisson) and not 0.0 <= float(self.poisson) < 0.5:
            raise ValueError(f"SimConfig.poisson must be in [0, 0.5), got {self.poisson!r}")
        if is_concrete_float(self.omega) and not 0.0 < float(self.omega) <= 2.0:
            raise ValueError(f"SimConfig.omega must be in (0, 2], got {self.omega!r}")
        if isinstance(self.muscle_radius, bool) or not isinstance(
                self.muscle_radius, int | float | np.floating) or not self.muscle_radius >= 0:
            raise ValueError("SimConfig.muscle_radius is static: it must be a Python float >= 0 "
                             f"(m), got {self.muscle_radius!r}")
        if self.muscle_model == "contract" and self.muscle_radius > 0:
            raise ValueError(f"SimConfig.muscle_radius={self.muscle_radius!r} is the force "
                             "model's patch; muscle_model='contract' takes contraction_radius "
                             "instead (set muscle_radius=0, or muscle_model='force')")


STATIC_CONFIG = ("substeps", "viscosity", "ground", "smooth_wave", "solver", "fail_on_inversion",
                 "muscle_radius", "muscle_model")
jax.tree_util.register_dataclass(
    SimConfig,
    data_fields=[f.name for f in dataclasses.fields(SimConfig) if f.name not in STATIC_CONFIG],
    meta_fields=list(STATIC_CONFIG),
)


@jax.tree_util.register_dataclass
@dataclasses.dataclass(frozen=True)
class Model:
    """What does not change during a rollout (brax/MJX's model): topology, rest state, masses,
    the static tables of the passes, and the per-body parameters of a population of `P`
    bodies sharing one mesh (leaves `[..., P]`)."""

    mesh: TetMesh
    inv_mass: Float[Array, " V"]
    mass: Float[Array, " V"]
    rest_volume: Float[Array, " T"]
    rest_edges: Float[Array, "T 3 3"]  # each tet's rest edges from its vertex 0, [T, k, i]
    rest_metric: Float[Array, "T 3 3"]  # D_m^-1 D_m^-T of each tet's rest edge matrix
    rest_det_inverse: Float[Array, " T"]  # 1 / det D_m (0 for padded rows)
    tie_count: Float[Array, " V"]
    jacobi_rows: Bool[Array, " T"]  # the tets the Jacobi pass projects (all, or leftovers)
    jacobi_count: Float[Array, " V"]
    any_jacobi: Bool[Array, ""]  # some tet is in `jacobi_rows` (the hybrid pass runs)
    material: Material  # leaves f[P]
    muscles: Muscles | None  # leaves [M, P] / pairs [M, 2, P]
    cycle: StiffnessCycle | None
    config: SimConfig
    # with `config.muscle_radius > 0`: each muscle end's weights over the vertices,
    # `f[M, 2, V, P]`, summing to 1 per end (`actuation.muscle_patches`)
    patch: jax.Array | None = None
    # with `config.muscle_model == "contract"`: each muscle's unit rest direction `f[M, 3, P]`,
    # its weight over the tets `f[M, T, P]` (`actuation.muscle_fibres`) and the tets'
    # `D_m^-1` `f[T, 3, 3]`
    fibre_direction: jax.Array | None = None
    fibre_weight: jax.Array | None = None
    rest_inverse: jax.Array | None = None
    # a packed disjoint mesh (`packing.pack_bodies`): the body of each vertex `i32[V]` and tet
    # `i32[T]`, `segments` for the padding rows; None for equal blocks (`physics.bodies`)
    vertex_body: jax.Array | None = None
    tet_body: jax.Array | None = None
    # > 1: the mesh is `segments` disjoint bodies laid end to end, in equal blocks or packed
    # (`simulate_bodies`); centroids and failure flags are then per body (P must be 1).
    segments: int = dataclasses.field(default=1, metadata=dict(static=True))


@jax.tree_util.register_dataclass
@dataclasses.dataclass(frozen=True)
class SimState:
    """What changes: positions `[V, 3, P]` (m), velocities (m/s), the step, and failure
    flags `[P]` (`[segments]` for a disjoint mesh)."""

    positions: Float[Array, "V 3 P"]
    velocities: Float[Array, "V 3 P"]
    step: Int[Array, ""]
    failed: Bool[Array, " P"]


class Rollout(NamedTuple):
    """The result of `simulate` (one body) or `simulate_population` (leading axis `P`).

    Attributes:
        centroid: mass-weighted centroid after each step, `f32[num_steps + 1, 3]` (row 0 is
            the initial state).
        positions: final positions `f32[V, 3]`.
        velocities: final velocities `f32[V, 3]`.
        failed: a non-finite (or exploded, |x| > 1 km) value was produced (or, with
            `fail_on_inversion`, a tet turned inside out); the state was frozen at the last
            good step.
        frames: positions every `record_every` steps, `f32[num_steps // record_every + 1, V, 3]`,
            or None.
    """

    centroid: Float[Array, "S 3"]
    positions: Float[Array, "V 3"]
    velocities: Float[Array, "V 3"]
    failed: Bool[Array, ""]
    frames: Float[Array, "F V 3"] | None = None
