"""A run's progress display: a tqdm bar on a terminal, else one log line per generation.

Both show the generation, the best fitness, evaluations per second and the ETA;
`experiments.runner.evolve` feeds it each generation's metrics row.
"""

from __future__ import annotations

import logging
import sys
import time

from experiments.outputs import fmt_fitness

__all__ = ["Progress"]

log = logging.getLogger("experiments")


class Progress:
    """A tqdm bar on a terminal, else one log line per generation.

    Both show the generation, best fitness, evaluations per second and the ETA (from the
    generations after the first, which includes compilation).
    """

    def __init__(self, total: int, initial: int, label: str, bar: bool | None):
        self.total, self.initial, self.label = total, initial, label
        self.use_bar = sys.stderr.isatty() if bar is None else bool(bar)
        self.started = time.perf_counter()
        self.first_done = None
        self.bar = None
        if self.use_bar:
            from tqdm import tqdm

            self.bar = tqdm(total=total, initial=initial, desc=label or "generations",
                            unit="gen", file=sys.stderr, dynamic_ncols=True)

    def update(self, row: dict) -> None:
        done = row["generation"]  # counted from 1
        now = time.perf_counter()
        if self.first_done is None:
            self.first_done = (done, now)
        best = fmt_fitness(row.get("best"))
        rate = row.get("evals_per_second")
        if self.bar is not None:
            self.bar.set_postfix_str(f"best {best} m, {rate or 0:.1f} evals/s", refresh=False)
            self.bar.update(1)
            return
        eta = "?"
        first_gen, first_time = self.first_done
        if done > first_gen:
            per_gen = (now - first_time) / (done - first_gen)
            eta = _duration(per_gen * (self.total - done))
        log.info("%sgeneration %d/%d  best %s m  mean %s m  %.1f evals/s  eta %s",
                 f"[{self.label}] " if self.label else "", done, self.total, best,
                 fmt_fitness(row.get("mean")), rate or 0.0, eta)

    def close(self) -> None:
        if self.bar is not None:
            self.bar.close()


def _duration(seconds: float) -> str:
    seconds = int(round(seconds))
    return f"{seconds // 3600:d}:{seconds // 60 % 60:02d}:{seconds % 60:02d}"
