"""The jittable growth against the plain reference, on the paper's Table 2 (quick checks)."""

import jax
import numpy as np
import pytest

from softjax import lsystem
from softjax.mesh import signed_volumes


def test_table2_round_trips_through_text():
    text = lsystem.format(lsystem.TABLE2)
    assert "A -> grow {DBF}" in text and "F -> divide [DDDG]" in text
    np.testing.assert_array_equal(lsystem.parse(text), lsystem.TABLE2)
    with pytest.raises(ValueError, match="line"):
        lsystem.parse(text.replace("grow {DBF}", "grow [DBF]"))


@pytest.mark.parametrize("iterations", [0, 1, 3, 6])
def test_jit_growth_equals_reference_on_table2(iterations):
    capacity = lsystem.Capacity(256)
    fast = lsystem.grow(lsystem.TABLE2, iterations, capacity)
    slow = lsystem.grow_reference(lsystem.TABLE2, iterations, capacity)
    tm, sm = np.asarray(fast.mesh.tet_mask), np.asarray(slow.mesh.tet_mask)
    assert tm.sum() == sm.sum()
    np.testing.assert_array_equal(np.asarray(fast.mesh.tets)[tm], np.asarray(slow.mesh.tets)[sm])
    vm = np.asarray(fast.mesh.vertex_mask)
    np.testing.assert_allclose(np.asarray(fast.mesh.vertices)[vm],
                               np.asarray(slow.mesh.vertices)[np.asarray(slow.mesh.vertex_mask)],
                               atol=1e-5)
    assert bool(fast.overflowed) == bool(slow.overflowed)
    # a valid body: positive volumes, resting on the ground
    x = np.asarray(fast.mesh.vertices)
    assert signed_volumes(x, np.asarray(fast.mesh.tets)[tm]).min() > 0
    assert abs(x[vm, 2].min()) < 1e-6


def test_tiny_capacity_overflows_without_writing_out_of_bounds():
    grown = jax.jit(lsystem.grow, static_argnums=2)(lsystem.TABLE2, 8, lsystem.Capacity(16))
    assert bool(grown.overflowed)
    assert int(grown.mesh.num_tets) <= 16
    assert grown.mesh.tets.shape[0] == 16
