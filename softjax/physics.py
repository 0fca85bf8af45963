"""XPBD simulation of tetrahedral soft bodies: pure functions, jit-compiled and vmappable.

The solver follows XPBD (Macklin, Müller, Chentanez 2016: compliance instead of stiffness,
so behaviour does not hinge on the iteration count) integrated with many small substeps of
one constraint iteration each (Macklin et al. 2019, *Small Steps in Physics Simulation*).
Per substep of `h = dt / substeps`:

1. predict: `v += h (g + f_muscle / m)`, `x += h v`;
2. project edge lengths (stretching), then tet volumes (volume stiffness), each as
   graph-coloured Gauss-Seidel (constraints of one colour share no vertex, so a colour is
   one parallel pass) or, for meshes without a colouring, averaged Jacobi with
   over-relaxation (Macklin et al. 2014); then the hanging-node ties; then ground contact
   with positional Coulomb friction (Macklin 2019);
3. `v = (x - x_prev) / h`; damp relative velocity along edges.

Every vertex has the lumped mass `density * volume / 4` of each tet it belongs to; padded
vertices have zero inverse mass and never move.

From the paper's unit-less PhysX parameters to physical ones (why, in brief):

* Stiffness `s` in (0, 1] (stretching and volume alike). In PhysX a stiffness is the fraction
  of a constraint's error corrected per iteration, so 1 is "as rigid as the solver allows"
  and 0.8 is already markedly softer. We keep that shape while staying resolution- and
  iteration-independent by mapping `s` to a Young's modulus through a compliance
  `1 / E(s) = 1 / young_max + (1 - s) / (s * young_soft)`: at `s = 1` the body is as stiff as
  `young_max` (default 2.8e5 Pa, a soft silicone, the benchmark scene's value); at `s = 0.8`
  the modulus is about 4.5 times lower, enough for a grown body to visibly sag and recover
  under its own weight as the stiffness cycles; at `s = 0.3` it is ~8 kPa, jelly.
  An edge of rest length `L` then has spring stiffness `k = E L` (a lattice of springs of
  spacing `h` and stiffness `E h` has a modulus of order `E`), i.e. compliance `1 / (E L)`;
  a tet's volume constraint `C = V - V0` has compliance `V0 / K` with bulk modulus
  `K = E / (3 (1 - 2 nu))`, `nu = poisson` (default 0.4).
* Friction `mu` in [0.5, 1]: the Coulomb coefficient of kinetic friction against the ground;
  static friction is `static_friction_scale * mu` (default 1.0).
* Damping `d` in [0, 1]: relative velocity along every edge decays at the rate
  `d * damping_rate` (default 30 / s), which damps vibration but neither rigid motion nor
  sliding (PhysX's damping coefficient likewise acts on the edge springs).
"""

from __future__ import annotations

import dataclasses
import math
from typing import NamedTuple

import jax
import jax.numpy as jnp
import numpy as np
from jaxtyping import Array, Bool, Float, Int

from softjax.mesh.colouring import uncoloured_rows
from softjax.mesh.tetmesh import TetMesh
from softjax.sharding import pad_with_first, padded_size

MATERIAL_BOUNDS: dict[str, tuple[float, float]] = {
    "volume_stiffness": (0.1, 1.0),
    "stretching_stiffness": (0.3, 1.0),
    "friction": (0.5, 1.0),
    "damping": (0.0, 1.0),
}


def _is_concrete_float(x) -> bool:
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
    not checked (the GA keeps them in range).
    """

    volume_stiffness: Float[Array, "..."] | float = 1.0
    stretching_stiffness: Float[Array, "..."] | float = 1.0
    friction: Float[Array, "..."] | float = 0.8
    damping: Float[Array, "..."] | float = 0.1

    def __post_init__(self):
        for name, (lo, hi) in MATERIAL_BOUNDS.items():
            value = getattr(self, name)
            if not _is_concrete_float(value):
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
    `t >= phase` and `(t - phase) mod period < duty * period`.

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
    """Simulator settings. `substeps`, `smooth_wave` and `record_*` shape the computation and
    are static (part of the pytree structure); the others are traced leaves, so a sweep over
    them does not recompile.

    Attributes:
        dt: frame length, s (PhysX's 1/60).
        substeps: small steps per frame (static). 8 by default: at 4, a muscle pulling one
            light vertex of a coarse caterpillar inverts tets more often, and a body with
            inverted, fighting tets vibrates and ratchets along the ground at impossible
            speeds, which evolution finds and exploits. 8 does not end it: 50 of 64 random
            10-muscle layouts on the low caterpillar still invert a tet within 400 steps (2 of
            64 at 1 N, 3 of 64 at 16 substeps), and their distances at 8 and 32 substeps
            correlate only at 0.45 (0.72 at 16; measured 2026-12-16). See
            `fail_on_inversion`.
        gravity: m/s², along -z.
        density: kg/m³.
        muscle_force: force of one firing muscle, N (default 2.5, about 60 % of the weight of
            the 0.44 kg caterpillar: enough to slide a proleg against friction; at 4 N random
            layouts invert tets of the low-resolution body, at 8 N it hops chaotically).
        young_max: Young's modulus at stiffness 1, Pa.
        young_soft: modulus scale of the soft end of the stiffness mapping, Pa.
        poisson: Poisson's ratio for the bulk modulus of the volume constraints.
        damping_rate: edge damping rate at damping 1, 1/s.
        static_friction_scale: static / kinetic friction ratio.
        omega: Jacobi over-relaxation factor (Macklin et al. 2014 suggest 1..2).
        ground: whether the z = 0 ground plane exists (static).
        smooth_wave: use the sigmoid-smoothed square wave (for gradients) (static).
        wave_temperature: width of the smoothed edges, steps.
        edge_stiffness_scale: an edge's spring stiffness is `scale * E * L`; the lattice of
            edges and volume constraints is stiffer than a continuum of modulus `E`, and 0.2
            brings the measured self-weight sag of a block to the continuum's `rho g H / 2E`
            within about 30 % (see tests/test_physics.py).
        symmetric: each Gauss-Seidel substep sweeps the colours forward then backward (twice
            the work; less order bias) (static).
        solver: "gauss_seidel" (graph-coloured, needs `mesh.edge_colours`/`tet_colours`),
            "jacobi" (averaged, any mesh), "auto": Gauss-Seidel where the mesh carries a
            colouring, else Jacobi, or "hybrid": Gauss-Seidel over the colour tables, then
            averaged Jacobi over the valid rows missing from them (for colourings made in
            `jit` by `mesh.colouring.with_colouring`, which can overflow on bodies with a
            vertex in very many tets); with complete tables it equals "gauss_seidel" at
            the cost of an extra Jacobi pass (static).
        fail_on_inversion: a body with a real tet turned inside out (negative volume) at the
            end of a frame has failed: it is frozen and flagged like a non-finite one
            (static). A muscle that crushes a coarse body can invert tets; the inverted
            tets' constraints then push the wrong way and feed energy in, and the body can
            launch itself along the ground (0.7 m in under a second, measured on an evolved
            gait-muscle robot) faster than any gait: evolution found and exploited that.
            Off by default for now: at 8 substeps and 2.5 N, 50 of 64 random gait-muscle
            robots invert a tet within 400 steps, and 12 of 32 random 8-iteration grown
            bodies invert one sliver mildly (-1 % to -60 % of its volume) under the
            stiffness cycle (measured 2026-12-16), so turning it on changes what every
            scheme can evolve; see RESULTS.md. The paper's PhysX did not report inversions.
    """

    dt: float = 1.0 / 60.0
    substeps: int = 8
    gravity: float = 9.81
    density: float = 1000.0
    muscle_force: float = 2.5
    young_max: float = 2.8e5
    young_soft: float = 2.0e4
    poisson: float = 0.4
    damping_rate: float = 30.0
    static_friction_scale: float = 1.0
    omega: float = 1.5
    ground: bool = True
    smooth_wave: bool = False
    wave_temperature: float = 2.0
    solver: str = "auto"
    edge_stiffness_scale: float = 0.2
    symmetric: bool = False
    fail_on_inversion: bool = False

    def __post_init__(self):
        if not isinstance(self.substeps, int | np.integer) or self.substeps < 1:
            raise ValueError(f"SimConfig.substeps must be a positive int, got {self.substeps!r}")
        for name in ("dt", "density", "young_max", "young_soft", "wave_temperature"):
            v = getattr(self, name)
            if _is_concrete_float(v) and not float(v) > 0:
                raise ValueError(f"SimConfig.{name} must be > 0, got {v!r}")
        if self.solver not in SOLVERS:
            raise ValueError(f"SimConfig.solver must be one of {SOLVERS}, got {self.solver!r}")
        if _is_concrete_float(self.poisson) and not 0.0 <= float(self.poisson) < 0.5:
            raise ValueError(f"SimConfig.poisson must be in [0, 0.5), got {self.poisson!r}")


SOLVERS = ("auto", "gauss_seidel", "jacobi", "hybrid")
_STATIC_CONFIG = ("substeps", "ground", "smooth_wave", "solver", "symmetric",
                  "fail_on_inversion")
jax.tree_util.register_dataclass(
    SimConfig,
    data_fields=[f.name for f in dataclasses.fields(SimConfig) if f.name not in _STATIC_CONFIG],
    meta_fields=list(_STATIC_CONFIG),
)


@jax.tree_util.register_dataclass
@dataclasses.dataclass(frozen=True)
class Model:
    """What does not change during a rollout (brax/MJX's model): topology, rest state, masses,
    and the per-body parameters of a population of `P` bodies sharing one mesh.

    Inside the solver the population is the innermost array axis (positions `[V, 3, P]`):
    every gather and scatter then moves `3 P` contiguous floats, which vectorises on a CPU.
    """

    mesh: TetMesh
    inv_mass: Float[Array, " V"]
    mass: Float[Array, " V"]
    rest_length: Float[Array, " E"]
    rest_volume: Float[Array, " T"]
    edge_count: Float[Array, " V"]  # edges at each vertex, for Jacobi averaging
    tet_count: Float[Array, " V"]
    tie_count: Float[Array, " V"]
    material: Material  # leaves f[P]
    muscles: Muscles | None  # leaves [M, P] / pairs [M, 2, P]
    cycle: StiffnessCycle | None
    config: SimConfig
    # > 1: the mesh is `segments` disjoint bodies of equal vertex count laid end to end
    # (`simulate_bodies`); centroids and failure flags are then per body (P must be 1).
    segments: int = dataclasses.field(default=1, metadata=dict(static=True))


@jax.tree_util.register_dataclass
@dataclasses.dataclass(frozen=True)
class SimState:
    """What changes: positions `[V, 3, P]` (m), velocities (m/s), the step, failure flags [P]."""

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
        failed: a non-finite (or exploded, |x| > 1 km) value was produced; the state was
            frozen at the last good step.
        frames: positions every `record_every` steps, `f32[num_steps // record_every + 1, V, 3]`,
            or None.
    """

    centroid: Float[Array, "S 3"]
    positions: Float[Array, "V 3"]
    velocities: Float[Array, "V 3"]
    failed: Bool[Array, ""]
    frames: Float[Array, "F V 3"] | None = None


# ------------------------------------------------------------------ material mapping
def young_modulus(stiffness, config: SimConfig):
    """Young's modulus (Pa) for a unit-less PhysX stiffness in (0, 1]; see the module doc."""
    s = jnp.clip(stiffness, 1e-4, 1.0)
    return 1.0 / (1.0 / config.young_max + (1.0 - s) / (s * config.young_soft))


def square_wave(t, period, phase, duty):
    """1.0 while a muscle fires at step `t`, else 0.0 (hard edges)."""
    u = jnp.mod(t - phase, period)
    return ((t >= phase) & (u < duty * period)).astype(jnp.result_type(float))


def smooth_square_wave(t, period, phase, duty, temperature):
    """A sigmoid-smoothed square wave, differentiable in period, phase and duty.

    `cos(2 pi (u - duty/2)) > cos(pi duty)` holds exactly while the phase fraction `u` lies in
    `(0, duty)`, so a sigmoid of the difference is a periodic, everywhere-smooth square wave
    whose edges are about `temperature` steps wide; a second sigmoid delays the first edge.
    """
    u = (t - phase) / period
    gap = jnp.cos(2 * jnp.pi * (u - duty / 2)) - jnp.cos(jnp.pi * duty)
    # the slope of `gap` at an edge is 2 pi sin(pi duty) / period per step
    slope = 2 * jnp.pi * jnp.maximum(jnp.sin(jnp.pi * duty), 1e-3) / period
    on = jax.nn.sigmoid(gap / (slope * temperature))
    return on * jax.nn.sigmoid((t - phase) / temperature + 2.0)


# ------------------------------------------------------------------ validation
def _check_mesh(mesh: TetMesh):
    if not isinstance(mesh, TetMesh):
        raise ValueError(f"mesh must be a softjax.mesh.TetMesh, got {type(mesh).__name__}")
    checks = (("vertices", 2, 3), ("tets", 2, 4), ("edges", 2, 2), ("faces", 2, 3), ("ties", 2, 3))
    for name, ndim, last in checks:
        a = getattr(mesh, name)
        if a.ndim != ndim or a.shape[-1] != last:
            raise ValueError(f"mesh.{name} must have shape (n, {last}) for one robot "
                             f"(vmap for a batch), got {a.shape}")
    if not jnp.issubdtype(mesh.vertices.dtype, jnp.floating):
        raise ValueError(f"mesh.vertices must be floating point, got {mesh.vertices.dtype}")


def _check_muscles(muscles: Muscles, mesh: TetMesh, batched: bool):
    if not isinstance(muscles, Muscles):
        raise ValueError(f"muscles must be physics.Muscles, got {type(muscles).__name__}")
    pairs = muscles.pairs
    want = 3 if batched else 2
    if pairs.ndim != want or pairs.shape[-1] != 2:
        shape = "(P, num_muscles, 2)" if batched else "(num_muscles, 2)"
        raise ValueError(f"muscles.pairs must have shape {shape}, got {pairs.shape}")
    if isinstance(pairs, jax.core.Tracer):
        return
    pairs = np.asarray(pairs)
    if not np.issubdtype(pairs.dtype, np.integer):
        raise ValueError(f"muscles.pairs must be integers, got {pairs.dtype}")
    num_v = mesh.vertices.shape[0]
    if pairs.size and (pairs.min() < 0 or pairs.max() >= num_v):
        raise ValueError(f"muscles.pairs index vertices {pairs.min()}..{pairs.max()}, "
                         f"but the mesh has {num_v} vertices")
    if not isinstance(mesh.vertex_mask, jax.core.Tracer) and not isinstance(
            muscles.active, jax.core.Tracer):
        real = np.asarray(mesh.vertex_mask)[pairs]  # [..., M, 2]
        active = np.broadcast_to(np.asarray(muscles.active)[..., None], real.shape)
        if np.any(~real & active):
            raise ValueError("muscles.pairs name padded (masked) vertices of the mesh")


# ------------------------------------------------------------------ construction
def _population(tree, num: int):
    """Broadcast the leaves of a per-body pytree to a leading axis of `num` bodies."""
    return jax.tree.map(lambda a: jnp.broadcast_to(jnp.asarray(a), (num,) + jnp.shape(a)[1:])
                        if jnp.ndim(a) and jnp.shape(a)[0] == num
                        else jnp.broadcast_to(jnp.asarray(a), (num,) + jnp.shape(a)), tree)


def init(
    mesh: TetMesh,
    material: Material,
    muscles: Muscles | None = None,
    stiffness_cycle: StiffnessCycle | None = None,
    config: SimConfig = SimConfig(),
    initial_velocity=None,
    num_bodies: int = 1,
) -> tuple[Model, SimState]:
    """Build the model and the initial state of `num_bodies` bodies sharing `mesh`.

    Args:
        mesh: one (possibly padded) TetMesh, already placed where it should start.
        material: `Material` with scalar leaves or leaves `f[num_bodies]`.
        muscles: optional `Muscles`; leaves `[M]`/pairs `[M, 2]` (shared) or with a leading
            `num_bodies` axis.
        stiffness_cycle: optional `StiffnessCycle`.
        config: `SimConfig`.
        initial_velocity: optional, m/s: `f[3]`, `f[V, 3]` (shared), or `f[P, 3]`,
            `f[P, V, 3]` with `P = num_bodies` (by number of dimensions: 1, 2 shared, 3).
        num_bodies: population size `P` (static).
    """
    _check_mesh(mesh)
    x = mesh.vertices
    dtype = x.dtype
    vmask = mesh.vertex_mask.astype(dtype)
    tmask = mesh.tet_mask.astype(dtype)
    emask = mesh.edge_mask.astype(dtype)
    num_v = x.shape[0]
    p = num_bodies

    pos = x[mesh.tets]
    vol = jnp.linalg.det(pos[:, 1:] - pos[:, :1]) / 6.0 * tmask
    mass = jnp.zeros(num_v, dtype).at[mesh.tets].add(
        jnp.broadcast_to((config.density * vol / 4.0)[:, None], mesh.tets.shape))
    inv_mass = jnp.where(mass > 0, 1.0 / jnp.where(mass > 0, mass, 1.0), 0.0) * vmask

    ea, eb = mesh.edges[:, 0], mesh.edges[:, 1]
    rest_length = jnp.linalg.norm(x[eb] - x[ea], axis=-1) * emask

    material = Material(*(jnp.broadcast_to(jnp.asarray(getattr(material, n), dtype), (p,))
                          for n in MATERIAL_BOUNDS))
    if muscles is not None:
        if muscles.pairs.ndim == 2:
            muscles = jax.tree.map(lambda a: jnp.broadcast_to(a, (p,) + a.shape), muscles)
        elif muscles.pairs.shape[0] != p:
            raise ValueError(f"muscles have a leading axis of {muscles.pairs.shape[0]} bodies, "
                             f"expected {p}")
        # bodies innermost, like the positions
        muscles = Muscles(
            pairs=jnp.moveaxis(muscles.pairs, 0, -1),
            period=jnp.asarray(muscles.period, dtype).T, phase=jnp.asarray(muscles.phase, dtype).T,
            duty=jnp.asarray(muscles.duty, dtype).T, active=muscles.active.T)

    model = Model(mesh=mesh, inv_mass=inv_mass, mass=mass, rest_length=rest_length,
                  rest_volume=vol, edge_count=_rows_at_vertex(mesh.edges, emask, num_v),
                  tet_count=_rows_at_vertex(mesh.tets, tmask, num_v),
                  tie_count=_rows_at_vertex(mesh.ties, mesh.tie_mask.astype(dtype), num_v),
                  material=material, muscles=muscles, cycle=stiffness_cycle, config=config)
    positions = jnp.broadcast_to(x[:, :, None], (num_v, 3, p))
    v = jnp.zeros((num_v, 3, p), dtype)
    if initial_velocity is not None:
        iv = jnp.asarray(initial_velocity, dtype)
        if iv.ndim == 1:
            iv = iv[None, :, None]
        elif iv.ndim == 2 and iv.shape == (num_v, 3):
            iv = iv[:, :, None]
        elif iv.ndim == 2 and iv.shape == (p, 3):
            iv = iv.T[None]
        elif iv.ndim == 3 and iv.shape == (p, num_v, 3):
            iv = jnp.moveaxis(iv, 0, -1)
        else:
            raise ValueError(f"initial_velocity has shape {iv.shape}; expected (3,), "
                             f"({num_v}, 3), ({p}, 3) or ({p}, {num_v}, 3)")
        v = v + iv
    v = v * vmask[:, None, None]
    state = SimState(positions=positions, velocities=v, step=jnp.zeros((), jnp.int32),
                     failed=jnp.zeros((p,), bool))
    return model, state


# ------------------------------------------------------------------ the constraints
def _cross(a, b):
    """Cross product over axis 1 of `[..., 3, P]` arrays."""
    ax, ay, az = a[:, 0], a[:, 1], a[:, 2]
    bx, by, bz = b[:, 0], b[:, 1], b[:, 2]
    return jnp.stack([ay * bz - az * by, az * bx - ax * bz, ax * by - ay * bx], axis=1)


def _safe_div(num, den):
    return num / jnp.where(den > 0, den, 1.0) * (den > 0)


def _edge_corrections(model: Model, x, idx, inv_stiffness, valid):
    """XPBD correction of the edge rows `idx`: returns ends `a, b` and `dl n` `[W, 3, P]`.

    `inv_stiffness[e, p]` is the edge compliance divided by h² (alpha tilde)."""
    e, w = model.mesh.edges[idx], model.inv_mass
    a, b = e[:, 0], e[:, 1]
    d = x[b] - x[a]  # [W, 3, P]
    length = jnp.sqrt(jnp.sum(d * d, 1) + 1e-20)  # [W, P]
    n = d / length[:, None]
    c = length - model.rest_length[idx][:, None]
    denom = (w[a] + w[b])[:, None] + inv_stiffness
    dl = jnp.where(valid[:, None], _safe_div(c, denom), 0.0)
    return a, b, dl[:, None] * n


def _volume_corrections(model: Model, x, idx, inv_stiffness, valid):
    """XPBD correction of the volume constraints of tet rows `idx`: `[W, 4, 3, P]`."""
    t, w = model.mesh.tets[idx], model.inv_mass
    p = x[t]  # [W, 4, 3, P]
    d1, d2, d3 = p[:, 1] - p[:, 0], p[:, 2] - p[:, 0], p[:, 3] - p[:, 0]
    g1, g2, g3 = _cross(d2, d3) / 6.0, _cross(d3, d1) / 6.0, _cross(d1, d2) / 6.0
    grads = jnp.stack([-(g1 + g2 + g3), g1, g2, g3], axis=1)  # [W, 4, 3, P]
    vol = jnp.sum(d1 * g1, 1)  # [W, P]
    wt = w[t]  # [W, 4]
    denom = jnp.einsum("wk,wkp->wp", wt, jnp.sum(grads * grads, 2)) + inv_stiffness
    dl = jnp.where(valid[:, None], -_safe_div(vol - model.rest_volume[idx][:, None], denom), 0.0)
    return t, (wt[:, :, None] * dl[:, None])[:, :, None] * grads


def _ordered(table, reverse: bool):
    """The colour table, its colours in reverse order for the backward half of a symmetric
    sweep.

    Gauss-Seidel results depend on the colour order. A fixed order biases every step the
    same way, which shows as a slow sideways drift of a mirror-symmetric body under a
    symmetric gait (at low resolution it is of the order of the forward distance). Changing
    the order between substeps makes a resting body jitter (measured), so the order stays
    fixed; `SimConfig.symmetric` adds a backward sweep to each substep instead."""
    return table[::-1] if reverse else table


def _colour_pass(table, x, body):
    """Gauss-Seidel over the colours of `table`: one colour's constraints share no vertex,
    so they are projected together with no averaging; colours go one after another."""
    def colour(x, idx):
        valid = idx >= 0
        return body(x, jnp.maximum(idx, 0), valid), None

    return jax.lax.scan(colour, x, table)[0]


def _add_pairs(x, w, a, b, corr):
    """Add `w[a] corr` at the ends `a` and `-w[b] corr` at the ends `b` of edge rows (equal
    and opposite before the inverse masses): `x` `[V, 3, P]`, `corr` `[R, 3, P]`."""
    return x.at[a].add(w[a][:, None, None] * corr).at[b].add(-w[b][:, None, None] * corr)


def _gs_edges(model: Model, x, edge_alpha, reverse=False):
    w = model.inv_mass

    def body(x, idx, valid):
        a, b, corr = _edge_corrections(model, x, idx, edge_alpha(idx),
                                       valid & model.mesh.edge_mask[idx])
        return _add_pairs(x, w, a, b, corr)

    return _colour_pass(_ordered(model.mesh.edge_colours, reverse), x, body)


def _gs_volumes(model: Model, x, volume_alpha, reverse=False):
    def body(x, idx, valid):
        t, corr = _volume_corrections(model, x, idx, volume_alpha(idx),
                                      valid & model.mesh.tet_mask[idx])
        return x.at[t].add(corr)

    return _colour_pass(_ordered(model.mesh.tet_colours, reverse), x, body)


def _jacobi_edges(model: Model, x, edge_alpha, rows=None, cnt=None):
    """All edges at once; each constraint's correction is scaled by `omega / n` with `n` the
    larger vertex degree of its ends: averaged per constraint, not per vertex, so the
    corrections stay equal and opposite and linear momentum is conserved exactly.

    `rows` (bool[E]) restricts the pass to some edges, `cnt` then counts only those."""
    w = model.inv_mass
    cnt = model.edge_count if cnt is None else cnt
    rows = model.mesh.edge_mask if rows is None else rows
    idx = _edge_order(model)
    a, b, corr = _edge_corrections(model, x, idx, edge_alpha(idx), rows[idx])
    corr = corr * (model.config.omega / jnp.maximum(cnt[a], cnt[b]))[:, None, None]
    return _add_pairs(x, w, a, b, corr)


def _jacobi_volumes(model: Model, x, volume_alpha, rows=None, cnt=None):
    cnt = model.tet_count if cnt is None else cnt
    rows = model.mesh.tet_mask if rows is None else rows
    idx = jnp.arange(model.mesh.tets.shape[0])
    t, corr = _volume_corrections(model, x, idx, volume_alpha(idx), rows)
    scale = model.config.omega / jnp.max(cnt[t], axis=-1)
    return x.at[t].add(corr * scale[:, None, None, None])


def _project_ties(model: Model, x):
    """Hold each hanging node at the midpoint of its edge (a hard constraint, Jacobi)."""
    ties, w = model.mesh.ties, model.inv_mass
    h, a, b = ties[:, 0], ties[:, 1], ties[:, 2]
    c = x[h] - 0.5 * (x[a] + x[b])  # [N, 3, P]
    denom = w[h] + 0.25 * (w[a] + w[b])
    s = jnp.where(model.mesh.tie_mask, _safe_div(1.0, denom), 0.0)
    s = s / jnp.max(model.tie_count[ties], axis=-1)
    corr = s[:, None, None] * c
    col = lambda i: w[i][:, None, None]
    return (x.at[h].add(-col(h) * corr).at[a].add(0.5 * col(a) * corr)
            .at[b].add(0.5 * col(b) * corr))


def _ground_contact(model: Model, x, x_prev, friction):
    """Push vertices out of the ground and apply positional Coulomb friction (Macklin 2019):
    a contact's tangential motion within this substep is cancelled while it is below
    `mu_s * depth` (static), else reduced by `mu_k * depth` (kinetic)."""
    z = x[:, 2]  # [V, P]
    depth = jnp.maximum(-z, 0.0)
    contact = (depth > 0) & (model.inv_mass > 0)[:, None]
    dxt = x[:, :2] - x_prev[:, :2]  # [V, 2, P]
    dist = jnp.sqrt(jnp.sum(dxt * dxt, 1) + 1e-24)
    mu_k = friction[None]
    mu_s = mu_k * model.config.static_friction_scale
    static = dist < mu_s * depth
    scale = jnp.where(static, 1.0, jnp.minimum(mu_k * depth / dist, 1.0))
    xy = x[:, :2] - jnp.where(contact, scale, 0.0)[:, None] * dxt
    return jnp.concatenate([xy, jnp.where(contact, 0.0, z)[:, None]], axis=1)


def _spread_rows(num_rows: int):
    """The rows `0 .. num_rows - 1` in an order where neighbours are far apart: row
    `i * s mod num_rows`, `s` coprime with `num_rows` near `0.618 num_rows` (a host table,
    `i32[num_rows]`, a constant of the compiled pass).

    Edges are stored sorted by their first vertex, so a pass over them in storage order
    scatters into one vertex many times in a row, and each add waits for the one before it:
    a scatter of 327760 sorted rows of 3 floats took 3.0 ms against 0.7-0.95 ms shuffled, and
    a developmental population (20 grown bodies of up to 4096 tets) ran 1.25-1.28x faster with
    its full edge passes in this order (measured 2026-12-16, BENCHMARKS.md '## Row order')."""
    step = max(1, round(num_rows * 0.6180339887))
    while math.gcd(step, num_rows) != 1:
        step += 1
    return (np.arange(num_rows, dtype=np.int64) * step % max(num_rows, 1)).astype(np.int32)


def _edge_order(model: Model):
    """The order the full passes visit the edge rows in: `_spread_rows`, within each body of
    a disjoint mesh, so that a body's rows are summed in the same order as when it is
    simulated alone (`simulate_bodies` then gives the numbers of `vmap(simulate)`)."""
    num_edges, segments = model.mesh.edges.shape[0], model.segments
    per_body = num_edges // segments
    return (np.arange(segments, dtype=np.int32)[:, None] * per_body
            + _spread_rows(per_body)[None]).reshape(-1)


# `_damp` runs over the edges in chunks of this many rows when at least
# `DAMP_CHUNK_MIN_BODIES` bodies share the mesh: the pass's intermediates (several
# `[E, 3, P]` arrays, 1 MB each for 16x4x4 cubes and 40 bodies) then stay in the L1 and L2
# caches. Measured 2026-12-16 (2-core Xeon, 5-9 interleaved repeats): 1.06-1.2x faster for
# 16x4x4 cubes with 16 and 40 bodies and 8x2x2 with 40; 0.92x for 32x8x8 in batches of 8 and
# 0.92-1.0x for one disjoint mesh (P = 1), which keep the single pass.
DAMP_CHUNK_ROWS = 128
DAMP_CHUNK_MIN_BODIES = 16


def _damp(model: Model, x, v, rate, h):
    """Reduce each edge's relative velocity along the edge by a factor `exp(-rate h)`.

    Summed, not averaged, so each edge damps at the stated rate; scaled down only where the
    edges at a vertex would together remove more than its whole velocity. The scale is per
    edge, so the impulses stay equal and opposite and momentum is kept. Every impulse is
    computed from the velocities before the pass (Jacobi), however the rows are split."""
    e, w, cnt = model.mesh.edges, model.inv_mass, model.edge_count
    num_edges, bodies = e.shape[0], x.shape[-1]
    fraction = 1.0 - jnp.exp(-rate * h)  # [P]

    def impulses(idx, valid):
        a, b = e[idx, 0], e[idx, 1]
        d = x[b] - x[a]
        n = d / jnp.sqrt(jnp.sum(d * d, 1, keepdims=True) + 1e-20)
        rel = jnp.sum((v[b] - v[a]) * n, 1)  # [R, P]
        k = fraction[None] * jnp.where(valid[:, None], rel, 0.0)
        k = k * _safe_div(1.0, w[a] + w[b])[:, None]
        k = k / jnp.maximum(1.0, fraction[None] * jnp.maximum(cnt[a], cnt[b])[:, None])
        return a, b, k[:, None] * n

    if bodies < DAMP_CHUNK_MIN_BODIES or num_edges <= DAMP_CHUNK_ROWS:
        idx = _edge_order(model)
        return _add_pairs(v, w, *impulses(idx, model.mesh.edge_mask[idx]))
    chunks = -(-num_edges // DAMP_CHUNK_ROWS)
    table = jnp.arange(chunks * DAMP_CHUNK_ROWS, dtype=jnp.int32).reshape(chunks, -1)

    def chunk(dv, idx):
        inside = idx < num_edges
        idx = jnp.minimum(idx, num_edges - 1)
        return _add_pairs(dv, w, *impulses(idx, inside & model.mesh.edge_mask[idx])), None

    return v + jax.lax.scan(chunk, jnp.zeros_like(v), table)[0]


def _stiffness_factor(model: Model, t):
    if model.cycle is None:
        return 1.0
    in_low = jnp.mod(t, model.cycle.period) >= model.cycle.period / 2
    return jnp.where(in_low, model.cycle.low, 1.0)


def _muscle_forces(model: Model, x, t):
    """Equal and opposite forces along the line between each firing muscle's two vertices."""
    m, cfg = model.muscles, model.config
    if cfg.smooth_wave:
        on = smooth_square_wave(t, m.period, m.phase, m.duty, cfg.wave_temperature)
    else:
        on = square_wave(t, m.period, m.phase, m.duty)
    on = on * m.active  # [M, P]
    body = jnp.arange(x.shape[-1])[None, :]
    a, b = m.pairs[:, 0], m.pairs[:, 1]  # [M, P]
    d = x[b, :, body] - x[a, :, body]  # [M, P, 3]
    u = d / jnp.sqrt(jnp.sum(d * d, -1, keepdims=True) + 1e-12)
    f = (cfg.muscle_force * on)[..., None] * u
    return jnp.zeros_like(x).at[a, :, body].add(f).at[b, :, body].add(-f)


def _use_colours(model: Model) -> bool:
    """Whether `config.solver` (a static choice) selects the coloured Gauss-Seidel solver."""
    coloured = model.mesh.edge_colours is not None and model.mesh.tet_colours is not None
    solver = model.config.solver
    if solver in ("gauss_seidel", "hybrid") and not coloured:
        raise ValueError(f"SimConfig.solver={solver!r} needs a mesh with edge_colours and "
                         f"tet_colours (TetMesh.build or mesh.colouring.with_colouring derive "
                         f"them); use 'jacobi' or 'auto'")
    return solver in ("gauss_seidel", "hybrid") or (solver == "auto" and coloured)


def _rows_at_vertex(rows, weight, num_vertices: int):
    """How many of the (weighted, 0/1) constraint `rows` touch each vertex, at least 1: the
    Jacobi averaging counts. `rows` `i32[R, k]`, `weight` `f[R]` -> `f[num_vertices]`."""
    per_row = jnp.broadcast_to(weight[:, None], rows.shape)
    return jnp.maximum(jnp.zeros(num_vertices, weight.dtype).at[rows].add(per_row), 1.0)


def _leftovers(model: Model):
    """The hybrid solver's rows missing from the colour tables (an overflowed colouring) and
    how many of them meet at each vertex: `(edge_rows, edge_count, tet_rows, tet_count)`."""
    mesh, dtype = model.mesh, model.inv_mass.dtype
    num_v = mesh.vertices.shape[0]
    edges = uncoloured_rows(mesh.edge_colours, mesh.edge_mask)
    tets = uncoloured_rows(mesh.tet_colours, mesh.tet_mask)
    return (edges, _rows_at_vertex(mesh.edges, edges.astype(dtype), num_v),
            tets, _rows_at_vertex(mesh.tets, tets.astype(dtype), num_v))


def _inverted(model: Model, x):
    """Which real tets are turned inside out, `bool[T, P]`."""
    p = x[model.mesh.tets]  # [T, 4, 3, P]
    d1, d2, d3 = p[:, 1] - p[:, 0], p[:, 2] - p[:, 0], p[:, 3] - p[:, 0]
    return (jnp.sum(d1 * _cross(d2, d3), 1) < 0) & model.mesh.tet_mask[:, None]


def step(model: Model, state: SimState) -> SimState:
    """Advance one frame of `config.dt` (`config.substeps` substeps). Pure and jittable."""
    cfg, mat = model.config, model.material
    h = cfg.dt / cfg.substeps
    t = state.step.astype(state.positions.dtype)

    # Material for this frame: the stiffness cycle scales both stiffnesses; compliances are
    # separable (per constraint × per body), so they are formed per colour on the fly.
    factor = _stiffness_factor(model, t)
    inv_young = 1.0 / young_modulus(mat.stretching_stiffness * factor, cfg)  # [P]
    inv_bulk = 3.0 * (1.0 - 2.0 * cfg.poisson) / young_modulus(mat.volume_stiffness * factor,
                                                               cfg)
    edge_geom = 1.0 / (cfg.edge_stiffness_scale * jnp.maximum(model.rest_length, 1e-9)) / h**2
    vol_geom = jnp.abs(model.rest_volume) / h**2
    edge_alpha = lambda idx: edge_geom[idx][:, None] * inv_young[None]
    volume_alpha = lambda idx: vol_geom[idx][:, None] * inv_bulk[None]
    damping = mat.damping * cfg.damping_rate
    coloured = _use_colours(model)
    if cfg.solver == "hybrid":
        edge_rest, edge_rest_count, tet_rest, tet_rest_count = _leftovers(model)

    # External accelerations are constant over a frame (muscles switch per step, as in PhysX).
    moving = (model.inv_mass > 0)[:, None, None]
    accel = jnp.zeros_like(state.positions).at[:, 2].add(-cfg.gravity)
    if model.muscles is not None:
        accel = accel + _muscle_forces(model, state.positions, t) * model.inv_mass[:, None, None]
    accel = accel * moving

    def substep(_, xv):
        x, v = xv
        v = v + h * accel
        x_prev = x
        x = x + h * v
        if coloured:
            x = _gs_edges(model, x, edge_alpha, False)
            x = _gs_volumes(model, x, volume_alpha, False)
            if cfg.symmetric:
                x = _gs_volumes(model, x, volume_alpha, True)
                x = _gs_edges(model, x, edge_alpha, True)
            if cfg.solver == "hybrid":
                x = _jacobi_edges(model, x, edge_alpha, edge_rest, edge_rest_count)
                x = _jacobi_volumes(model, x, volume_alpha, tet_rest, tet_rest_count)
        else:
            x = _jacobi_edges(model, x, edge_alpha)
            x = _jacobi_volumes(model, x, volume_alpha)
        x = _project_ties(model, x)
        if cfg.ground:
            x = _ground_contact(model, x, x_prev, mat.friction)
        v = (x - x_prev) / h
        # per substep: at h the damping stays well inside its explicit stability limit
        v = _damp(model, x, v, damping, h)
        return x, v

    x, v = jax.lax.fori_loop(0, cfg.substeps, substep, (state.positions, state.velocities))
    good = jnp.isfinite(x) & jnp.isfinite(v) & (jnp.abs(x) < 1e3)  # [V, 3, P]
    if model.segments == 1:
        ok = jnp.all(good, (0, 1)) & ~state.failed  # [P]
        if cfg.fail_on_inversion:
            ok = ok & ~jnp.any(_inverted(model, x), 0)
        keep = ok
    else:  # per body of a disjoint mesh (P = 1): [segments]
        ok = jnp.all(good.reshape(model.segments, -1), 1) & ~state.failed
        if cfg.fail_on_inversion:
            ok = ok & ~jnp.any(_inverted(model, x).reshape(model.segments, -1), 1)
        keep = jnp.repeat(ok, x.shape[0] // model.segments)[:, None, None]
    # A failed body is frozen at its last good state so it never poisons later arithmetic.
    x = jnp.where(keep, x, state.positions)
    v = jnp.where(keep, v, jnp.zeros_like(v))
    return SimState(positions=x, velocities=v, step=state.step + 1, failed=~ok)


def centroid(model: Model, positions):
    """Mass-weighted centroid of the real vertices, `[P, 3]` (m); of each body of a disjoint
    mesh, `[segments, 3]`, when `model.segments > 1`."""
    m = model.mass
    if model.segments > 1:
        s = model.segments
        m = m.reshape(s, -1)
        x = positions[..., 0].reshape(s, -1, 3)
        return jnp.einsum("sv,svc->sc", m, x) / jnp.maximum(jnp.sum(m, 1), 1e-12)[:, None]
    return (jnp.einsum("v,vcp->pc", m, positions) / jnp.maximum(jnp.sum(m), 1e-12))


def _check_steps(num_steps, record_every):
    if not isinstance(num_steps, int | np.integer) or num_steps < 0:
        raise ValueError(f"num_steps must be a non-negative int (static), got {num_steps!r}")
    if record_every is not None and (not isinstance(record_every, int | np.integer)
                                     or record_every < 1):
        raise ValueError(f"record_every must be a positive int or None, got {record_every!r}")


def _rollout(model: Model, state: SimState, num_steps: int, record_every: int | None):
    c0 = centroid(model, state.positions)

    def one(state, _):
        state = step(model, state)
        return state, centroid(model, state.positions)

    frames = None
    if record_every is None:
        state, cs = jax.lax.scan(one, state, None, length=num_steps)
    else:
        num_frames = num_steps // record_every

        def chunk(state, _):
            state, cs = jax.lax.scan(one, state, None, length=record_every)
            return state, (cs, state.positions)

        x0 = state.positions
        state, (cs, frames) = jax.lax.scan(chunk, state, None, length=num_frames)
        cs = cs.reshape((-1,) + cs.shape[2:])
        frames = jnp.concatenate([x0[None], frames], 0)  # [F, V, 3, P]
        rest = num_steps - num_frames * record_every
        if rest:
            state, cs_rest = jax.lax.scan(one, state, None, length=rest)
            cs = jnp.concatenate([cs, cs_rest], 0)
    centroids = jnp.concatenate([c0[None], cs], 0)  # [S + 1, P, 3]
    return Rollout(
        centroid=jnp.moveaxis(centroids, 1, 0),
        positions=jnp.moveaxis(state.positions, -1, 0),
        velocities=jnp.moveaxis(state.velocities, -1, 0),
        failed=state.failed,
        frames=None if frames is None else jnp.moveaxis(frames, -1, 0),
    )


def disjoint_union(meshes: TetMesh) -> TetMesh:
    """One mesh holding the `B` meshes of a stacked batch (leading axis `B`, one padded
    shape) side by side: body `b`'s vertex `i` is vertex `b * V + i`; its rows come after
    body `b - 1`'s. Colour tables are merged colour by colour (bodies share no vertex, so
    one colour of every body is still one parallel pass). Jittable."""
    b, v = meshes.vertices.shape[:2]
    offset = lambda rows, size: (rows + (jnp.arange(b) * size).reshape((b,) + (1,) *
                                                                        (rows.ndim - 1)))
    flat = lambda a: a.reshape((-1,) + a.shape[2:])

    def table(t, rows):
        if t is None:
            return None
        t = jnp.where(t >= 0, offset(t, rows), -1)  # [B, C, W]
        return jnp.swapaxes(t, 0, 1).reshape(t.shape[1], -1)

    return TetMesh(
        vertices=flat(meshes.vertices), tets=flat(offset(meshes.tets, v)),
        vertex_mask=flat(meshes.vertex_mask), tet_mask=flat(meshes.tet_mask),
        edges=flat(offset(meshes.edges, v)), edge_mask=flat(meshes.edge_mask),
        faces=flat(offset(meshes.faces, v)), face_mask=flat(meshes.face_mask),
        ties=flat(offset(meshes.ties, v)), tie_mask=flat(meshes.tie_mask),
        edge_colours=table(meshes.edge_colours, meshes.edges.shape[1]),
        tet_colours=table(meshes.tet_colours, meshes.tets.shape[1]))


def simulate_bodies(
    meshes: TetMesh,
    material: Material,
    num_steps: int,
    stiffness_cycle: StiffnessCycle | None = None,
    config: SimConfig = SimConfig(),
    record_every: int | None = None,
) -> Rollout:
    """Simulate `B` differently shaped bodies (a stacked batch of padded meshes of one
    shape, e.g. grown bodies) with one material; returns a `Rollout` with leading axis `B`.

    The same numbers as `jax.vmap(simulate, in_axes=(0, None, None))` (to float rounding),
    much faster: the bodies are laid side by side as one disjoint mesh
    (`disjoint_union`), so every gather and scatter indexes one array instead of a batch
    of them (a batched scatter is 10-20x slower on XLA CPU, measured). Each body keeps its
    own centroid and failure flag: a body that fails is frozen alone.

    Args:
        meshes: a stacked `TetMesh` (leaves with a leading axis `B`), placed where they
            start (each body by itself; they never touch, whatever their positions).
        material: `Material` with scalar leaves, shared.
        num_steps, stiffness_cycle, config, record_every: as for `simulate`.
    """
    _check_steps(num_steps, record_every)
    if meshes.vertices.ndim != 3:
        raise ValueError(f"simulate_bodies takes a stacked batch of meshes (vertices "
                         f"[B, V, 3]), got vertices of shape {meshes.vertices.shape}")
    for n in MATERIAL_BOUNDS:
        if jnp.ndim(getattr(material, n)) != 0:
            raise ValueError(f"simulate_bodies shares one material: material.{n} must be a "
                             f"scalar, got shape {jnp.shape(getattr(material, n))}")
    b, v = meshes.vertices.shape[:2]
    model, state = init(disjoint_union(meshes), material, None, stiffness_cycle, config)
    model = dataclasses.replace(model, segments=b)
    state = dataclasses.replace(state, failed=jnp.zeros((b,), bool))
    out = _rollout(model, state, num_steps, record_every)
    per_body = lambda a: a.reshape((b, v) + a.shape[1:])  # [B V, 3] -> [B, V, 3]
    return out._replace(
        positions=per_body(out.positions[0]), velocities=per_body(out.velocities[0]),
        frames=None if out.frames is None else jnp.moveaxis(
            out.frames[0].reshape((-1, b, v, 3)), 1, 0))


def simulate_population(
    mesh: TetMesh,
    material: Material,
    num_steps: int,
    muscles: Muscles | None = None,
    stiffness_cycle: StiffnessCycle | None = None,
    config: SimConfig = SimConfig(),
    initial_velocity=None,
    record_every: int | None = None,
    num_bodies: int | None = None,
    batch_size: int | None = None,
) -> Rollout:
    """Simulate a population of bodies that share one mesh, the population innermost.

    The same result as `jax.vmap(simulate)` over materials and muscles (tested), laid out so
    that it runs several times faster on a CPU. The population size is taken from the
    material's or the muscles' leading axis (or `num_bodies`).

    Args:
        mesh: the shared (unbatched) TetMesh.
        material: `Material` with leaves `f[P]` (or scalars, shared).
        num_steps: frames to simulate (static).
        muscles: optional `Muscles` with leaves `[P, M]`, pairs `[P, M, 2]` (or unbatched).
        stiffness_cycle, config, initial_velocity, record_every: as in `simulate`.
        batch_size: bodies simulated at once (static); None picks `population_batch`, which
            keeps a batch's state within the L2 cache. The numbers do not depend on it.

    Returns:
        A `Rollout` whose fields have a leading axis `P`.
    """
    _check_steps(num_steps, record_every)
    if num_bodies is None:
        sizes = [jnp.shape(getattr(material, n))[0] for n in MATERIAL_BOUNDS
                 if jnp.ndim(getattr(material, n))]
        if muscles is not None and muscles.pairs.ndim == 3:
            sizes.append(muscles.pairs.shape[0])
        if not sizes:
            raise ValueError("simulate_population: give batched materials or muscles, or "
                             "num_bodies")
        if len(set(sizes)) != 1:
            raise ValueError(f"simulate_population: population sizes disagree: {sizes}")
        num_bodies = sizes[0]
    if muscles is not None:
        _check_muscles(muscles, mesh, batched=muscles.pairs.ndim == 3)
    if batch_size is None:
        batch_size = population_batch(mesh, num_bodies, mesh.vertices.dtype)
    elif not isinstance(batch_size, int | np.integer) or batch_size < 1:
        raise ValueError(f"batch_size must be a positive int or None (automatic), got "
                         f"{batch_size!r}")

    def run(count, material, muscles, initial_velocity):
        model, state = init(mesh, material, muscles, stiffness_cycle, config, initial_velocity,
                            num_bodies=count)
        return _rollout(model, state, num_steps, record_every)

    if batch_size >= num_bodies:
        return run(num_bodies, material, muscles, initial_velocity)
    return _in_batches(run, (material, muscles, initial_velocity), _batched_leaves(
        material, muscles, initial_velocity, num_bodies, mesh.vertices.shape[0]),
        num_bodies, int(batch_size))


# Where the arrays one substep reads and writes (x, v and x before the substep, 3 x V x 3 x P
# floats) outgrow a core's L2 cache (2 MiB here), throughput per tet falls, by 1.5-2x at 4x
# the cache (bench/scaling.py, BENCHMARKS.md '## Scaling'). Larger populations run in batches
# whose state stays under this budget, one after another.
BATCH_STATE_BYTES = 1 << 20


def population_batch(mesh: TetMesh, num_bodies: int, dtype=jnp.float32) -> int:
    """How many bodies of `mesh` `simulate_population` simulates at once: all of them while
    their state fits `BATCH_STATE_BYTES`, else equal batches (a multiple of 8 bodies, the
    CPU's vector width in floats) that do."""
    per_body = 3 * mesh.vertices.shape[0] * 3 * jnp.dtype(dtype).itemsize
    largest = max(8, BATCH_STATE_BYTES // per_body // 8 * 8)
    if num_bodies <= largest:
        return num_bodies
    batches = padded_size(num_bodies, largest) // largest
    return padded_size(padded_size(num_bodies, batches) // batches, 8)


def _batched_leaves(material, muscles, initial_velocity, num_bodies: int, num_vertices: int):
    """Which leaves of `(material, muscles, initial_velocity)` carry the population axis (the
    same reading of shapes as `init`)."""
    mat = Material(*(jnp.ndim(getattr(material, n)) == 1 for n in MATERIAL_BOUNDS))
    mus = None if muscles is None else jax.tree.map(lambda _: muscles.pairs.ndim == 3, muscles)
    iv = None
    if initial_velocity is not None:
        shape = jnp.shape(initial_velocity)
        iv = len(shape) == 3 or (len(shape) == 2 and shape != (num_vertices, 3))
    return mat, mus, iv


def _in_batches(run, inputs, batched, num_bodies: int, batch: int) -> Rollout:
    """`run(batch, *inputs)` over the population in batches of `batch` bodies, one after another
    (`lax.map`): the population is padded with copies of body 0 to whole batches, and the
    padding is cut from the results."""
    total = padded_size(num_bodies, batch)
    num = total // batch

    def split(leaf, is_batched):
        if not is_batched:
            return None
        leaf = pad_with_first(jnp.asarray(leaf), total - num_bodies)
        return leaf.reshape((num, batch) + leaf.shape[1:])

    parts = jax.tree.map(split, inputs, batched)
    shared = jax.tree.map(lambda leaf, b: None if b else leaf, inputs, batched)

    def one(part):
        merged = jax.tree.map(lambda s, q, b: q if b else s, shared, part, batched,
                              is_leaf=lambda a: a is None)
        return run(batch, *merged)

    out = jax.lax.map(one, parts)
    return jax.tree.map(lambda a: a.reshape((total,) + a.shape[2:])[:num_bodies], out)


def simulate(
    mesh: TetMesh,
    material: Material,
    num_steps: int,
    muscles: Muscles | None = None,
    stiffness_cycle: StiffnessCycle | None = None,
    config: SimConfig = SimConfig(),
    initial_velocity=None,
    record_every: int | None = None,
) -> Rollout:
    """Simulate one robot for `num_steps` frames; returns centroids and the final state.

    Pure, jittable, differentiable and vmappable (over meshes of one padded shape, materials,
    muscles). Memory does not grow with `num_steps` beyond the centroids (and `frames` when
    `record_every` is set). `num_steps` and `record_every` are static under `jit`. For a
    population sharing one mesh, `simulate_population` gives the same numbers faster.

    Args:
        mesh: one TetMesh (padded or not), placed where it starts (see
            `mesh.place_on_ground`).
        material: `Material` with scalar leaves.
        num_steps: frames of `config.dt` (static).
        muscles: optional `Muscles` (leaves `[M]`, pairs `[M, 2]`).
        stiffness_cycle: optional `StiffnessCycle`.
        config: `SimConfig`.
        initial_velocity: optional `f[3]` or `f[V, 3]`, m/s.
        record_every: record the positions every this many steps (static), or None.

    Example:
        >>> sim = jax.jit(physics.simulate, static_argnames=("num_steps", "record_every"))
        >>> batch = jax.vmap(sim, in_axes=(None, 0, None))  # over materials
    """
    _check_steps(num_steps, record_every)
    for n in MATERIAL_BOUNDS:
        if jnp.ndim(getattr(material, n)) != 0:
            raise ValueError(f"simulate takes one body: material.{n} must be a scalar, got shape "
                             f"{jnp.shape(getattr(material, n))} (use jax.vmap or "
                             f"simulate_population for a batch)")
    if muscles is not None:
        _check_muscles(muscles, mesh, batched=False)
    if initial_velocity is not None:
        iv = jnp.asarray(initial_velocity)
        if iv.shape not in ((3,), (mesh.vertices.shape[0], 3)):
            raise ValueError(f"initial_velocity has shape {iv.shape}; expected (3,) or "
                             f"({mesh.vertices.shape[0]}, 3)")
    model, state = init(mesh, material, muscles, stiffness_cycle, config, initial_velocity)
    out = _rollout(model, state, num_steps, record_every)
    return jax.tree.map(lambda a: a[0], out)


def volume(mesh: TetMesh, positions=None):
    """Total signed volume of the real tets, m³ (jittable)."""
    x = mesh.vertices if positions is None else positions
    p = x[mesh.tets]
    v = jnp.linalg.det(p[:, 1:] - p[:, :1]) / 6.0
    return jnp.sum(jnp.where(mesh.tet_mask, v, 0.0))
