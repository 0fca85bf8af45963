"""The static tables of a divide: the local points its children are made of, and where each
sub-face of the divided tet lands; and `_BIG`, the "none" of the growth's integer searches.

Built once with NumPy at import from `TET_EDGES` and `TET_FACES` alone, so that a step only
indexes them (with traced indices) instead of deriving them in every trace.
"""

from __future__ import annotations

import numpy as np

from softjax.mesh.tetmesh import TET_EDGES, TET_FACES

__all__ = ["_BIG", "_CHILDREN", "_DIAGONAL_ENDS", "_MID", "_SUB_CHILD", "_SUB_ROT", "_SUB_SLOT"]


# Local points of a divide: the parent's vertices 0..3, then the midpoints of its edges in
# TET_EDGES order (4 = m01, 5 = m02, 6 = m03, 7 = m12, 8 = m13, 9 = m23).
_MID = np.zeros((4, 4), dtype=np.int32)
for _e, (_i, _j) in enumerate(TET_EDGES):
    _MID[_i, _j] = _MID[_j, _i] = 4 + _e

# Children of a divide for each cut diagonal d (0: m01-m23, 1: m02-m13, 2: m03-m12): the
# corners at vertices 0..3, then the four octahedron pieces around the diagonal, each
# positively oriented (checked on the unit tet; orientation is affine invariant).
_CHILDREN = np.array(
    [
        [[0, 4, 5, 6], [4, 1, 7, 8], [5, 7, 2, 9], [6, 8, 9, 3],
         [4, 9, 5, 6], [4, 9, 6, 8], [4, 9, 8, 7], [4, 9, 7, 5]],
        [[0, 4, 5, 6], [4, 1, 7, 8], [5, 7, 2, 9], [6, 8, 9, 3],
         [5, 8, 6, 4], [5, 8, 9, 6], [5, 8, 7, 9], [5, 8, 4, 7]],
        [[0, 4, 5, 6], [4, 1, 7, 8], [5, 7, 2, 9], [6, 8, 9, 3],
         [6, 7, 4, 5], [6, 7, 5, 9], [6, 7, 9, 8], [6, 7, 8, 4]],
    ],
    dtype=np.int32,
)
_DIAGONAL_ENDS = np.array([[[0, 1], [2, 3]], [[0, 2], [1, 3]], [[0, 3], [1, 2]]], np.int32)


def _subface_tables():
    """Where each sub-face of a divided tet lands: for diagonal d, parent face k stored with
    rotation r and sub-face s (in the order (a, mab, mca), (b, mbc, mab), (c, mca, mbc),
    (mab, mbc, mca) of the face's (a, b, c)), the child, its local face and that face's
    rotation (which of the child's outward-wound vertices is the sub-face's first)."""
    child = np.zeros((3, 4, 3, 4), np.int32)
    slot = np.zeros((3, 4, 3, 4), np.int32)
    rotation = np.zeros((3, 4, 3, 4), np.int32)
    for d in range(3):
        faces = {}
        for c, tet in enumerate(_CHILDREN[d]):
            for j in range(4):
                outward = tuple(tet[TET_FACES[j]].tolist())
                faces[frozenset(outward)] = (c, j, outward)
        for k in range(4):
            for r in range(3):
                a, b, c3 = np.roll(TET_FACES[k], -r).tolist()
                mab, mbc, mca = _MID[a, b], _MID[b, c3], _MID[c3, a]
                subs = [(a, mab, mca), (b, mbc, mab), (c3, mca, mbc), (mab, mbc, mca)]
                for s, sub in enumerate(subs):
                    cc, j, outward = faces[frozenset(sub)]
                    rot = outward.index(sub[0])
                    assert np.roll(outward, -rot).tolist() == list(sub), "sub-face not outward"
                    child[d, k, r, s], slot[d, k, r, s], rotation[d, k, r, s] = cc, j, rot
    return child, slot, rotation


_SUB_CHILD, _SUB_SLOT, _SUB_ROT = _subface_tables()
_BIG = np.int32(2**30)
