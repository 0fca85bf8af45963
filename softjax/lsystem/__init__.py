"""The face-encoding L-system: genomes, their text form and GA operators, and growth.

`grow` is the jittable growth (vmap it over genomes, module `softjax.lsystem.growth`),
`grow_reference` the plain-Python reference it is tested against; see
`softjax.lsystem.reference` for the semantics chosen where the spec leaves a choice open, and
`softjax.lsystem.spec` for what the two share (`Capacity`, `Grown`, the constants).
"""

from softjax.lsystem.genome import (  # noqa: F401
    DIVIDE,
    GROW,
    RELABEL,
    SEED,
    TABLE2,
    check_genome,
    crossover,
    edit_distance,
    mutate,
    parse,
    random_genome,
    to_text,
)
from softjax.lsystem.growth import grow, trajectory  # noqa: F401
from softjax.lsystem.reference import grow_reference  # noqa: F401
from softjax.lsystem.spec import Capacity, Grown  # noqa: F401

__all__ = sorted(n for n, v in dict(globals()).items()
                 if not n.startswith("_") and getattr(v, "__module__", "").startswith("softjax")
                 or n.isupper() and not n.startswith("_"))
