"""Populations spread over devices with JAX's own machinery (`jax.sharding` + `shard_map`).

A population's rollouts are independent, so the natural split is along the population axis:
each device simulates `ceil(P / D)` members with the ordinary single-device code, and the
results are gathered back. `map_population(fn, *args)` does that for any `fn` whose
arguments and results all carry the population on their leading axis:

* one device (the default on a laptop): `fn(*args)`, nothing else happens;
* `D > 1` devices: the population is padded to a multiple of `D` with copies of member 0,
  split over a one-axis `jax.sharding.Mesh` ("population") by `jax.shard_map`, and the
  padding is cut off again before anything is returned, so padded members can never be
  selected, counted or win.

Which devices are used is a process-wide setting (`use_devices`), read at trace time:
all of `jax.devices()` unless told otherwise, so on a multi-GPU host or a multi-host run
(after `jax.distributed.initialize()`, see `initialize_distributed`) the schemes spread
their populations with no change to their code. The per-member arithmetic is the same on
any number of devices; only the batch each device sees changes size, which on XLA CPU gives
bitwise-equal results (tested with two forced host devices).
"""

from __future__ import annotations

import logging
import os

import jax
import jax.numpy as jnp
import numpy as np
from jax.sharding import Mesh, NamedSharding, PartitionSpec

from softjax.physics.rollout import pad_with_first, padded_size

__all__ = ["AXIS", "use_devices", "population_devices", "population_mesh", "map_population",
           "replicate", "shard_population", "initialize_distributed"]

AXIS = "population"

log = logging.getLogger(__name__)

_SETTINGS: dict = {"devices": None}  # None: all of jax.devices()


def use_devices(devices=None) -> list:
    """Choose the devices populations are spread over (process-wide). The choice is read
    when a generation is traced, so a change clears JAX's compilation caches.

    Args:
        devices: None for all of `jax.devices()`, an int `n` for the first `n` of them, or
            a list of `jax.Device`s.

    Returns:
        The devices now in use.

    Raises:
        ValueError: `n` is not in `1 .. len(jax.devices())`, or the list is empty.
    """
    available = jax.devices()
    if devices is None:
        chosen = None
    elif isinstance(devices, int | np.integer) and not isinstance(devices, bool):
        if not 1 <= devices <= len(available):
            raise ValueError(f"devices={devices} but {len(available)} device(s) are present "
                             f"({available[0].platform}); expected 1..{len(available)} or "
                             f"None for all")
        chosen = list(available[:devices])
    else:
        chosen = list(devices)
        if not chosen:
            raise ValueError("devices=[] holds no device; expected None, an int or devices")
    if chosen != _SETTINGS["devices"]:
        _SETTINGS["devices"] = chosen
        jax.clear_caches()  # compiled generations baked the previous choice in
    return population_devices()


def population_devices() -> list:
    """The devices a population is spread over (see `use_devices`)."""
    chosen = _SETTINGS["devices"]
    return list(jax.devices()) if chosen is None else list(chosen)


def population_mesh() -> Mesh:
    """A one-axis device mesh, axis name `AXIS`, over `population_devices()`."""
    return Mesh(np.array(population_devices()), (AXIS,))


def _leading(tree) -> int:
    sizes = {np.shape(x)[0] if np.ndim(x) else None for x in jax.tree.leaves(tree)}
    if len(sizes) != 1 or None in sizes:
        raise ValueError(f"map_population needs every argument to carry the population on "
                         f"its leading axis, one size for all; got leading sizes {sizes}")
    return sizes.pop()


def map_population(fn, *args):
    """`fn(*args)`, with the population (leading axis of every leaf of `args` and of the
    result) spread over `population_devices()` when there are more than one.

    `fn` must treat members independently (a member's result may not depend on the
    others), as every rollout does. Works inside and outside `jit`.
    """
    devices = population_devices()
    if len(devices) == 1:
        return fn(*args)
    size = _leading(args)
    total = padded_size(size, len(devices))
    padded = jax.tree.map(lambda x: pad_with_first(jnp.asarray(x), total - size), args)
    spec = PartitionSpec(AXIS)
    mapped = jax.shard_map(fn, mesh=population_mesh(), in_specs=spec, out_specs=spec,
                           check_vma=False)
    out = jax.tree.map(lambda x: x[:size], mapped(*padded))
    # Gathered onto every device: the results of a population are small, and replicated
    # they are whole on every host of a multi-host run (selection, metrics, checkpoints).
    replicated = NamedSharding(population_mesh(), PartitionSpec())
    return jax.lax.with_sharding_constraint(out, replicated)


def replicate(tree):
    """`tree`'s arrays placed whole on every one of `population_devices()` (unchanged on one
    device): the layout a generation's state comes back in when its population is spread
    over several, so that the first generation is compiled for the same input layout as the
    later ones (an initial or restored state otherwise lies on one device, and the second
    generation compiled again)."""
    if len(population_devices()) == 1:
        return tree
    replicated = NamedSharding(population_mesh(), PartitionSpec())
    return jax.tree.map(lambda x: jax.device_put(x, replicated), tree)


def shard_population(tree):
    """Place `tree`'s arrays (population on the leading axis, a multiple of the device
    count) split over `population_devices()`; e.g. a state to checkpoint or restore as
    sharded arrays."""
    sharding = NamedSharding(population_mesh(), PartitionSpec(AXIS))
    return jax.tree.map(lambda x: jax.device_put(x, sharding), tree)


def initialize_distributed(coordinator_address: str | None = None,
                           num_processes: int | None = None,
                           process_id: int | None = None) -> None:
    """Join a multi-host run: `jax.distributed.initialize` (arguments None: detected from
    the cluster environment, e.g. SLURM's variables). Call before any other JAX work; then
    `jax.devices()` lists every host's devices and populations spread over all of them."""
    jax.distributed.initialize(coordinator_address=coordinator_address,
                               num_processes=num_processes, process_id=process_id)
    log.info("jax.distributed: process %d of %d, %d local / %d global devices (host %s)",
             jax.process_index(), jax.process_count(), jax.local_device_count(),
             jax.device_count(), os.uname().nodename)
