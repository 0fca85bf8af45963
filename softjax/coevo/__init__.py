"""Evolution: GA operators, fitness of a rollout, and the paper's three co-design schemes."""

from softjax.coevo import fitness, operators  # noqa: F401
