"""Schedules over a run: mesh resolution (gait-material) and growth iterations (developmental).

Resolution scaling (Rieffel et al. 2014, section 4.2): "All of the non-static runs ...
began on the low mesh ... a mesh switch count of one ... changed from the low mesh to their
end mesh. Runs listed with a mesh switch count greater than one ran on an intermediate
mesh(es) before reaching their end mesh ... Resolution changes occurred every 30
generations." The paper does not say which intermediate meshes; here they are picked
evenly (rounded) from `RESOLUTIONS` between "low" and the end mesh, so Med with 2 switches
is low -> medlow -> med and Max with 4 is every resolution in order.

Iteration scaling (section 5.5, suggested there as future work): the number of growth
iterations rises linearly from a start to the end count over the run.
"""

from __future__ import annotations

import dataclasses

import jax.numpy as jnp
import numpy as np

__all__ = ["RESOLUTIONS", "ResolutionSchedule", "SWITCH_COUNTS", "iterations_at",
           "resolution_stages"]

RESOLUTIONS = ("low", "medlow", "med", "high", "max")  # == softjax.mesh.RESOLUTIONS
SWITCH_COUNTS = (0, 1, 2, 4)  # the paper's Table 1


def resolution_stages(end: str, num_switches: int, start: str = "low") -> tuple[str, ...]:
    """The resolutions a run visits, in order: `num_switches + 1` of them.

    With no switch the run stays on `end`; otherwise it starts on `start` and ends on
    `end`, the intermediate meshes picked evenly from `RESOLUTIONS` between them.

    Raises:
        ValueError: unknown resolution, a negative switch count, or more switches than
            distinct resolutions between `start` and `end`.
    """
    for name, value in (("end", end), ("start", start)):
        if value not in RESOLUTIONS:
            raise ValueError(f"{name} must be one of {RESOLUTIONS}, got {value!r}")
    if not isinstance(num_switches, int) or num_switches < 0:
        raise ValueError(f"num_switches must be a non-negative int, got {num_switches!r}")
    if num_switches == 0:
        return (end,)
    lo, hi = RESOLUTIONS.index(start), RESOLUTIONS.index(end)
    if hi - lo < num_switches:
        fixes = [f"at most {hi - lo} switches" if hi > lo else "no switch"]
        if lo + num_switches < len(RESOLUTIONS):
            fixes.insert(0, f"an end resolution of {RESOLUTIONS[lo + num_switches]!r} or finer")
        raise ValueError(
            f"num_switches={num_switches} needs {num_switches + 1} distinct resolutions "
            f"from {start!r} to the end resolution {end!r}, which offers "
            f"{max(hi - lo + 1, 0)}; use {' or '.join(fixes)} (resolutions, coarse to fine: "
            f"{', '.join(RESOLUTIONS)})"
        )
    picks = np.round(np.linspace(lo, hi, num_switches + 1)).astype(int)
    return tuple(RESOLUTIONS[i] for i in picks)


@dataclasses.dataclass(frozen=True)
class ResolutionSchedule:
    """Stage `s` (resolution `stages[s]`) runs from generation `s * every` on; the last
    stage runs to the end."""

    stages: tuple[str, ...]
    every: int = 30

    def __post_init__(self):
        if not self.stages or any(s not in RESOLUTIONS for s in self.stages):
            raise ValueError(f"stages must be a non-empty tuple from {RESOLUTIONS}, "
                             f"got {self.stages!r}")
        if not isinstance(self.every, int) or self.every < 1:
            raise ValueError(f"every must be a positive int (generations), got {self.every!r}")

    @classmethod
    def create(cls, end: str, num_switches: int, every: int = 30, start: str = "low"):
        return cls(resolution_stages(end, num_switches, start), every)

    def stage_at(self, generation: int) -> int:
        """Index into `stages` of the resolution used at `generation` (host int)."""
        return min(int(generation) // self.every, len(self.stages) - 1)

    def resolution_at(self, generation: int) -> str:
        return self.stages[self.stage_at(generation)]

    @property
    def switch_generations(self) -> tuple[int, ...]:
        """The generations at which the resolution changes."""
        return tuple(self.every * s for s in range(1, len(self.stages)))


def iterations_at(generation, start: int, end: int, generations: int):
    """Growth iterations at `generation`: linear from `start` (generation 0) to `end` (the
    last generation, `generations - 1`), rounded down; traceable.

    Raises:
        ValueError: `start` or `end` below 1, `start > end`, or `generations < 1`.
    """
    if not 1 <= start <= end:
        raise ValueError(f"need 1 <= start <= end iterations, got start={start}, end={end}")
    if generations < 1:
        raise ValueError(f"generations must be positive, got {generations}")
    span = max(generations - 1, 1)
    g = jnp.clip(jnp.asarray(generation, jnp.int32), 0, span)
    return (start + (end - start) * g // span).astype(jnp.int32)
