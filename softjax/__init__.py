"""softjax: growing and evolving soft robots (Rieffel et al., Artificial Life 2014) in JAX.

Tetrahedral soft bodies simulated by a pure-functional XPBD solver that is jit-compiled
and vmapped over whole populations, and the paper's three co-design schemes on top. The
three things most users do are at the top level:

* `softjax.simulate(mesh, material, num_steps, muscles=..., config=...)`: one robot
  (`physics.simulate`; `jax.vmap` it over materials or muscles for a population);
* `softjax.grow(genome, iterations)`: a body grown by the face-encoding L-system
  (`lsystem.grow`);
* `softjax.evolve(scheme, key, config=None)`: a scheme's whole run, `(state, history)`
  (`coevo.SCHEMES[scheme].run`).

Example:
    >>> import jax, softjax
    >>> from softjax import mesh, physics
    >>> body = mesh.caterpillar("low")
    >>> rollout = softjax.simulate(body, physics.Material(), 10)
    >>> grown = softjax.grow(softjax.lsystem.TABLE2, 3)
    >>> config = softjax.coevo.SCHEMES["gait_muscle"].Config(population=8, generations_each=3,
    ...                                                      switch_every=2, steps=150)
    >>> state, history = softjax.evolve("gait_muscle", jax.random.key(0), config,
    ...                                 num_generations=2)
    >>> len(history)
    2

The sub-packages: `softjax.mesh` (meshes, muscles, colouring, STL), `softjax.physics` (the
simulator and its presets), `softjax.lsystem` (growth into padded buffers),
`softjax.coevo` (the GA, fitness and the schemes), `softjax.gradient` (gradient refinement of
what evolution finds), `softjax.sharding` and `softjax.compiler` (populations over devices,
the jit used inside), `softjax.viz` (the interactive viewer). They load on first use, so
importing the package itself is cheap. The app is `python -m experiments.main` (README.md).
"""

import importlib
from importlib import metadata

from softjax import compiler as _compiler

# The solver's fast XLA CPU option for every jit of the process, a plain `jax.jit` included,
# when no backend has started yet (`softjax.compiler`; SOFTJAX_XLA_FLAGS=0 turns it off).
_compiler.set_xla_flags()

try:
    __version__ = metadata.version("softjax")
except metadata.PackageNotFoundError:  # a source tree that was not pip-installed
    __version__ = "0+unknown"

_SUBMODULES = ("coevo", "compiler", "gradient", "lsystem", "mesh", "physics", "sharding",
               "viz")

__all__ = ["__version__", "evolve", "grow", "simulate", *_SUBMODULES]


def simulate(*args, **kwargs):
    """`softjax.physics.simulate`: one robot for `num_steps` frames (its docstring)."""
    from softjax import physics

    return physics.simulate(*args, **kwargs)


def grow(*args, **kwargs):
    """`softjax.lsystem.grow`: a body grown from one tetrahedron by a genome (its
    docstring)."""
    from softjax import lsystem

    return lsystem.grow(*args, **kwargs)


def evolve(scheme: str, key, config=None, num_generations: int | None = None):
    """Run scheme `scheme` ("gait_muscle", "gait_material" or "developmental") from
    `key` with `config` (default: the scheme's `Config()`, the paper's sizes) for its
    configured generations (or `num_generations`); returns `(state, history)`, the final
    GA state and every generation's metrics.

    Raises:
        ValueError: an unknown scheme, or a config of another scheme.
    """
    from softjax.coevo import SCHEMES

    if scheme not in SCHEMES:
        raise ValueError(f"unknown scheme {scheme!r}; expected one of {sorted(SCHEMES)}")
    entry = SCHEMES[scheme]
    config = entry.Config() if config is None else config
    if not isinstance(config, entry.Config):
        raise ValueError(f"evolve({scheme!r}) takes a {entry.Config.__module__}.Config, got "
                         f"{type(config).__module__}.{type(config).__name__}")
    return entry.run(key, config, num_generations)


def __getattr__(name: str):
    if name in _SUBMODULES:
        module = importlib.import_module(f"softjax.{name}")
        globals()[name] = module
        return module
    raise AttributeError(f"module 'softjax' has no attribute {name!r}")


def __dir__():
    return sorted(set(globals()) | set(_SUBMODULES))
