"""Surface extraction, export (STL, VTU, PVD) and import of closed surfaces (host only).

NumPy, trimesh and meshio on the host; nothing here is jitted. A subdivided tet leaves
hanging nodes on the faces it shared with undivided neighbours; the surface handed to a
printer must not have T-junctions there, so `surface` re-triangulates every exposed face
with the hanging nodes that lie on its edges, and the result is watertight.
"""

from __future__ import annotations

import os
import xml.etree.ElementTree as ElementTree
from typing import TYPE_CHECKING

import numpy as np

from softjax.mesh.shapes import _clean, _voxelise
from softjax.mesh.tetmesh import TetMesh, exposed_faces

if TYPE_CHECKING:
    import trimesh

__all__ = ["STL_UNITS", "from_surface", "save_pvd", "save_stl", "save_vtu", "stl_unit", "surface"]

# A triangle whose area is below this fraction of its face's is degenerate. Rest positions
# are float32 (relative rounding 6e-8, so areas of collinear points come out near 1e-7 of
# the face's, not 0): the threshold sits above that noise and far below any real ear (a
# hanging node 20 levels deep makes ears of 2^-20 = 1e-6 of the face).
_AREA_TOL = 1e-6
_MAX_TIE_DEPTH = 64


# -------------------------------------------------------------------- topology
def _real(mesh: TetMesh):
    """Rest vertices f64[V, 3] (all rows), real tets i64[T, 4] and real ties i64[N, 3]."""
    vertices = np.asarray(mesh.vertices, dtype=np.float64)
    if vertices.ndim != 2:
        raise ValueError(f"mesh must be one unbatched mesh, got vertices of shape "
                         f"{vertices.shape}")
    tets = np.asarray(mesh.tets, dtype=np.int64)[np.asarray(mesh.tet_mask, dtype=bool)]
    ties = np.asarray(mesh.ties, dtype=np.int64).reshape(-1, 3)
    ties = ties[np.asarray(mesh.tie_mask, dtype=bool).reshape(-1)]
    return vertices, tets, ties


def _oriented(tri) -> tuple[int, int, int]:
    """A triangle as a key that keeps its winding: rotated so its smallest index comes first."""
    k = min(range(3), key=lambda i: tri[i])
    return (tri[k], tri[(k + 1) % 3], tri[(k + 2) % 3])


def _covered(faces: np.ndarray, ties: np.ndarray) -> np.ndarray:
    """Which candidate faces are interior although they belong to a single tet.

    A face `(a, b, c)` of an undivided tet whose neighbour across it was divided meets, on
    the other side, the neighbour's four sub-faces `(a, mab, mca)`, `(b, mbc, mab)`,
    `(c, mca, mbc)`, `(mab, mbc, mca)` wound the other way, where `mab` is the hanging node
    tied to edge `(a, b)`; any of those may itself be divided again. Both the coarse face and
    every sub-face that tiles its other side are interior. The test is topological (through
    the ties only), so it holds however the body's parts touch or overlap in space; a
    geometric test (a centroid on a coplanar face) is fooled by unrelated coplanar faces.
    """
    covered = np.zeros(len(faces), dtype=bool)
    if len(ties) == 0 or len(faces) == 0:
        return covered
    index = {_oriented(f): i for i, f in enumerate(faces.tolist())}
    tie_of = {(min(a, b), max(a, b)): h for h, a, b in ties.tolist()}
    mid = lambda p, q: tie_of.get((min(p, q), max(p, q)))

    def tiling(tri, depth=0):
        """The faces that tile the far side of triangle `tri` (wound as the near side), or
        None when its far side is not tiled by exposed faces."""
        far = index.get(_oriented(tri[::-1]))
        if far is not None:
            return [far]
        p, q, r = tri
        m = (mid(p, q), mid(q, r), mid(r, p))
        if None in m or depth > _MAX_TIE_DEPTH:
            return None
        mpq, mqr, mrp = m
        out = []
        for child in ((p, mpq, mrp), (q, mqr, mpq), (r, mrp, mqr), (mpq, mqr, mrp)):
            sub = tiling(child, depth + 1)
            if sub is None:
                return None
            out += sub
        return out

    for i, f in enumerate(faces.tolist()):
        if covered[i] or None in (mid(f[0], f[1]), mid(f[1], f[2]), mid(f[2], f[0])):
            continue
        sub = tiling(tuple(f))
        if sub is not None:
            covered[i] = True
            covered[sub] = True
    return covered


def _exposed_triangles(mesh: TetMesh) -> np.ndarray:
    """Exposed faces of the real tets, wound outward, less covered faces, `i64[F, 3]`.

    T-junctions are not split here (see `_split_t_junctions`).
    """
    _, tets, ties = _real(mesh)
    faces = exposed_faces(tets).astype(np.int64).reshape(-1, 3)
    return faces[~_covered(faces, ties)]


def _edge_points(a: int, b: int, tie_of: dict, depth: int = 0) -> list[int]:
    """Hanging nodes strictly inside edge (a, b), in order from a to b, through the ties."""
    h = tie_of.get((min(a, b), max(a, b)))
    if h is None:
        return []
    if depth > _MAX_TIE_DEPTH:
        raise ValueError(f"ties nest deeper than {_MAX_TIE_DEPTH} levels at edge ({a}, {b}); "
                         f"a tie probably refers to itself")
    return _edge_points(a, h, tie_of, depth + 1) + [h] + _edge_points(h, b, tie_of, depth + 1)


def _area(p, q, r, normal) -> float:
    """Twice the signed area of (p, q, r) along `normal` (a unit vector)."""
    return float(np.dot(np.cross(q - p, r - p), normal))


def _triangulate(polygon: list[int], vertices: np.ndarray, normal: np.ndarray,
                 tol: float) -> list[tuple[int, ...]] | None:
    """Ear-clip a convex polygon that has collinear points, without degenerate triangles.

    Returns None when no valid ear is left (the caller then adds a centre point).
    """
    poly = list(polygon)
    total = sum(_area(vertices[poly[0]], vertices[poly[i]], vertices[poly[i + 1]], normal)
                for i in range(1, len(poly) - 1))
    out = []
    while len(poly) > 3:
        best, best_quality = None, -1.0
        for i in range(len(poly)):
            prev, cur, nxt = poly[i - 1], poly[i], poly[(i + 1) % len(poly)]
            p, q, r = vertices[prev], vertices[cur], vertices[nxt]
            ear = _area(p, q, r, normal)
            # A collinear ear is degenerate; clipping must also leave a polygon with area.
            if ear <= tol or total - ear <= tol:
                continue
            quality = ear / (np.sum((q - p) ** 2) + np.sum((r - q) ** 2) + np.sum((p - r) ** 2))
            if quality > best_quality:
                best, best_quality = i, quality
        if best is None:
            return None
        out.append((poly[best - 1], poly[best], poly[(best + 1) % len(poly)]))
        total -= _area(*(vertices[j] for j in out[-1]), normal)
        del poly[best]
    out.append(tuple(poly))
    return out


def _split_t_junctions(faces: np.ndarray, vertices: np.ndarray, ties: np.ndarray):
    """Re-triangulate faces with hanging nodes on their edges.

    Returns:
        `(triangles i64[F', 3], centres f64[C, 3] or None)`: indices refer to `vertices`,
        then to any added centre points (a fallback that the ear clipping makes rare).
    """
    if len(ties) == 0:
        return faces, []
    tie_of = {(min(a, b), max(a, b)): h for h, a, b in ties.tolist()}
    out, centres = [], []
    for face in faces.tolist():
        chains = [_edge_points(face[k], face[(k + 1) % 3], tie_of) for k in range(3)]
        if not any(chains):
            out.append(tuple(face))
            continue
        polygon = []
        for k in range(3):
            polygon += [face[k]] + chains[k]
        p = vertices[face]
        normal = np.cross(p[1] - p[0], p[2] - p[0])
        area2 = np.linalg.norm(normal)
        normal = normal / area2
        triangles = _triangulate(polygon, vertices, normal, _AREA_TOL * area2)
        if triangles is None:
            # Fan around the centroid, which is strictly inside: never degenerate.
            centre = len(vertices) + len(centres)
            centres.append(face)
            triangles = [(polygon[i - 1], polygon[i], centre) for i in range(len(polygon))]
        out.extend(triangles)
    return np.array(out, dtype=np.int64).reshape(-1, 3), centres


def _positions(mesh: TetMesh, positions) -> np.ndarray:
    if positions is None:
        return np.asarray(mesh.vertices, dtype=np.float64)
    positions = np.asarray(positions, dtype=np.float64)
    if positions.shape != (mesh.max_vertices, 3):
        raise ValueError(f"positions must have shape ({mesh.max_vertices}, 3) like "
                         f"mesh.vertices, got {positions.shape}")
    return positions


def surface(mesh: TetMesh, positions=None) -> trimesh.Trimesh:
    """The exposed surface of a tet mesh as a watertight triangle mesh.

    Exposed faces come from the real tets (faces covered by a subdivided neighbour are
    dropped), wound outward; every face with hanging nodes on its edges (found through the
    ties, recursively) is re-triangulated to include them, without degenerate triangles.
    Unused and padded vertices are dropped. Topology is decided on the rest positions.

    Args:
        mesh: an unbatched `TetMesh`, padded or not.
        positions: optional `f[max_vertices, 3]` positions (a deformed frame) to use in
            place of `mesh.vertices`.

    Returns:
        A `trimesh.Trimesh` (not processed, so vertex order follows the mesh).
    """
    import trimesh

    rest, tets, ties = _real(mesh)
    pos = _positions(mesh, positions)
    faces = _exposed_triangles(mesh)
    triangles, centres = _split_t_junctions(faces, rest, ties)
    if centres:
        pos = np.concatenate([pos, pos[np.array(centres)].mean(axis=1)])
    used, inverse = np.unique(triangles, return_inverse=True)
    return trimesh.Trimesh(vertices=pos[used], faces=inverse.reshape(-1, 3), process=False)


# -------------------------------------------------------------------- export
STL_UNITS = {"mm": 1000.0, "cm": 100.0, "m": 1.0}  # unit: its length in metres^-1


def save_stl(mesh: TetMesh, path, positions=None, unit: str = "mm") -> None:
    """Write the watertight surface as a binary STL, in millimetres unless `unit` says
    otherwise (slicers read STL numbers as millimetres; the mesh is in metres).

    The 80-byte header names the unit, e.g. `softjax surface; units: mm (metres x 1000)`.

    Args:
        mesh: an unbatched `TetMesh`.
        path: the file to write.
        positions: optional positions to write instead of the rest ones (metres).
        unit: "mm" (default), "cm" or "m".

    Raises:
        ValueError: an unknown unit, or the surface is not watertight (it would not print).
    """
    import trimesh

    if unit not in STL_UNITS:
        raise ValueError(f"unit must be one of {tuple(STL_UNITS)}, got {unit!r}")
    surf = surface(mesh, positions)
    if not surf.is_watertight:
        raise ValueError(f"the surface of the mesh is not watertight; refusing to write "
                         f"{os.fspath(path)!r}")
    scale = STL_UNITS[unit]
    surf.apply_scale(scale)
    data = bytearray(trimesh.exchange.stl.export_stl(surf))
    # Not starting with "solid": some readers take such a header for an ASCII STL.
    data[:80] = f"softjax surface; units: {unit} (metres x {scale:g})".encode().ljust(80)
    with open(path, "wb") as f:
        f.write(bytes(data))


def stl_unit(path) -> str:
    """The unit a softjax STL's header names ("mm", "cm" or "m").

    Raises:
        ValueError: the header names none (not written by `save_stl`).
    """
    with open(path, "rb") as f:
        header = f.read(80).decode("ascii", "replace")
    for unit in STL_UNITS:
        if header.startswith(f"softjax surface; units: {unit} "):
            return unit
    raise ValueError(f"{os.fspath(path)!r} has no softjax unit header (got {header.strip()!r})")


def _compact(mesh: TetMesh, positions):
    """Real vertices (or their given positions) and tets renumbered to them."""
    vmask = np.asarray(mesh.vertex_mask, dtype=bool)
    pos = _positions(mesh, positions)[vmask]
    remap = np.cumsum(vmask) - 1
    _, tets, _ = _real(mesh)
    return pos, remap[tets], vmask


def save_vtu(mesh: TetMesh, path, positions=None, point_data=None) -> None:
    """Write the real vertices and tets as a VTK unstructured grid (`tetra` cells).

    Args:
        mesh: an unbatched `TetMesh`.
        path: file name, usually ending in `.vtu`.
        positions: optional `f[max_vertices, 3]` positions to write instead of the rest ones.
        point_data: optional `{name: array}` with one row per vertex row of the mesh
            (`max_vertices`); padded rows are dropped.

    Raises:
        ValueError: positions or point data of the wrong length.
    """
    import meshio

    points, tets, vmask = _compact(mesh, positions)
    data = {}
    for name, values in (point_data or {}).items():
        values = np.asarray(values)
        if values.shape[:1] != (len(vmask),):
            raise ValueError(f"point_data[{name!r}] must have {len(vmask)} rows (one per "
                             f"vertex row), got shape {values.shape}")
        data[name] = values[vmask]
    meshio.write(os.fspath(path), meshio.Mesh(points, [("tetra", tets)], point_data=data),
                 file_format="vtu")


def save_pvd(vtu_paths, times, path) -> None:
    """Write a ParaView collection (`.pvd`) listing VTU files with their times (seconds).

    File names are stored relative to the collection's folder when they can be.

    Raises:
        ValueError: different numbers of paths and times, or a non-finite time.
    """
    vtu_paths = [os.fspath(p) for p in vtu_paths]
    times = np.asarray(times, dtype=np.float64).reshape(-1)
    if len(vtu_paths) != len(times):
        raise ValueError(f"got {len(vtu_paths)} vtu_paths but {len(times)} times")
    if not np.all(np.isfinite(times)):
        raise ValueError("times must be finite")
    folder = os.path.dirname(os.path.abspath(os.fspath(path)))
    root = ElementTree.Element("VTKFile", type="Collection", version="0.1",
                               byte_order="LittleEndian")
    collection = ElementTree.SubElement(root, "Collection")
    for file, time in zip(vtu_paths, times, strict=True):
        try:
            file = os.path.relpath(os.path.abspath(file), folder)
        except ValueError:  # another drive on Windows
            file = os.path.abspath(file)
        ElementTree.SubElement(collection, "DataSet", timestep=repr(float(time)), group="",
                               part="0", file=file)
    ElementTree.indent(root)
    ElementTree.ElementTree(root).write(os.fspath(path), encoding="utf-8",
                                        xml_declaration=True)


# -------------------------------------------------------------------- import
def _winding_numbers(points: np.ndarray, triangles: np.ndarray) -> np.ndarray:
    """Generalised winding number of each point: 1 inside a closed outward surface, 0 out.

    The sum of the signed solid angles of the triangles seen from the point, over 4 pi
    (van Oosterom and Strackee 1983), in chunks to bound the memory.
    """
    out = np.zeros(len(points))
    chunk = max(1, 2_000_000 // max(1, len(triangles)))
    for start in range(0, len(points), chunk):
        rel = triangles[None, :, :, :] - points[start:start + chunk, None, None, :]
        a, b, c = rel[:, :, 0], rel[:, :, 1], rel[:, :, 2]
        la, lb, lc = (np.linalg.norm(v, axis=-1) for v in (a, b, c))
        det = np.einsum("ijk,ijk->ij", a, np.cross(b, c))
        dot = lambda u, v: np.einsum("ijk,ijk->ij", u, v)
        den = la * lb * lc + dot(a, b) * lc + dot(b, c) * la + dot(c, a) * lb
        out[start:start + chunk] = np.sum(2.0 * np.arctan2(det, den), axis=1) / (4.0 * np.pi)
    return out


def from_surface(surface, pitch: float, tets_per_cube: int = 5) -> TetMesh:
    """Voxelise a closed triangle surface into a tet mesh.

    A cube of the grid is filled when its centre is inside the surface (winding number,
    NumPy, no extra dependency). The grid is centred on the surface's bounding box. Cubes
    meeting only at an edge or a corner are joined by filling, and only the largest
    face-connected piece is kept. Coordinates stay those of the surface.

    Args:
        surface: a `trimesh.Trimesh`, or a path to a file trimesh reads (STL, OBJ, PLY...).
        pitch: cube edge in metres, > 0.
        tets_per_cube: 5 or 6, as `softjax.mesh.voxels`.

    Raises:
        ValueError: a file that is not one triangle mesh; a surface that is not closed
            (not watertight) or not winding-consistent; a bad pitch; no cube centre inside.
    """
    import trimesh

    if isinstance(surface, str | os.PathLike):
        loaded = trimesh.load(os.fspath(surface), force="mesh")
        if not isinstance(loaded, trimesh.Trimesh):
            raise ValueError(f"surface file {os.fspath(surface)!r} did not load as one "
                             f"triangle mesh, got {type(loaded).__name__}")
        surface = loaded
    if not isinstance(surface, trimesh.Trimesh):
        raise ValueError(f"surface must be a trimesh.Trimesh or a path, got "
                         f"{type(surface).__name__}")
    if not (np.isfinite(pitch) and pitch > 0):
        raise ValueError(f"pitch must be a positive number of metres, got {pitch!r}")
    if tets_per_cube not in (5, 6):
        raise ValueError(f"tets_per_cube must be 5 or 6, got {tets_per_cube!r}")
    # A processed copy merges duplicate vertices, as a triangle soup from STL needs.
    surf = trimesh.Trimesh(vertices=np.asarray(surface.vertices),
                           faces=np.asarray(surface.faces), process=True)
    if len(surf.faces) == 0:
        raise ValueError("surface has no faces")
    if not surf.is_watertight:
        raise ValueError("surface is not closed (not watertight): every edge must belong to "
                         "exactly two faces")
    if not surf.is_winding_consistent:
        raise ValueError("surface is not winding-consistent (its faces are not oriented "
                         "alike, or it is not a manifold)")
    lo, hi = surf.bounds
    # The slack keeps float32 round-off in the bounds (an STL) from adding a row of cubes.
    counts = np.maximum(1, np.ceil((hi - lo) / pitch - 1e-6).astype(int))
    start = 0.5 * (lo + hi) - 0.5 * counts * pitch
    planes = [start[a] + pitch * np.arange(counts[a] + 1) for a in range(3)]
    centres = [0.5 * (p[1:] + p[:-1]) for p in planes]
    grid = np.stack(np.meshgrid(*centres, indexing="ij"), axis=-1).reshape(-1, 3)
    winding = _winding_numbers(grid, np.asarray(surf.triangles, dtype=np.float64))
    # |w| so that an inward-wound (negative volume) surface still fills its inside.
    occupancy = (np.abs(winding) > 0.5).reshape(tuple(counts))
    if not occupancy.any():
        raise ValueError(f"no cube centre at pitch {pitch} m is inside the surface (extents "
                         f"{np.round(hi - lo, 6).tolist()} m); use a smaller pitch")
    occupancy, planes = _clean(occupancy, planes, pitch)
    return _voxelise(occupancy, *planes, tets_per_cube)
