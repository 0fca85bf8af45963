"""Evolution: GA operators, fitness of a rollout, schedules and the paper's three schemes.

`SCHEMES` maps each scheme's name to a `schemes.Scheme` entry (`Config`, `init`,
`make_generation`, `run_generation`, `best`, `num_generations`, `run`); the Hydra app and
the tests both read it, so a new scheme is one entry.
"""

from softjax.coevo import (  # noqa: F401
    developmental,
    fitness,
    gait_material,
    gait_muscle,
    operators,
    schedules,
    schemes,
)


def _entry(name, module):
    return schemes.Scheme(name=name, Config=module.Config, init=module.init,
                          make_generation=module.make_generation,
                          run_generation=module.run_generation, best=module.best,
                          num_generations=module.num_generations)


SCHEMES = {
    "gait_muscle": _entry("gait_muscle", gait_muscle),
    "gait_material": _entry("gait_material", gait_material),
    "developmental": _entry("developmental", developmental),
}

__all__ = ["SCHEMES", "developmental", "fitness", "gait_material", "gait_muscle", "operators",
           "schedules", "schemes"]
