"""softjax: growing and evolving soft robots (Rieffel et al., Artificial Life 2014) in JAX.

Tetrahedral soft bodies simulated by a pure-functional XPBD solver that is jit-compiled
and vmapped over whole populations, and the paper's three co-design schemes on top:

* `softjax.mesh`: tetrahedral meshes (the caterpillar, boxes), muscles, colouring, STL;
* `softjax.physics`: the simulator (`physics.simulate`, `SimConfig`, `Material`, ...);
* `softjax.lsystem`: the face-encoding L-system that grows bodies into padded buffers;
* `softjax.coevo`: the schemes (`coevo.SCHEMES`: gait_muscle, gait_material,
  developmental), their GA operators and fitness;
* `softjax.gradient`: gradient refinement of what evolution finds;
* `softjax.sharding`, `softjax.compiler`: populations over devices, the jit used inside;
* `softjax.viz`: the interactive viewer of a rollout.

Sub-packages load on first use (`import softjax; softjax.physics.simulate`), so importing
the package itself is cheap. The app is `python -m experiments.main` (README.md).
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

__all__ = ["__version__", *_SUBMODULES]


def __getattr__(name: str):
    if name in _SUBMODULES:
        module = importlib.import_module(f"softjax.{name}")
        globals()[name] = module
        return module
    raise AttributeError(f"module 'softjax' has no attribute {name!r}")


def __dir__():
    return sorted(set(globals()) | set(_SUBMODULES))
