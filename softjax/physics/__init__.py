"""XPBD simulation of tetrahedral soft bodies: pure functions, jit-compiled and vmappable.

A continuum material (compressible neo-Hookean constraints per tet, each zero at rest)
integrated with XPBD (Macklin, Müller, Chentanez 2016) in small substeps (Macklin et al.
2019), projected by graph-coloured Gauss-Seidel, with each body's deformation damped once a
frame. One module per stage, in the style of MJX's `_src`:

* `types`: the pytrees (`Material`, `Muscles`, `StiffnessCycle`, `SimConfig`, `Model`,
  `SimState`, `Rollout`);
* `material`: the paper's unit-less stiffnesses to moduli;
* `constraints`: the neo-Hookean tet constraints and their 2 x 2 XPBD step;
* `solver`: `step`, and the Gauss-Seidel passes (Jacobi for rows a colouring missed);
* `contact`: the ground with Coulomb friction, and hanging-node ties;
* `actuation`: muscles' square waves (contractile or force muscles) and the stiffness cycle;
* `presets`: the measured settings `GAIT` and `GROWN`;
* `model`: `init` (the `Model` and `SimState` of bodies sharing a mesh, with the solver
  resolved for it), `centroid`, `volume`;
* `rollout`: `simulate`, `simulate_population` (in cache-sized batches: `population_batch`),
  `simulate_bodies`;
* `packing`: `disjoint_union` and `pack_bodies` (different bodies as one mesh, at the cost of
  their real tets: `packed_size`);
* `bodies`: per-body sums over a disjoint mesh, in equal blocks or packed.

The physics and its parameter mapping are written down in `docs/physics.md`.
"""

from softjax.physics import presets
from softjax.physics.actuation import smooth_square_wave, square_wave
from softjax.physics.material import moduli, young_modulus
from softjax.physics.model import centroid, init, volume
from softjax.physics.packing import disjoint_union, pack_bodies, packed_size
from softjax.physics.rollout import simulate, simulate_bodies, simulate_population
from softjax.physics.solver import step
from softjax.physics.types import (
    MATERIAL_BOUNDS,
    MUSCLE_MODELS,
    SOLVERS,
    Material,
    Model,
    Muscles,
    Rollout,
    SimConfig,
    SimState,
    StiffnessCycle,
)

__all__ = [
    "MATERIAL_BOUNDS", "MUSCLE_MODELS", "SOLVERS", "Material", "Model", "Muscles", "Rollout",
    "SimConfig", "SimState", "StiffnessCycle", "centroid", "disjoint_union", "init", "moduli",
    "pack_bodies", "packed_size", "presets", "simulate", "simulate_bodies",
    "simulate_population", "smooth_square_wave", "square_wave", "step", "volume",
    "young_modulus",
]
