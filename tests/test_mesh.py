"""Mesh generators, muscle layouts, surface export/import and validation (host NumPy)."""

from __future__ import annotations

import dataclasses
import functools
import re
import xml.etree.ElementTree as ElementTree

import meshio
import numpy as np
import pytest
import trimesh
from scipy.sparse import coo_matrix
from scipy.sparse.csgraph import connected_components

from softjax import mesh as M
from softjax.mesh import io as mesh_io
from softjax.mesh import shapes
from softjax.mesh.tetmesh import TET_FACES, signed_volumes

GENERATORS = {"caterpillar": M.caterpillar, "lozenge": M.lozenge}
PITCH = {"caterpillar": shapes.CATERPILLAR_PITCH, "lozenge": shapes.LOZENGE_PITCH}
TARGET_TETS = dict(zip(M.RESOLUTIONS, (150, 400, 1000, 3000, 8000), strict=True))
BODIES = [(name, r) for name in GENERATORS for r in M.RESOLUTIONS]


@functools.cache
def body(name, resolution):
    return GENERATORS[name](resolution)


def np_mesh(mesh):
    return np.asarray(mesh.vertices, dtype=np.float64), np.asarray(mesh.tets)


def tet_components(tets) -> int:
    """Number of pieces of the mesh when tets are joined through shared faces."""
    keys = np.sort(tets[:, TET_FACES].reshape(-1, 3), axis=1)
    _, face_id = np.unique(keys, axis=0, return_inverse=True)
    owner = np.repeat(np.arange(len(tets)), 4)
    incidence = coo_matrix((np.ones(len(owner)), (owner, face_id.reshape(-1)))).tocsr()
    return connected_components(incidence @ incidence.T, directed=False)[0]


def check_surface(mesh, volume):
    surf = M.surface(mesh)
    assert surf.is_watertight
    assert surf.is_winding_consistent
    assert surf.volume == pytest.approx(volume, rel=1e-6)
    assert np.min(surf.area_faces) > 0
    return surf


# -------------------------------------------------------------------- box and voxels
@pytest.mark.parametrize("tets_per_cube", [5, 6])
def test_box_is_a_conforming_block(tets_per_cube):
    nx, ny, nz, cell = 3, 2, 4, 0.05
    mesh = M.box(nx, ny, nz, cell=cell, tets_per_cube=tets_per_cube, origin=(1.0, -2.0, 0.5))
    vertices, tets = np_mesh(mesh)
    assert len(vertices) == (nx + 1) * (ny + 1) * (nz + 1)  # shared vertices stored once
    assert len(tets) == tets_per_cube * nx * ny * nz
    volumes = signed_volumes(vertices, tets)
    assert volumes.min() > 0
    assert volumes.sum() == pytest.approx(nx * ny * nz * cell**3, rel=1e-5)
    np.testing.assert_allclose(vertices.min(axis=0), [1.0, -2.0, 0.5], atol=1e-6)
    np.testing.assert_allclose(vertices.max(axis=0) - vertices.min(axis=0),
                               [nx * cell, ny * cell, nz * cell], rtol=1e-5)
    # Conforming: only the block's outer squares are exposed, two triangles each.
    assert int(np.sum(mesh.face_mask)) == 4 * (nx * ny + ny * nz + nx * nz)
    check_surface(mesh, nx * ny * nz * cell**3)
    M.validate(mesh)
    # Surface vertices are those on the block's boundary.
    assert len(M.surface_vertices(mesh)) == len(vertices) - (nx - 1) * (ny - 1) * (nz - 1)


def test_box_and_voxels_reject_bad_arguments():
    with pytest.raises(ValueError, match="tets_per_cube"):
        M.box(1, 1, 1, tets_per_cube=4)
    with pytest.raises(ValueError, match="ny"):
        M.box(1, 0, 1)
    with pytest.raises(ValueError, match="pitch"):
        M.voxels(np.ones((1, 1, 1), bool), pitch=-1.0)
    with pytest.raises(ValueError, match="no filled cube"):
        M.voxels(np.zeros((2, 2, 2), bool), pitch=0.1)


def test_voxels_of_an_l_shape_is_watertight_with_five_and_six():
    occ = np.zeros((3, 3, 2), bool)
    occ[:, 0, :] = True
    occ[0, :, :] = True
    for tpc in (5, 6):
        mesh = M.voxels(occ, pitch=0.1, tets_per_cube=tpc)
        check_surface(mesh, occ.sum() * 1e-3)
        assert tet_components(np.asarray(mesh.tets)) == 1


def test_make_manifold_joins_cubes_that_touch_along_an_edge():
    occ = np.zeros((2, 2, 1), bool)
    occ[0, 0, 0] = occ[1, 1, 0] = True
    raw = M.voxels(occ, pitch=0.1)
    assert not M.surface(raw).is_watertight  # the shared edge has four faces
    with pytest.raises(ValueError, match="not watertight"):
        M.save_stl(raw, "/nonexistent/never_written.stl")
    fixed, planes = shapes._clean(occ, [0.1 * np.arange(n + 1) for n in occ.shape], 0.1)
    mesh = shapes._voxelise(fixed, *planes, 5)
    check_surface(mesh, fixed.sum() * 1e-3)
    assert fixed.sum() == 4  # the two empty cubes of the 2x2 square were filled


# -------------------------------------------------------------------- caterpillar, lozenge
def documented_counts(function):
    """The `| resolution | pitch | tets | vertices |` table of a generator's docstring."""
    rows = re.findall(r"^\s*\|\s*(\w+)\s*\|\s*([\d.]+)\s*\|\s*(\d+)\s*\|\s*(\d+)\s*\|",
                      function.__doc__, flags=re.M)
    return {r: (float(p), int(t), int(v)) for r, p, t, v in rows}


@pytest.mark.parametrize("name,resolution", BODIES)
def test_body_counts_match_the_documented_table(name, resolution):
    table = documented_counts(GENERATORS[name])
    assert set(table) == set(M.RESOLUTIONS)
    pitch, num_tets, num_vertices = table[resolution]
    mesh = body(name, resolution)
    assert pitch == PITCH[name][resolution]
    assert (mesh.max_tets, mesh.max_vertices) == (num_tets, num_vertices)
    # The brief's targets, about 150 / 400 / 1000 / 3000 / 8000 tets.
    assert abs(num_tets / TARGET_TETS[resolution] - 1) < 0.2


@pytest.mark.parametrize("name,resolution", BODIES)
def test_body_is_one_valid_watertight_piece_on_the_ground(name, resolution):
    mesh = body(name, resolution)
    vertices, tets = np_mesh(mesh)
    volumes = signed_volumes(vertices, tets)
    assert volumes.min() > 0
    M.validate(mesh)
    check_surface(mesh, volumes.sum())
    assert tet_components(tets) == 1
    assert vertices[:, 2].min() == 0.0


@pytest.mark.parametrize("name,resolution", BODIES)
def test_body_is_its_own_mirror_image_about_y0(name, resolution):
    vertices, tets = np_mesh(body(name, resolution))
    index = {tuple(v): i for i, v in enumerate(vertices.tolist())}
    mirror = np.array([index[(x, -y, z)] for x, y, z in vertices.tolist()])
    assert {tuple(sorted(t)) for t in mirror[tets].tolist()} == {
        tuple(sorted(t)) for t in tets.tolist()}


def test_body_dimensions():
    for resolution in ("high", "max"):
        vertices, _ = np_mesh(M.caterpillar(resolution))
        size = vertices.max(axis=0) - vertices.min(axis=0)
        np.testing.assert_allclose(size, [0.30, 0.05, 0.055], rtol=0.1)
        vertices, _ = np_mesh(M.lozenge(resolution))
        size = vertices.max(axis=0) - vertices.min(axis=0)
        np.testing.assert_allclose(size, [0.20, 0.10, 0.04], rtol=0.12)


@pytest.mark.parametrize("resolution", M.RESOLUTIONS[1:])
def test_caterpillar_rests_on_five_pairs_of_legs_none_under_the_head(resolution):
    mesh = body("caterpillar", resolution)
    vertices, _ = np_mesh(mesh)
    pitch = PITCH["caterpillar"][resolution]
    ground = vertices[vertices[:, 2] == 0]
    # Cubes standing on the ground (their bottom triangles), clustered along x.
    faces = vertices[np.asarray(mesh.faces)]
    bottom = faces[np.all(faces[:, :, 2] == 0, axis=1)].mean(axis=1)
    xs = np.unique(np.floor(bottom[:, 0] / pitch).astype(int))
    clusters = np.split(xs, np.flatnonzero(np.diff(xs) > 1) + 1)
    assert len(clusters) == 5
    assert ground[:, 0].max() < 0.25 * shapes.CATERPILLAR_LENGTH  # front quarter: no legs
    assert (ground[:, 1] > 0).any() and (ground[:, 1] < 0).any()  # left and right legs


def test_caterpillar_segments_are_visible_at_high_resolutions():
    seg = shapes.CATERPILLAR_LENGTH / shapes.CATERPILLAR_SEGMENTS
    for resolution in ("high", "max"):
        vertices, _ = np_mesh(body("caterpillar", resolution))
        half_width = lambda x: np.abs(vertices[np.abs(vertices[:, 0] - x) < 1e-6, 1]).max()
        planes = np.unique(vertices[:, 0])
        nearest = lambda x: planes[np.argmin(np.abs(planes - x))]
        x0 = -0.5 * shapes.CATERPILLAR_LENGTH
        necks = [half_width(nearest(x0 + k * seg)) for k in range(2, 7)]
        bulges = [half_width(nearest(x0 + (k + 0.5) * seg)) for k in range(2, 6)]
        assert np.mean(necks) < np.mean(bulges)


def test_unknown_resolution_raises():
    with pytest.raises(ValueError, match="resolution"):
        M.caterpillar("ultra")
    with pytest.raises(ValueError, match="resolution"):
        M.lozenge("lowest")


# -------------------------------------------------------------------- muscles
def relative(mesh, points):
    vertices, _ = np_mesh(mesh)
    lo, hi = vertices.min(axis=0), vertices.max(axis=0)
    return (points - lo) / (hi - lo), hi - lo


@pytest.mark.parametrize("resolution", M.RESOLUTIONS)
def test_gait_muscle_layouts(resolution):
    mesh = body("caterpillar", resolution)
    vertices, _ = np_mesh(mesh)
    pitch = PITCH["caterpillar"][resolution]
    surface = set(M.surface_vertices(mesh).tolist())
    fixed, initial = M.gait_material_muscles(mesh), M.gait_muscle_initial(mesh)
    assert fixed.shape == (8, 2) and initial.shape == (10, 2)
    assert fixed.dtype == np.int32 and initial.dtype == np.int32
    for pairs in (fixed, initial):
        assert np.all(pairs[:, 0] != pairs[:, 1])
        assert len({tuple(p) for p in pairs.tolist()}) == len(pairs)
        assert set(pairs.ravel().tolist()) <= surface
        assert M.mirror_pairs_error(mesh, pairs) < 1e-6
    np.testing.assert_array_equal(initial[:8], fixed)
    ends = vertices[fixed]  # (8, 2, 3)
    left, right = ends[:4], ends[4:]
    assert np.all(left[..., 1] > 0) and np.all(right[..., 1] < 0)
    mirrored = right * np.array([1.0, -1.0, 1.0])
    assert np.abs(mirrored - left).max() <= pitch
    # Front to back, along the flank (mostly along x), about one segment long, low down.
    centres = left[:, :, 0].mean(axis=1)
    assert np.all(np.diff(centres) < 0)
    span = left[:, 1] - left[:, 0]
    segment = shapes.CATERPILLAR_LENGTH / shapes.CATERPILLAR_SEGMENTS
    assert np.all(span[:, 0] > 0.5 * segment) and np.all(span[:, 0] < 1.5 * segment)
    assert np.all(np.abs(span[:, 0]) > 2 * np.linalg.norm(span[:, 1:], axis=1))
    assert np.all(left[..., 2] <= shapes.CATERPILLAR_LEG_HEIGHT + 0.5 * shapes.CATERPILLAR_HEIGHT)
    # The dorsal pair lies on the midline, on top.
    back = vertices[initial[8:]]
    assert np.all(back[..., 1] == 0)
    assert np.all(back[..., 2] > 0.8 * vertices[:, 2].max())


def test_muscle_layouts_are_the_same_at_every_resolution():
    for coarse, fine in zip(M.RESOLUTIONS[:-1], M.RESOLUTIONS[1:], strict=True):
        a, b = body("caterpillar", coarse), body("caterpillar", fine)
        u_a, _ = relative(a, np_mesh(a)[0][M.gait_muscle_initial(a)])
        u_b, size = relative(b, np_mesh(b)[0][M.gait_muscle_initial(b)])
        assert np.abs((u_a - u_b) * size).max() <= 1.5 * PITCH["caterpillar"][coarse]


def test_muscles_to_mesh_moves_by_relative_position():
    fine, coarse = body("caterpillar", "high"), body("caterpillar", "medlow")
    pairs = M.gait_muscle_initial(fine)
    moved = M.muscles_to_mesh(pairs, fine, coarse)
    assert moved.shape == (10, 2) and moved.dtype == np.int32
    assert np.all(moved[:, 0] != moved[:, 1])
    assert set(moved.ravel().tolist()) <= set(M.surface_vertices(coarse).tolist())
    u_fine, _ = relative(fine, np_mesh(fine)[0][pairs])
    u_coarse, size = relative(coarse, np_mesh(coarse)[0][moved])
    assert np.abs((u_fine - u_coarse) * size).max() <= 1.5 * PITCH["caterpillar"]["medlow"]
    # Moving to the same mesh changes nothing.
    np.testing.assert_array_equal(M.muscles_to_mesh(pairs, fine, fine), pairs)


def test_muscles_to_mesh_separates_ends_that_collapse():
    fine, coarse = M.box(8, 2, 2, cell=0.01), M.box(2, 1, 1, cell=0.04)
    vertices, _ = np_mesh(fine)
    a = M.nearest_vertex(fine, [0.0, 0.0, 0.0])
    b = M.nearest_vertex(fine, [0.01, 0.0, 0.0])  # both map near the coarse corner
    moved = M.muscles_to_mesh(np.array([[a, b]]), fine, coarse)
    assert moved[0, 0] != moved[0, 1]


def test_mirror_pairs_error_measures_asymmetry():
    mesh = body("caterpillar", "med")
    pairs = M.gait_material_muscles(mesh)
    assert M.mirror_pairs_error(mesh, pairs) < 1e-6
    one_sided = M.mirror_pairs_error(mesh, pairs[:4])  # left side only
    vertices, _ = np_mesh(mesh)
    width = np.ptp(vertices[:, 1])
    # Each left muscle is ~2|y| from its missing mirror image: about the body width.
    assert one_sided == pytest.approx(2 * np.abs(vertices[pairs[:4], 1]).mean() / width, rel=0.3)
    assert M.mirror_pairs_error(mesh, pairs[4:]) == pytest.approx(one_sided, rel=1e-6)


def test_muscle_pairs_are_validated():
    mesh = body("caterpillar", "low")
    n = mesh.max_vertices
    with pytest.raises(ValueError, match=r"pairs\[1\].*out of range"):
        M.muscles_to_mesh(np.array([[0, 1], [2, n]]), mesh, mesh)
    with pytest.raises(ValueError, match="both ends"):
        M.mirror_pairs_error(mesh, np.array([[3, 3]]))
    with pytest.raises(ValueError, match="shape"):
        M.mirror_pairs_error(mesh, np.array([1, 2, 3]))
    padded = M.pad(mesh, n + 4, mesh.max_tets)
    with pytest.raises(ValueError, match="padded"):
        M.mirror_pairs_error(padded, np.array([[0, n + 1]]))


def test_nearest_vertex():
    mesh = M.box(2, 2, 2, cell=0.1)
    vertices, _ = np_mesh(mesh)
    np.testing.assert_array_equal(M.nearest_vertex(mesh, vertices + 0.01), np.arange(27))
    centre = M.nearest_vertex(mesh, [0.1, 0.1, 0.1])
    assert np.allclose(vertices[centre], 0.1)
    surface = M.surface_vertices(mesh)
    assert centre not in surface  # the centre is the only interior vertex
    on_surface = M.nearest_vertex(mesh, [[0.1, 0.1, 0.1]], candidates=surface)
    assert on_surface[0] in surface
    with pytest.raises(ValueError, match="candidates"):
        M.nearest_vertex(mesh, [0, 0, 0], candidates=[99])


# -------------------------------------------------------------------- hanging nodes
def two_tets():
    vertices = np.array([[0, 0, 0], [1, 0, 0], [0, 1, 0], [0.2, 0.3, 1.0], [0.3, 0.2, -1.0]])
    return vertices * 0.1, [[0, 1, 2, 3], [0, 2, 1, 4]]


def divide(vertices, tets, which, midpoints):
    """Midpoint-subdivide tet `which` into 8, reusing midpoints; ties for hanging nodes."""
    vertices, tets = list(map(tuple, vertices)), [tuple(t) for t in tets]
    v = tets.pop(which)

    def mid(a, b):
        key = (min(a, b), max(a, b))
        if key not in midpoints:
            midpoints[key] = len(vertices)
            vertices.append(tuple(0.5 * (np.array(vertices[a]) + np.array(vertices[b]))))
        return midpoints[key]

    m = {(i, j): mid(v[i], v[j]) for i in range(4) for j in range(i + 1, 4)}
    e = lambda i, j: m[(min(i, j), max(i, j))]
    for i in range(4):
        others = [j for j in range(4) if j != i]
        tets.append((v[i], *(e(i, j) for j in others)))
    a, b = e(0, 3), e(1, 2)  # octahedron cut along the diagonal m03 - m12
    ring = [e(0, 1), e(0, 2), e(2, 3), e(1, 3)]
    tets += [(a, b, ring[k], ring[(k + 1) % 4]) for k in range(4)]

    def chain(p, q):  # the vertices along segment (p, q), through earlier midpoints
        h = midpoints.get((min(p, q), max(p, q)))
        return [p, q] if h is None else chain(p, h) + chain(h, q)[1:]

    # A midpoint hangs while a tet still has (part of) its segment on an undivided edge.
    chains = [(set(t), set(chain(t[i], t[j]))) for t in tets for i in range(4)
              for j in range(i + 1, 4)]
    ties = [(h, x, y) for (x, y), h in midpoints.items()
            if any(x in c and y in c and h not in t for t, c in chains)]
    return np.array(vertices), np.array(tets), np.array(ties).reshape(-1, 3)


def hanging_mesh(depth):
    vertices, tets = two_tets()
    midpoints = {}
    vertices, tets, ties = divide(vertices, tets, 0, midpoints)
    if depth == 2:
        corner = 1  # the corner tet at v0 of the divided tet (row 0 is the other tet)
        assert tets[corner, 0] == 0 and 4 not in tets[corner]
        vertices, tets, ties = divide(vertices, tets, corner, midpoints)
    return M.TetMesh.build(vertices, tets, ties)


def on_triangles(point, triangles, tol=1e-6) -> bool:
    """Whether a point lies on one of the triangles `f[n, 3, 3]`."""
    for a, b, c in triangles:
        normal = np.cross(b - a, c - a)
        if abs(np.dot(point - a, normal)) > tol * np.linalg.norm(normal):
            continue
        signs = [np.dot(np.cross(q - p, point - p), normal) for p, q in ((a, b), (b, c), (c, a))]
        if min(signs) >= -tol * np.dot(normal, normal):
            return True
    return False


@pytest.mark.parametrize("depth,num_ties", [(1, 3), (2, 8)])
def test_surface_with_hanging_nodes_is_watertight(depth, num_ties):
    mesh = hanging_mesh(depth)
    assert mesh.ties.shape[0] == num_ties
    M.validate(mesh)
    vertices, tets = two_tets()
    undivided = trimesh.Trimesh(vertices, np.asarray(M.surface(M.TetMesh.build(vertices,
                                                                                tets)).faces))
    total = signed_volumes(*np_mesh(mesh)).sum()
    assert total == pytest.approx(signed_volumes(vertices, tets).sum(), rel=1e-6)
    surf = check_surface(mesh, total)
    assert surf.area == pytest.approx(undivided.area, rel=1e-6)
    # No face inside: every surface vertex lies on the boundary of the two-tet union.
    assert all(on_triangles(p, undivided.triangles) for p in surf.vertices)
    # A deformed frame (scaled by 2) gives the scaled surface.
    scaled = M.surface(mesh, positions=2 * np.asarray(mesh.vertices))
    assert scaled.is_watertight and scaled.volume == pytest.approx(8 * total, rel=1e-5)
    # Padding does not change the surface.
    padded = M.pad(mesh, mesh.max_vertices + 5, mesh.max_tets + 3)
    assert M.surface(padded).volume == pytest.approx(total, rel=1e-6)


# -------------------------------------------------------------------- files
def test_save_stl_round_trip(tmp_path):
    mesh = body("caterpillar", "low")
    path = tmp_path / "caterpillar.stl"
    M.save_stl(mesh, path)  # millimetres by default, and the header says so
    loaded = trimesh.load(path, force="mesh")
    assert loaded.is_watertight
    volume = signed_volumes(*np_mesh(mesh)).sum()  # m^3
    assert loaded.volume == pytest.approx(1e9 * volume, rel=1e-5)
    assert mesh_io.stl_unit(path) == "mm"
    rest = np.asarray(mesh.vertices)[np.asarray(mesh.vertex_mask)]
    np.testing.assert_allclose(loaded.extents, 1000 * np.ptp(rest, axis=0), rtol=1e-5)
    M.save_stl(mesh, tmp_path / "metres.stl", unit="m")
    assert mesh_io.stl_unit(tmp_path / "metres.stl") == "m"
    assert trimesh.load(tmp_path / "metres.stl", force="mesh").volume == \
        pytest.approx(volume, rel=1e-5)
    with pytest.raises(ValueError, match="unit must be one of .* got 'inch'"):
        M.save_stl(mesh, tmp_path / "never.stl", unit="inch")
    hanging = tmp_path / "hanging.stl"
    M.save_stl(hanging_mesh(2), hanging)
    assert trimesh.load(hanging, force="mesh").is_watertight


def test_save_vtu_and_pvd(tmp_path):
    mesh = M.pad(M.box(2, 1, 1, cell=0.1), 20, 15)
    speed = np.arange(20, dtype=np.float64)
    paths = []
    for step in range(2):
        path = tmp_path / f"frame_{step}.vtu"
        positions = np.asarray(mesh.vertices) + [0.0, 0.0, 0.01 * step]
        M.save_vtu(mesh, path, positions=positions, point_data={"speed": speed})
        paths.append(path)
    read = meshio.read(paths[1])
    real = np.asarray(mesh.vertex_mask)
    np.testing.assert_allclose(read.points, np.asarray(mesh.vertices)[real] + [0, 0, 0.01],
                               atol=1e-7)
    np.testing.assert_array_equal(read.cells_dict["tetra"],
                                  np.asarray(mesh.tets)[np.asarray(mesh.tet_mask)])
    np.testing.assert_array_equal(read.point_data["speed"], speed[real])
    pvd = tmp_path / "run.pvd"
    M.save_pvd(paths, [0.0, 0.5], pvd)
    sets = ElementTree.parse(pvd).getroot().find("Collection").findall("DataSet")
    assert [(d.get("file"), float(d.get("timestep"))) for d in sets] == [
        ("frame_0.vtu", 0.0), ("frame_1.vtu", 0.5)]
    with pytest.raises(ValueError, match="times"):
        M.save_pvd(paths, [0.0], pvd)
    with pytest.raises(ValueError, match="point_data"):
        M.save_vtu(mesh, paths[0], point_data={"speed": speed[:3]})


def test_from_surface_voxelises_a_sphere(tmp_path):
    sphere = trimesh.creation.icosphere(subdivisions=2, radius=0.1)
    mesh = M.from_surface(sphere, pitch=0.02)
    M.validate(mesh)
    vertices, tets = np_mesh(mesh)
    volume = signed_volumes(vertices, tets).sum()
    assert volume == pytest.approx(4 / 3 * np.pi * 0.1**3, rel=0.15)
    assert tet_components(tets) == 1
    check_surface(mesh, volume)
    assert np.all(np.linalg.norm(vertices, axis=1) < 0.1 + 0.02 * np.sqrt(3))
    path = tmp_path / "sphere.stl"
    sphere.export(path)
    from_file = M.from_surface(path, pitch=0.02, tets_per_cube=6)
    assert signed_volumes(*np_mesh(from_file)).sum() == pytest.approx(volume, rel=1e-6)


def test_from_surface_rejects_bad_surfaces():
    sphere = trimesh.creation.icosphere(subdivisions=2, radius=0.1)
    open_surface = trimesh.Trimesh(sphere.vertices, sphere.faces[5:], process=False)
    with pytest.raises(ValueError, match="not closed"):
        M.from_surface(open_surface, pitch=0.02)
    faces = np.array(sphere.faces)
    faces[:10] = faces[:10, ::-1]  # flipped faces: still closed, no longer consistent
    with pytest.raises(ValueError, match="winding"):
        M.from_surface(trimesh.Trimesh(sphere.vertices, faces, process=False), pitch=0.02)
    torus = trimesh.creation.torus(major_radius=0.1, minor_radius=0.02)
    with pytest.raises(ValueError, match="pitch 0.5"):
        M.from_surface(torus, pitch=0.5)  # the one cube's centre is in the hole
    with pytest.raises(ValueError, match="pitch"):
        M.from_surface(sphere, pitch=0.0)


# -------------------------------------------------------------------- validate
def replace(mesh, **arrays):
    return dataclasses.replace(mesh, **{k: np.asarray(v) for k, v in arrays.items()})


def test_validate_accepts_good_meshes():
    for mesh in (M.box(2, 2, 1, tets_per_cube=6), body("lozenge", "low"), hanging_mesh(2)):
        assert M.validate(mesh) is None
        padded = M.pad(mesh, mesh.max_vertices + 3, mesh.max_tets + 2)
        # Padding is never read, even when it holds garbage.
        vertices = np.asarray(padded.vertices).copy()
        vertices[-1] = np.nan
        assert M.validate(replace(padded, vertices=vertices)) is None
    assert M.validate(M.stack([M.box(1, 1, 1), M.box(1, 1, 1)])) is None


def test_validate_rejects_bad_meshes():
    mesh = M.box(2, 1, 1, cell=0.1)
    vertices, tets = np.asarray(mesh.vertices).copy(), np.asarray(mesh.tets).copy()

    bad = vertices.copy()
    bad[3, 1] = np.inf
    with pytest.raises(ValueError, match=r"vertices\[3\].*not finite"):
        M.validate(replace(mesh, vertices=bad))

    bad = tets.copy()
    bad[4, 2] = len(vertices)
    with pytest.raises(ValueError, match=r"tets\[4\].*out of range"):
        M.validate(replace(mesh, tets=bad))

    padded = M.pad(mesh, len(vertices) + 1, len(tets))
    bad = np.asarray(padded.tets).copy()
    bad[2, 0] = len(vertices)  # the padded vertex row
    with pytest.raises(ValueError, match=r"tets\[2\].*padded"):
        M.validate(replace(padded, tets=bad))

    bad = tets.copy()
    bad[5] = bad[5, [0, 1, 3, 2]]
    with pytest.raises(ValueError, match=r"tets\[5\].*inverted"):
        M.validate(replace(mesh, tets=bad))

    flat = M.TetMesh.build([[0, 0, 0], [1, 0, 0], [0, 1, 0], [1, 1, 1e-9]], [[0, 1, 2, 3]])
    with pytest.raises(ValueError, match=r"tets\[0\].*degenerate"):
        M.validate(flat)

    bad = tets.copy()
    bad[6, 3] = bad[6, 0]
    with pytest.raises(ValueError, match=r"tets\[6\].*repeats a vertex"):
        M.validate(replace(mesh, tets=bad))

    doubled = np.concatenate([tets, tets[[7]][:, [1, 0, 3, 2]]])
    with pytest.raises(ValueError, match=rf"tets\[{len(tets)}\] .*duplicates mesh.tets\[7\]"):
        M.validate(replace(mesh, tets=doubled, tet_mask=np.ones(len(doubled), bool)))

    good = hanging_mesh(1)
    ties = np.asarray(good.ties).copy()
    ties[1, 2] = good.max_vertices + 7
    with pytest.raises(ValueError, match=r"ties\[1\].*out of range"):
        M.validate(replace(good, ties=ties))
    ties = np.asarray(good.ties).copy()
    ties[2, 0] = ties[0, 0]  # a hanging node tied to an edge it is not the middle of
    with pytest.raises(ValueError, match=r"ties\[2\].*midpoint"):
        M.validate(replace(good, ties=ties))
