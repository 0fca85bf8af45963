"""How values are stored as bits of the `i32` heap: a face slot's packed info (label,
rotation, exposed) and float32 positions as their bit patterns.

The heap holds only integers, so that one scatter a step writes everything (see
`softjax.lsystem.growth.heap`).
"""

from __future__ import annotations

import jax
import jax.numpy as jnp

__all__ = ["_EXPOSED", "_ROT_SHIFT", "_bits", "_exposed", "_floats", "_label", "_pack", "_rot"]


# A face slot's packed info: label (bits 0-7), rotation (bits 8-9), exposed (bit 10). The
# rotation says which vertex is the face's `a`: its (a, b, c) is TET_FACES[k] rotated by it.
_ROT_SHIFT, _EXPOSED = 8, 1 << 10


def _pack(label, rot, exposed):
    return label | (rot << _ROT_SHIFT) | jnp.where(exposed, _EXPOSED, 0)


def _label(info):
    return info & 0xFF


def _rot(info):
    return (info >> _ROT_SHIFT) & 3


def _exposed(info):
    return (info & _EXPOSED) != 0


def _bits(x):
    return jax.lax.bitcast_convert_type(x.astype(jnp.float32), jnp.int32)


def _floats(x):
    return jax.lax.bitcast_convert_type(x, jnp.float32)
