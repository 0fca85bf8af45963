"""The static equilibrium of a body on the ground, solved directly: the reference the solver
is tested against.

`rest_shape` minimises the body's elastic energy (the same neo-Hookean energy the
solver's constraints carry) plus its potential energy in gravity, with the vertices on the
ground held in place (`base="stuck"`, what static friction does to a resting body) or free to
slide along it (`base="sliding"`, the free column of `rho g H / 2E`). It uses no time
stepping, no substeps and no colouring, so it says what the dynamic solver should settle to.
Float64, on the host (SciPy's L-BFGS); for meshes up to a few thousand tets.
"""

from __future__ import annotations

import jax
import jax.numpy as jnp
import numpy as np

from softjax.mesh.tetmesh import TetMesh
from softjax.physics.constraints import energy_density, rest_inverse
from softjax.physics.material import moduli
from softjax.physics.types import Material, SimConfig

__all__ = ["elastic_energy", "rest_shape"]


def elastic_energy(mesh: TetMesh, material: Material, config: SimConfig, positions):
    """The neo-Hookean energy of the real tets at `positions` `[V, 3]`, J."""
    mu, bulk = moduli(material.stretching_stiffness, material.volume_stiffness, config)
    rest = jnp.asarray(mesh.vertices, positions.dtype)
    p0 = rest[mesh.tets]
    vol = jnp.linalg.det(p0[:, 1:] - p0[:, :1]) / 6.0
    dmi = rest_inverse(rest, mesh.tets)
    p = positions[mesh.tets]
    ds = jnp.swapaxes(p[:, 1:] - p[:, :1], 1, 2)
    f = ds @ dmi
    isochoric, volumetric = energy_density(f)
    psi = mu * isochoric + bulk * volumetric
    return jnp.sum(jnp.where(mesh.tet_mask, vol * psi, 0.0))


def rest_shape(mesh: TetMesh, material: Material = Material(), config: SimConfig = SimConfig(),
               base: str = "stuck", fixed=None, tolerance: float = 1e-12) -> np.ndarray:
    """The equilibrium positions `f64[V, 3]` of `mesh` under gravity.

    Args:
        mesh: a body at rest, with its lowest vertices on the ground (z = 0) unless `base`
            is "none".
        material: its (scalar) material; friction and damping play no part.
        config: the density, gravity, moduli and Poisson ratio.
        base: "stuck" (the vertices on the ground are held), "sliding" (they keep z = 0
            only) or "none" (no ground: give `fixed`).
        fixed: optional `bool[V]`, vertices held where they are (a clamp).
        tolerance: L-BFGS's gradient tolerance, relative.

    Raises:
        ValueError: an unknown `base`, or nothing holding the body up.
    """
    from scipy.optimize import minimize

    if base not in ("stuck", "sliding", "none"):
        raise ValueError(f"base must be 'stuck', 'sliding' or 'none', got {base!r}")
    with jax.enable_x64(True):
        x0 = np.asarray(mesh.vertices, np.float64)
        real = np.asarray(mesh.vertex_mask)
        held = np.zeros(len(x0), bool) if fixed is None else np.asarray(fixed, bool)
        ground = real & (np.abs(x0[:, 2]) < 1e-9) & (base != "none")
        if not (ground.any() or held.any()):
            raise ValueError("rest_shape needs a body resting on the ground (some vertex at "
                             "z = 0; mesh.place_on_ground) or fixed vertices")
        free = np.stack([real & ~ground & ~held] * 3, 1)
        if base == "sliding":
            free[:, :2] |= (ground & ~held)[:, None]
        p = x0[mesh.tets]
        vol = np.linalg.det(p[:, 1:] - p[:, :1]) / 6.0 * np.asarray(mesh.tet_mask)
        mass = np.zeros(len(x0))
        np.add.at(mass, np.asarray(mesh.tets), np.repeat(config.density * vol[:, None] / 4, 4, 1))
        m64 = jax.tree.map(lambda a: jnp.asarray(a), mesh)
        idx = np.flatnonzero(free.ravel())
        scale = float(config.density * config.gravity * np.ptp(x0[:, 2]) * vol.sum())

        def energy(u):
            x = jnp.asarray(x0).ravel().at[idx].set(u).reshape(x0.shape)
            e = elastic_energy(m64, material, config, x) + config.gravity * jnp.sum(mass * x[:, 2])
            return e / scale

        fg = jax.jit(jax.value_and_grad(energy))
        res = minimize(lambda u: tuple(np.asarray(a, np.float64) for a in fg(u)),
                       x0.ravel()[idx], jac=True, method="L-BFGS-B",
                       options=dict(maxiter=20000, gtol=tolerance, ftol=1e-15))
        x = x0.ravel().copy()
        x[idx] = res.x
        return x.reshape(x0.shape)
