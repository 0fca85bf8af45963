"""Named simulator settings, each measured (docs/physics.md, "Presets").

* `GAIT`: the gait schemes' (`gait_muscle`, `gait_material`): contractile muscles, smoothed
  square waves, a material viscosity, 32 substeps.
* `GROWN`: the developmental scheme's: grown bodies under the stiffness cycle, 24 substeps,
  a stronger viscosity, and a tet turned inside out fails the body.

`SimConfig()` itself is the contractile model at `GAIT`'s strength with no viscosity and
hard wave edges, at 24 substeps: the setting the static tests (sag, free fall, friction)
check; a rollout with muscles should start from `GAIT`.
"""

from __future__ import annotations

from softjax.physics.types import SimConfig

GAIT = SimConfig(substeps=32, viscosity=0.5, smooth_wave=True)
"""The gait schemes' settings: a firing muscle shortens the tissue within 2.5 cm of its segment
by 30 % (tapering to nothing at 5 cm), its square wave rising and falling over a few steps;
a material viscosity of 0.5 m²/s; 32 substeps (docs/physics.md, "Presets")."""

GROWN = SimConfig(fail_on_inversion=True, viscosity=1.0)
"""The developmental scheme's settings: `SimConfig()`'s 24 substeps, a material viscosity of
1 m²/s (each stiffness step otherwise sets a grown body rocking), and a body with a tet turned
inside out failed (docs/physics.md, "Presets")."""

__all__ = ["GAIT", "GROWN"]
