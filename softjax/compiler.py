"""`jax.jit` with the XLA options the solver runs fastest under.

XLA's CPU backend hands small reductions (a dot product over the 3 coordinates of a
constraint's vertices, the einsum of the volume constraint's denominator) to its YNN
library as separate calls. Inside the solver's colour loops there are 22 of them a substep,
each on a few kilobytes, and their call overhead outweighs the arithmetic: the standard
scene runs faster with them off and gives the same positions to float rounding
(`python -m bench.compiler` measures both). Writing
the sums out by hand removes the calls too, but was slower than XLA's own reduction
emitter: so the option it is.

`jit` passes `CPU_OPTIONS` as `compiler_options` when the default backend is the CPU, and
nothing elsewhere. It decides at the first call, not at import, so importing softjax never
starts a backend (`jax.distributed.initialize` must come first on a cluster).

So that a plain `jax.jit` of user code gets the same speed (BENCHMARKS.md, "The path a user
writes"), `import softjax` also adds
the option to `XLA_FLAGS` (`set_xla_flags`) when no JAX backend has started yet, which XLA
reads when it starts one: for the whole process, so other CPU code in it runs without YNN
fusions too. `SOFTJAX_XLA_FLAGS=0` leaves `XLA_FLAGS` alone; a backend started before
`import softjax` keeps its flags, and then only `softjax.compiler.jit` (or
`compiler_options=softjax.compiler.options()`) applies the option.
"""

from __future__ import annotations

import contextlib
import functools
import threading

import jax

__all__ = ["CPU_OPTIONS", "CompileCount", "count_compiles", "jit", "options", "set_xla_flags"]

CPU_OPTIONS = {"xla_cpu_experimental_ynn_fusion_type": ""}
"""XLA debug options for the CPU backend: no YNN fusions (module docstring)."""


def set_xla_flags() -> bool:
    """Add `CPU_OPTIONS` to the `XLA_FLAGS` environment variable if no JAX backend has started
    and neither the user (by naming the flag) nor `SOFTJAX_XLA_FLAGS=0` decided otherwise.

    Returns:
        Whether the flags were added by this call.
    """
    import os

    from jax._src import xla_bridge

    if os.environ.get("SOFTJAX_XLA_FLAGS", "1") == "0" or xla_bridge.backends_are_initialized():
        return False
    flags = os.environ.get("XLA_FLAGS", "")
    added = [f"--{k}={v}" for k, v in CPU_OPTIONS.items() if f"--{k}" not in flags]
    if not added:
        return False
    os.environ["XLA_FLAGS"] = " ".join([flags, *added]).strip()
    return True


def options() -> dict:
    """The compiler options for the default backend: `CPU_OPTIONS` on a CPU, else `{}`."""
    return dict(CPU_OPTIONS) if jax.default_backend() == "cpu" else {}


class _LazyJit:
    """`jax.jit(fun, **kwargs)` built at the first use, with `options()` added.

    JAX takes compiler options on a top-level jit only; called inside another jit (whose
    own options then apply), the same function runs as a plain `jax.jit`."""

    def __init__(self, fun, kwargs):
        self._fun, self._kwargs = fun, kwargs
        self._given = kwargs.pop("compiler_options", None) or {}
        self._jitted = None
        self._nested = jax.jit(fun, **kwargs)
        self._lock = threading.Lock()
        functools.update_wrapper(self, fun)

    def _get(self):
        if self._jitted is None:
            with self._lock:
                if self._jitted is None:
                    opts = {**options(), **self._given}
                    self._jitted = jax.jit(self._fun, compiler_options=opts or None,
                                           **self._kwargs)
        return self._jitted

    def __call__(self, *args, **kwargs):
        try:
            return self._get()(*args, **kwargs)
        except ValueError as e:  # staged into an enclosing jit: its options apply
            if "can only be passed to top-level" not in str(e):
                raise
            return self._nested(*args, **kwargs)

    def __getattr__(self, name):  # lower, trace, eval_shape, clear_cache, ...
        if name.startswith("__"):
            raise AttributeError(name)
        return getattr(self._get(), name)


def jit(fun=None, **kwargs):
    """`jax.jit(fun, **kwargs)` with `options()` as its compiler options (merged under any
    `compiler_options` given). Usable as `jit(f, static_argnames=...)` or as a decorator
    `@functools.partial(jit, static_argnames=...)`."""
    if fun is None:
        return functools.partial(jit, **kwargs)
    return _LazyJit(fun, dict(kwargs))


_BACKEND_COMPILE = "/jax/core/compile/backend_compile_duration"


class CompileCount:
    """How many XLA compilations `count_compiles` saw (`count`), and their seconds."""

    def __init__(self):
        self.count = 0
        self.seconds = 0.0

    def __repr__(self):
        return f"CompileCount(count={self.count}, seconds={self.seconds:.2f})"


@contextlib.contextmanager
def count_compiles():
    """Count the XLA compilations inside the block, from JAX's own monitoring events: every
    backend compile of the process (a cache hit of a jitted function compiles nothing; a
    persistent-cache hit does not count either).

        with compiler.count_compiles() as compiled:
            generation(state)
        assert compiled.count == 0
    """
    counter = CompileCount()

    def listen(event, duration, **_):
        if event == _BACKEND_COMPILE:
            counter.count += 1
            counter.seconds += duration

    jax.monitoring.register_event_duration_secs_listener(listen)
    try:
        yield counter
    finally:
        jax.monitoring.unregister_event_duration_listener(listen)
