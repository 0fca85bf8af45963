"""Muscle layouts: pairs of surface vertices, defined once by body-relative anchor points.

An anchor is a point in body-relative coordinates `u = (p - lo) / (hi - lo)`, fractions of
the body's axis-aligned bounding box `[lo, hi]` (x along the body, head at +x; y across it,
left at y > 0; z up). A layout maps its anchors onto a mesh by the nearest surface vertex,
so the same layout exists at every resolution of a body, and `muscles_to_mesh` moves an
evolved layout from one resolution to another the same way (Rieffel et al. 2014, section
3.2: "muscles move to the new mesh by position").

Each muscle is a row `(rear, front)`: two distinct vertex indices, its rear and its front
attachment. Host-side NumPy only.
"""

from __future__ import annotations

import numpy as np

from softjax.mesh.tetmesh import TetMesh

__all__ = ["caterpillar_ventral_muscles", "gait_material_muscles", "gait_muscle_initial",
           "mirror_pairs_error", "muscles_to_mesh", "nearest_vertex", "surface_vertices"]

# Lower flank, near the tops of the legs: height fraction of the bounding box, and the
# x fractions (rear, front) of the four flank muscles, front to back. Each spans one
# segment length (1/8 of the body), from the middle of one of the caterpillar's 8 segments
# to the middle of the next, so its ends sit on the segments' bulges and it crosses one
# constriction, like an intersegmental muscle; the four are spaced evenly along the body.
_FLANK_HEIGHT = 0.45
_FLANK_SPANS = ((0.8125, 0.9375), (0.5625, 0.6875), (0.3125, 0.4375), (0.0625, 0.1875))
# Dorsal muscles on the midline (y fraction 0.5) along the top, front and rear half.
_DORSAL_SPANS = ((0.5625, 0.6875), (0.3125, 0.4375))


def _real_vertices(mesh: TetMesh) -> tuple[np.ndarray, np.ndarray]:
    vertices = np.asarray(mesh.vertices, dtype=np.float64)
    if vertices.ndim != 2:
        raise ValueError(f"mesh must be one unbatched mesh, got vertices of shape "
                         f"{vertices.shape}")
    return vertices, np.asarray(mesh.vertex_mask, dtype=bool)


def _bounds(mesh: TetMesh) -> tuple[np.ndarray, np.ndarray]:
    """Bounding box `(lo, hi)` of the real vertices, metres."""
    vertices, mask = _real_vertices(mesh)
    if not mask.any():
        raise ValueError("mesh has no real vertex")
    real = vertices[mask]
    return real.min(axis=0), real.max(axis=0)


def surface_vertices(mesh: TetMesh) -> np.ndarray:
    """Sorted indices of the vertices on the exposed surface, `i64[num_surface]`.

    The surface is that of `softjax.mesh.io.surface`: exposed faces of the real tets, less
    faces covered by a subdivided neighbour's sub-faces.
    """
    from softjax.mesh.io import _exposed_triangles  # io imports trimesh; keep it lazy

    return np.unique(_exposed_triangles(mesh))


def nearest_vertex(mesh: TetMesh, points, candidates=None) -> np.ndarray:
    """Index of the nearest vertex to each point, `i64[num_points]`.

    Args:
        mesh: the mesh.
        points: `f[num_points, 3]` (or one point `f[3]`), metres.
        candidates: indices of the vertices to choose from; default all real vertices. On a
            tie the lowest index wins.

    Raises:
        ValueError: on badly shaped or non-finite points, or candidates that are out of
            range, padding, or empty.
    """
    vertices, mask = _real_vertices(mesh)
    points = np.asarray(points, dtype=np.float64)
    single = points.ndim == 1
    points = points.reshape(-1, 3) if points.shape[-1:] == (3,) and points.ndim <= 2 else None
    if points is None:
        raise ValueError("points must have shape (num_points, 3) or (3,)")
    if not np.all(np.isfinite(points)):
        raise ValueError("points contain non-finite values")
    if candidates is None:
        candidates = np.flatnonzero(mask)
    else:
        candidates = np.unique(np.asarray(candidates).reshape(-1))
        if not np.issubdtype(candidates.dtype, np.integer):
            raise ValueError(f"candidates must be integer indices, got dtype {candidates.dtype}")
        if candidates.size and (candidates[0] < 0 or candidates[-1] >= len(vertices)):
            raise ValueError(f"candidates must lie in [0, {len(vertices) - 1}], got "
                             f"[{candidates[0]}, {candidates[-1]}]")
        if candidates.size and not mask[candidates].all():
            bad = candidates[~mask[candidates]][0]
            raise ValueError(f"candidates include padded (masked) vertex {bad}")
    if candidates.size == 0:
        raise ValueError("no candidate vertex to choose from")
    d2 = np.sum((points[:, None, :] - vertices[candidates][None, :, :]) ** 2, axis=-1)
    nearest = candidates[np.argmin(d2, axis=1)]  # argmin takes the first, lowest index
    return nearest[0] if single else nearest


def _check_pairs(pairs, mesh: TetMesh, name: str = "pairs") -> np.ndarray:
    """Validated muscle pairs `i64[M, 2]` of real, distinct vertices of `mesh`."""
    pairs = np.asarray(pairs)
    if pairs.ndim != 2 or pairs.shape[1] != 2:
        raise ValueError(f"{name} must have shape (num_muscles, 2), got {pairs.shape}")
    if not np.issubdtype(pairs.dtype, np.integer):
        raise ValueError(f"{name} must hold integer vertex indices, got dtype {pairs.dtype}")
    _, mask = _real_vertices(mesh)
    out = (pairs < 0) | (pairs >= len(mask))
    if out.any():
        row = int(np.argwhere(out)[0, 0])
        raise ValueError(f"{name}[{row}] = {pairs[row].tolist()} is out of range, expected "
                         f"vertex indices in [0, {len(mask) - 1}]")
    padded = ~mask[pairs]
    if padded.any():
        row = int(np.argwhere(padded)[0, 0])
        raise ValueError(f"{name}[{row}] = {pairs[row].tolist()} points at a padded "
                         f"(masked) vertex")
    same = pairs[:, 0] == pairs[:, 1]
    if same.any():
        row = int(np.argmax(same))
        raise ValueError(f"{name}[{row}] = {pairs[row].tolist()} has both ends on one vertex, "
                         f"expected two distinct vertices")
    return pairs.astype(np.int64)


def _to_relative(mesh: TetMesh, points) -> np.ndarray:
    lo, hi = _bounds(mesh)
    return (np.asarray(points, dtype=np.float64) - lo) / np.where(hi > lo, hi - lo, 1.0)


def _from_relative(mesh: TetMesh, u) -> np.ndarray:
    lo, hi = _bounds(mesh)
    return lo + np.asarray(u, dtype=np.float64) * (hi - lo)


def _mirror(mesh: TetMesh, points) -> np.ndarray:
    """Points mirrored in the mid-plane of the bounding box across y (left <-> right)."""
    lo, hi = _bounds(mesh)
    out = np.array(points, dtype=np.float64, copy=True)
    out[..., 1] = (lo[1] + hi[1]) - out[..., 1]
    return out


def _place(mesh: TetMesh, anchors, surface) -> np.ndarray:
    """Muscles `(rear, front)` at the surface vertices nearest to relative anchors."""
    ends = nearest_vertex(mesh, _from_relative(mesh, np.asarray(anchors).reshape(-1, 3)),
                          surface).reshape(-1, 2)
    return _separate_ends(mesh, ends, surface)


def _separate_ends(mesh: TetMesh, ends, surface) -> np.ndarray:
    """Move a muscle's front end off its rear end to the nearest other surface vertex."""
    ends = np.array(ends, copy=True)
    vertices, _ = _real_vertices(mesh)
    for row in np.flatnonzero(ends[:, 0] == ends[:, 1]):
        others = surface[surface != ends[row, 0]]
        if others.size == 0:
            raise ValueError("the mesh has a single surface vertex; a muscle needs two")
        ends[row, 1] = nearest_vertex(mesh, vertices[ends[row, 1]], others)
    return ends


def _bilateral(mesh: TetMesh, left_anchors) -> np.ndarray:
    """Left muscles at the anchors, then their mirror images on the right, `i64[2n, 2]`.

    The right side is the nearest surface vertex to the mirror image of each left vertex,
    so on a mirror-symmetric mesh the two sides are exact mirror images.
    """
    vertices, _ = _real_vertices(mesh)
    surface = surface_vertices(mesh)
    left = _place(mesh, left_anchors, surface)
    right = nearest_vertex(mesh, _mirror(mesh, vertices[left.reshape(-1)]), surface)
    right = _separate_ends(mesh, right.reshape(-1, 2), surface)
    return np.concatenate([left, right])


def _flank_anchors() -> np.ndarray:
    """Left flank anchors `f[4, 2, 3]`, front muscle first, each row (rear, front)."""
    return np.array([[[x0, 1.0, _FLANK_HEIGHT], [x1, 1.0, _FLANK_HEIGHT]]
                     for x0, x1 in _FLANK_SPANS])


def gait_material_muscles(mesh: TetMesh) -> np.ndarray:
    """The 8 fixed muscles of the gait-material scheme, `i32[8, 2]` rows `(rear, front)`.

    Four per side on the lower flank (height fraction 0.45 of the bounding box, just above
    the legs), each running along x over one segment (1/8 of the length), spaced evenly
    front to back (x fractions 0.81-0.94, 0.56-0.69, 0.31-0.44, 0.06-0.19). Rows 0..3 are
    the left side (y > 0) front to back, rows 4..7 their mirror images on the right.
    On the caterpillar each runs from the middle of one segment to the middle of the next.

    Raises:
        ValueError: a mesh without real vertices.
    """
    return _bilateral(mesh, _flank_anchors()).astype(np.int32)


def gait_muscle_initial(mesh: TetMesh) -> np.ndarray:
    """The 10 hand-placed starting muscles of the gait-muscle scheme, `i32[10, 2]`.

    Rows 0..7 are the flank muscles of `gait_material_muscles` (left 0..3 front to back,
    then right 0..3); rows 8 and 9 lie on the back, on the midline at the top of the body,
    each over one segment length: row 8 in the front half (x fractions 0.56-0.69), row 9
    in the rear half (0.31-0.44). Each row is `(rear, front)`.
    """
    flank = gait_material_muscles(mesh)
    dorsal = np.array([[[x0, 0.5, 1.0], [x1, 0.5, 1.0]] for x0, x1 in _DORSAL_SPANS])
    back = _place(mesh, dorsal, surface_vertices(mesh))
    return np.concatenate([flank, back]).astype(np.int32)


def muscles_to_mesh(pairs, old_mesh: TetMesh, new_mesh: TetMesh) -> np.ndarray:
    """Move muscle attachments to another mesh of the same body (another resolution).

    Each end goes to the surface vertex of `new_mesh` nearest to the point at the same
    relative position in its bounding box. Should both ends land on one vertex (a coarser
    mesh), the front end moves to the nearest other surface vertex.

    Args:
        pairs: `i[M, 2]` vertex pairs of `old_mesh`.
        old_mesh: the mesh `pairs` refers to.
        new_mesh: the mesh to move them to.

    Returns:
        `i32[M, 2]` vertex pairs of `new_mesh`.

    Raises:
        ValueError: pairs of the wrong shape, out of range, on padded vertices or with both
            ends on one vertex.
    """
    pairs = _check_pairs(pairs, old_mesh)
    vertices, _ = _real_vertices(old_mesh)
    u = _to_relative(old_mesh, vertices[pairs.reshape(-1)])
    return _place(new_mesh, u.reshape(-1, 2, 3), surface_vertices(new_mesh)).astype(np.int32)


def mirror_pairs_error(mesh: TetMesh, pairs) -> float:
    """How far a layout is from bilateral symmetry: 0 for a mirror-symmetric layout.

    For each muscle, the distance to the nearest mirror image (across the y mid-plane of
    the bounding box) of a muscle of the layout, itself included so that a muscle on the
    midline counts as symmetric; the distance between two muscles is the mean distance of
    their ends, matched either way round. The score is the mean over muscles, divided by
    the body's width (y extent).

    Args:
        mesh: the mesh the pairs refer to (rest positions are used).
        pairs: `i[M, 2]` vertex pairs.

    Returns:
        The dimensionless score (a Python float).

    Raises:
        ValueError: as `muscles_to_mesh` for bad pairs; a mesh of zero width.
    """
    pairs = _check_pairs(pairs, mesh)
    vertices, _ = _real_vertices(mesh)
    lo, hi = _bounds(mesh)
    width = hi[1] - lo[1]
    if not width > 0:
        raise ValueError("mesh has zero width in y; symmetry about y is undefined")
    ends = vertices[pairs]  # (M, 2, 3)
    mirrored = _mirror(mesh, ends)
    same = np.linalg.norm(ends[:, None, 0] - mirrored[None, :, 0], axis=-1) + np.linalg.norm(
        ends[:, None, 1] - mirrored[None, :, 1], axis=-1)
    swapped = np.linalg.norm(ends[:, None, 0] - mirrored[None, :, 1], axis=-1) + np.linalg.norm(
        ends[:, None, 1] - mirrored[None, :, 0], axis=-1)
    distance = 0.5 * np.minimum(same, swapped)
    return float(np.mean(distance.min(axis=1)) / width)


def caterpillar_ventral_muscles(mesh: TetMesh) -> np.ndarray:
    """Eight muscles along the caterpillar's belly (z = 0), `i32[8, 2]` rows `(front, rear)`:
    four a side (y = +-0.024 m), each 0.047 m (two low-resolution cells) long, their front
    ends at x = 0.10, 0.035, -0.03, -0.095 m; rows 0..3 the left side front to back, then the
    right. Positions are in metres for `shapes.caterpillar`'s 0.28 m body. Fired as a wave
    from head to tail they crawl it forward (tests/test_physics.py)."""
    ends = np.array([[x0, side, 0.0] for side in (0.024, -0.024)
                     for x0 in 0.10 - 0.065 * np.arange(4)])
    front = nearest_vertex(mesh, ends)
    rear = nearest_vertex(mesh, ends - [0.047, 0.0, 0.0])
    return np.stack([front, rear], 1).astype(np.int32)
