"""Host-side checks of a `TetMesh`: catch a broken body before it reaches the solver.

Only real (masked) rows are checked; padding is never read. Each problem raises a
`ValueError` that names it, the first offending row and its values.
"""

from __future__ import annotations

import numpy as np

from softjax.mesh.tetmesh import TET_EDGES, TetMesh

__all__ = ["validate"]

# A tet is degenerate when |volume| < _DEGENERATE * (mean edge)^3. A regular tet has
# volume 0.118 e^3 and the flattest tet of a voxel split 0.167 p^3 with mean edge ~1.3 p,
# so 1e-6 flags only near-flat tets, far above float32 round-off (~1e-7 relative).
_DEGENERATE = 1e-6
# A hanging node may sit this far (relative to its edge's length) from the edge midpoint.
_MIDPOINT_TOL = 1e-4


def _rows(name: str, array, mask, width: int) -> tuple[np.ndarray, np.ndarray]:
    array, mask = np.asarray(array), np.asarray(mask, dtype=bool)
    if array.ndim != 2 or array.shape[1] != width:
        raise ValueError(f"mesh.{name} must have shape (rows, {width}), got {array.shape}")
    if mask.shape != array.shape[:1]:
        raise ValueError(f"mesh.{name} mask has shape {mask.shape}, expected "
                         f"{array.shape[:1]}")
    return array, np.flatnonzero(mask)


def _check_indices(name: str, array, rows, vertex_mask) -> None:
    """Indices in range and pointing at real vertices."""
    if not np.issubdtype(array.dtype, np.integer):
        raise ValueError(f"mesh.{name} must hold integers, got dtype {array.dtype}")
    sub = array[rows]
    bad = np.any((sub < 0) | (sub >= len(vertex_mask)), axis=1)
    if bad.any():
        row = rows[np.argmax(bad)]
        raise ValueError(f"mesh.{name}[{row}] = {array[row].tolist()} is out of range, "
                         f"expected vertex indices in [0, {len(vertex_mask) - 1}]")
    masked = np.any(~vertex_mask[sub], axis=1)
    if masked.any():
        row = rows[np.argmax(masked)]
        raise ValueError(f"mesh.{name}[{row}] = {array[row].tolist()} points at a padded "
                         f"(masked) vertex")


def validate(mesh: TetMesh) -> None:
    """Check a mesh; return None when it is valid.

    Checks, on real rows only: finite vertices; tets, edges, faces and ties that index real
    vertices in range; tets that repeat a vertex, are degenerate (|volume| below
    1e-6 x mean edge^3), inverted (negative volume) or duplicated (the same vertex set as
    an earlier tet); ties whose hanging node is not at the midpoint of its edge (tolerance
    1e-4 of the edge length) or that repeat a vertex. A batched mesh (leading axis) is
    checked one mesh at a time.

    Raises:
        ValueError: the first problem found, with the offending row index and values.
    """
    vertices = np.asarray(mesh.vertices)
    if vertices.ndim == 3:
        for b in range(vertices.shape[0]):
            one = type(mesh)(**{f: np.asarray(getattr(mesh, f))[b] for f in _FIELDS})
            try:
                validate(one)
            except ValueError as error:
                raise ValueError(f"mesh {b} of the batch: {error}") from None
        return None
    if vertices.ndim != 2 or vertices.shape[1] != 3:
        raise ValueError(f"mesh.vertices must have shape (rows, 3), got {vertices.shape}")
    vertex_mask = np.asarray(mesh.vertex_mask, dtype=bool)
    if vertex_mask.shape != vertices.shape[:1]:
        raise ValueError(f"mesh.vertex_mask has shape {vertex_mask.shape}, expected "
                         f"{vertices.shape[:1]}")
    vertices = vertices.astype(np.float64)
    finite = np.all(np.isfinite(vertices), axis=1) | ~vertex_mask
    if not finite.all():
        row = int(np.argmin(finite))
        raise ValueError(f"mesh.vertices[{row}] = {vertices[row].tolist()} is not finite")

    tets, tet_rows = _rows("tets", mesh.tets, mesh.tet_mask, 4)
    _check_indices("tets", tets, tet_rows, vertex_mask)
    for name, width in (("edges", 2), ("faces", 3)):
        array, rows = _rows(name, getattr(mesh, name), getattr(mesh, name[:-1] + "_mask"),
                            width)
        _check_indices(name, array, rows, vertex_mask)
    ties, tie_rows = _rows("ties", mesh.ties, mesh.tie_mask, 3)
    _check_indices("ties", ties, tie_rows, vertex_mask)

    real = tets[tet_rows].astype(np.int64)
    key = np.sort(real, axis=1)
    repeats = np.any(key[:, 1:] == key[:, :-1], axis=1)
    if repeats.any():
        row = tet_rows[np.argmax(repeats)]
        raise ValueError(f"mesh.tets[{row}] = {tets[row].tolist()} repeats a vertex "
                         f"(degenerate tet)")
    p = vertices[real]
    volume = np.linalg.det(p[:, 1:] - p[:, :1]) / 6.0
    mean_edge = np.mean(np.linalg.norm(p[:, TET_EDGES[:, 1]] - p[:, TET_EDGES[:, 0]], axis=-1),
                        axis=1)
    degenerate = np.abs(volume) < _DEGENERATE * mean_edge**3
    if degenerate.any():
        i = int(np.argmax(degenerate))
        raise ValueError(f"mesh.tets[{tet_rows[i]}] = {tets[tet_rows[i]].tolist()} is "
                         f"degenerate: volume {volume[i]:.3g} m^3 with mean edge "
                         f"{mean_edge[i]:.3g} m")
    inverted = volume < 0
    if inverted.any():
        i = int(np.argmax(inverted))
        raise ValueError(f"mesh.tets[{tet_rows[i]}] = {tets[tet_rows[i]].tolist()} is "
                         f"inverted: volume {volume[i]:.3g} m^3 < 0")
    seen = {}
    for i, vertex_set in enumerate(map(tuple, key.tolist())):
        earlier = seen.setdefault(vertex_set, i)
        if earlier != i:
            raise ValueError(f"mesh.tets[{tet_rows[i]}] = {tets[tet_rows[i]].tolist()} "
                             f"duplicates mesh.tets[{tet_rows[earlier]}] (same vertices)")

    real_ties = ties[tie_rows].astype(np.int64)
    if len(real_ties):
        repeat = (real_ties[:, 0] == real_ties[:, 1]) | (real_ties[:, 0] == real_ties[:, 2]) | (
            real_ties[:, 1] == real_ties[:, 2])
        if repeat.any():
            row = tie_rows[np.argmax(repeat)]
            raise ValueError(f"mesh.ties[{row}] = {ties[row].tolist()} repeats a vertex, "
                             f"expected (hanging, a, b) all distinct")
        h, a, b = (vertices[real_ties[:, k]] for k in range(3))
        length = np.linalg.norm(b - a, axis=1)
        off = np.linalg.norm(h - 0.5 * (a + b), axis=1)
        bad = off > _MIDPOINT_TOL * length
        if bad.any():
            i = int(np.argmax(bad))
            raise ValueError(f"mesh.ties[{tie_rows[i]}] = {ties[tie_rows[i]].tolist()}: the "
                             f"hanging node is {off[i]:.3g} m from the midpoint of its edge "
                             f"(length {length[i]:.3g} m)")
    return None


_FIELDS = ("vertices", "tets", "vertex_mask", "tet_mask", "edges", "edge_mask", "faces",
           "face_mask", "ties", "tie_mask")
