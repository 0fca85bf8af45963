"""Evolution: the GA (`strategy`, ask/tell), its operators, fitness of a rollout, schedules
and the paper's three schemes.

`SCHEMES` maps each scheme's name to its module's `SCHEME`, a `schemes.Scheme`: the
Config, the generation, the best robot, and what the app and the tests would otherwise
look up by name (populations, evaluations, run-length and mesh fields, plots). A new scheme
is one module plus one entry in the tuple below.
"""

from softjax.coevo import (  # noqa: F401
    developmental,
    fitness,
    gait_material,
    gait_muscle,
    operators,
    schedules,
    schemes,
    strategy,
)

SCHEMES = {module.SCHEME.name: module.SCHEME
           for module in (gait_muscle, gait_material, developmental)}

__all__ = ["SCHEMES", "developmental", "fitness", "gait_material", "gait_muscle", "operators",
           "schedules", "schemes", "strategy"]
