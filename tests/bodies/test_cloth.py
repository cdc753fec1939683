"""Cloth: the T-shirt simulated with Newton on a running body stays outside the skin, barely stretches,
keeps its topology and UVs, and resumes from its per-frame cache."""

from __future__ import annotations

import numpy as np
import pytest
import torch

from invisible.bodies import BodyInputError, phenotype_tensor, run_cycle, ten_people, tshirt
from invisible.bodies.cloth import (
    ClothError,
    ClothFrames,
    ClothSettings,
    cloth_report,
    edge_strain,
    project_outside,
    simulate_garment,
    simulate_motion,
)
from invisible.bodies.motion import Motion

FRAMES = 3  # the first frames of a 30-frame running cycle (42.9 fps): enough for the arms to swing
CHEAP = ClothSettings(substeps=2, iterations=4)  # cache and resume tests only


def _first_frames(frames: int) -> Motion:
    m = run_cycle(30)
    return Motion(m.name, m.angles[:frames], m.translation[:frames], m.fps)


@pytest.fixture(scope="module")
def person():
    return phenotype_tensor(ten_people(seed=0)[:1])


@pytest.fixture(scope="module")
def running(body_model, person):
    """(ClothFrames, bodies (T, V, 3)) of the T-shirt over the first frames of the running cycle."""
    return simulate_motion(body_model, person, _first_frames(FRAMES), progress=False)


def test_edge_strain_of_a_stretched_triangle():
    rest = torch.tensor([[0.0, 0.0, 0.0], [0.1, 0.0, 0.0], [0.0, 0.2, 0.0]])
    faces = torch.tensor([[0, 1, 2]])
    moved = torch.stack([rest, 1.1 * rest, rest * torch.tensor([1.0, 0.5, 1.0])])
    strain = edge_strain(moved, rest, faces)  # edges sorted: (0, 1), (0, 2), (1, 2)
    assert strain.shape == (3, 3)
    assert torch.allclose(strain[0], torch.zeros(3), atol=1e-6)
    assert torch.allclose(strain[1], torch.full((3,), 0.1), atol=1e-6)
    assert strain[2, 0] == pytest.approx(0.0, abs=1e-6) and strain[2, 1] == pytest.approx(-0.5, abs=1e-6)
    with pytest.raises(BodyInputError, match="expected \\(T, G, 3\\)"):
        edge_strain(rest, rest, faces)


def test_settings_and_inputs_are_checked(body_model):
    with pytest.raises(BodyInputError, match="substeps/iterations: expected >= 1"):
        ClothSettings(substeps=0)
    with pytest.raises(BodyInputError, match="density_kg_m2: expected a positive value"):
        ClothSettings(density_kg_m2=0.0)
    g = tshirt(body_model)
    with pytest.raises(BodyInputError, match="body_vertices: expected \\(T, V, 3\\)"):
        simulate_garment(torch.zeros(10, 3), body_model.faces, g, 30.0)
    with pytest.raises(BodyInputError, match="fps: expected a positive frame rate"):
        simulate_garment(torch.zeros(1, 20000, 3), body_model.faces, g, 0.0)
    with pytest.raises(BodyInputError, match="garment: cut from a body with more than 100 vertices"):
        simulate_garment(torch.zeros(1, 100, 3), body_model.faces, g, 30.0)


@pytest.mark.slow
def test_running_tshirt_stays_outside_the_body_and_barely_stretches(body_model, running):
    sim, bodies = running
    g = tshirt(body_model)
    assert sim.vertices.shape == (FRAMES, g.num_vertices, 3) and sim.num_frames == FRAMES
    assert torch.equal(sim.faces, g.faces.cpu()) and torch.equal(sim.uv, g.uv.cpu())  # topology and UVs kept
    skinned = g.vertices(bodies, body_model.faces, resolve=True)  # (T, G, 3)
    assert torch.allclose(sim.vertices[0], skinned[0], atol=1e-5)  # starts as the skinned garment
    # UV seams stay welded: the copies of one body vertex move together.
    order = torch.argsort(g.body_vertex.cpu())
    bv = g.body_vertex.cpu()[order]
    pair = torch.nonzero(bv[1:] == bv[:-1])[:, 0]
    assert pair.numel() > 0  # the T-shirt has seams
    assert torch.equal(sim.vertices[:, order[pair]], sim.vertices[:, order[pair + 1]])
    report = cloth_report(sim, bodies, body_model.faces)
    print(
        f"\ncloth: {g.num_vertices} vertices, {FRAMES} frames, {report.mean_frame_time_s:.2f} s/frame, "
        f"max penetration {1000 * report.max_penetration_m:.2f} mm, max stretch "
        f"{100 * report.max_stretch:.2f} % (99th percentile {100 * report.p99_stretch:.2f} %), mean |strain| "
        f"{100 * report.mean_abs_strain:.3f} %"
    )
    assert report.max_penetration_m < 0.003  # no vertex more than 3 mm inside the skin in any frame
    assert report.max_stretch < 0.10 and report.p99_stretch < 0.05 and report.mean_abs_strain < 0.01
    assert report.mean_frame_time_s > 0 and bool((sim.frame_time_s[1:] > 0).all())
    # It is simulated, not the skinned garment again, and it still follows the body.
    gap = (sim.vertices[-1] - skinned[-1]).norm(dim=-1)
    assert float(gap.mean()) > 0.001 and float(gap.max()) < 0.05
    assert bool(torch.isfinite(sim.vertices).all())


@pytest.mark.slow
def test_cache_resumes_where_it_stopped(body_model, person, tmp_path):
    cache = tmp_path / "cloth"
    first, _ = simulate_motion(
        body_model, person, _first_frames(2), settings=CHEAP, cache_dir=cache, progress=False
    )
    assert sorted(p.name for p in cache.glob("frame_*.npz")) == ["frame_00000.npz", "frame_00001.npz"]
    more, _ = simulate_motion(
        body_model, person, _first_frames(3), settings=CHEAP, cache_dir=cache, progress=False
    )
    assert torch.equal(more.vertices[:2], first.vertices)  # read back, not redone
    assert torch.equal(more.frame_time_s[:2], first.frame_time_s)
    whole, _ = simulate_motion(body_model, person, _first_frames(3), settings=CHEAP, progress=False)
    np.testing.assert_allclose(
        more.vertices.numpy(), whole.vertices.numpy(), atol=1e-5
    )  # resumed == whole run
    with pytest.raises(ClothError, match="holds a different cloth simulation"):
        simulate_motion(
            body_model,
            person,
            _first_frames(2),
            settings=ClothSettings(substeps=3),
            cache_dir=cache,
            progress=False,
        )


def test_report_finds_a_garment_pushed_into_the_body(body_model, person):
    """The penetration check itself: the skinned T-shirt moved 1 cm inward along the body normals."""
    from invisible.bodies import pose_bodies, vertex_normals

    m = _first_frames(2)
    with torch.no_grad():
        bodies = pose_bodies(body_model, person.expand(2, -1), m.angles, m.translation).vertices
        g = tshirt(body_model)
        skinned = g.vertices(bodies, body_model.faces)  # 6 mm outside
        inward = skinned - 0.016 * vertex_normals(bodies, body_model.faces)[:, g.body_vertex]  # 1 cm inside
    frames = ClothFrames(
        torch.stack([skinned[0], inward[1]]),
        g.faces,
        g.uv,
        m.fps,
        torch.tensor([0.0, 1.0], dtype=torch.float64),
    )
    report = cloth_report(frames, bodies, body_model.faces)
    assert report.penetration_m[0] < 0.001  # the skinned garment: outside (up to skin folds)
    assert 0.007 < report.penetration_m[1] < 0.03 and report.max_penetration_m == report.penetration_m[1]
    assert report.max_stretch > 0.05  # offsetting along converging normals distorts it: the check sees that
    assert report.mean_frame_time_s == 1.0
    with pytest.raises(BodyInputError, match="expected 2 frames, got 1"):
        cloth_report(frames, bodies[:1], body_model.faces)


def _two_spheres() -> tuple[torch.Tensor, torch.Tensor]:
    """Two unit spheres overlapping by 0.8 (centres at x = -0.6 and 0.6) as one self-intersecting mesh."""
    import trimesh

    s = trimesh.creation.icosphere(subdivisions=3, radius=1.0)
    sv = torch.tensor(s.vertices, dtype=torch.float32)
    sf = torch.tensor(s.faces, dtype=torch.int64)
    return torch.cat([sv - torch.tensor([0.6, 0.0, 0.0]), sv + torch.tensor([0.6, 0.0, 0.0])]), torch.cat(
        [sf, sf + sv.shape[0]]
    )


def test_report_tells_inside_by_the_winding_number_where_the_body_intersects_itself():
    """A point inside the left sphere, 5 cm from the right sphere's surface buried in it: the normal sign
    calls it outside (its closest surface is the buried one, seen from behind); the report counts it 5 cm
    deep. A point inside both spheres and one outside both are reported right too."""
    from invisible.bodies import signed_distance

    v, f = _two_spheres()
    outside = torch.tensor([[3.0, 0.0, 0.0], [3.0, 0.1, 0.0], [3.0, 0.0, 0.1]])
    beside_buried = torch.tensor([[-0.45, 0.0, 0.0], [3.0, 0.1, 0.0], [3.0, 0.0, 0.1]])
    in_both = torch.tensor([[3.0, 0.0, 0.0], [0.0, 0.0, 0.79], [3.0, 0.0, 0.1]])  # 1 cm under the crease
    frames = ClothFrames(
        torch.stack([outside, beside_buried, in_both]), torch.tensor([[0, 1, 2]]), torch.zeros(3, 2), 30.0,
        torch.tensor([0.0, 1.0, 1.0], dtype=torch.float64),
    )
    assert float(signed_distance(beside_buried[:1], v, f)) == pytest.approx(0.05, abs=1e-3)  # "outside"
    report = cloth_report(frames, v.expand(3, -1, -1), f)
    assert report.penetration_m[0] == 0.0
    assert report.penetration_m[1] == pytest.approx(0.05, abs=1e-3)
    assert 0.003 < report.penetration_m[2] < 0.012
    assert report.max_penetration_m == report.penetration_m[1]
    assert report.mean_projected == 0.0 and report.max_projection_m == 0.0  # not recorded


def test_projection_moves_particles_out_and_stops_them_moving_in():
    """Particles inside one sphere and inside both go out to 1.25 x the clearance; their velocity into
    the body (relative to the skin's, here 0.2 m/s outward along x) is removed, the rest of it kept; a
    particle outside keeps its place and its velocity, even towards the body."""
    from invisible.bodies import signed_distance

    v, f = _two_spheres()
    q = np.array([[-1.5, 0.0, 0.0], [0.0, 0.0, 0.7], [2.0, 0.0, 0.0]], dtype=np.float32)
    qd = np.array([[1.0, 0.5, 0.0], [0.0, 0.3, -2.0], [-1.0, 0.0, 0.0]], dtype=np.float32)
    skin = np.tile(np.array([[0.2, 0.0, 0.0]], dtype=np.float32), (v.shape[0], 1))
    out, vel, moved, move = project_outside(q, qd, v.numpy(), skin, f, clearance=0.02)
    assert moved == 2 and move == pytest.approx(float(np.linalg.norm(out[1] - q[1])))
    sd = signed_distance(torch.from_numpy(out), v, f, sign="winding")
    assert bool((sd[:2] > 0.015).all()) and bool((sd[:2] < 0.03).all()), sd
    np.testing.assert_array_equal(out[2], q[2])
    np.testing.assert_array_equal(vel[2], qd[2])
    n0 = (out[0] - q[0]) / np.linalg.norm(out[0] - q[0])  # about -x: out of the left sphere
    assert n0[0] < -0.99
    assert float((vel[0] - skin[0]) @ n0) == pytest.approx(0.0, abs=1e-5)  # moves with the skin along n
    tangential = qd[0] - float(qd[0] @ n0) * n0
    np.testing.assert_allclose(vel[0] - float(vel[0] @ n0) * n0, tangential, atol=1e-5)
    n1 = (out[1] - q[1]) / np.linalg.norm(out[1] - q[1])  # up, out of the overlap
    assert n1[2] > 0.9 and float((vel[1] - skin[0]) @ n1) == pytest.approx(0.0, abs=1e-5)


@pytest.mark.slow
def test_simulation_goes_on_from_outside_a_body_that_swells_into_the_cloth(body_model, person):
    """The body swells 15 mm along its normals in one frame, through the T-shirt (6 mm off the skin): with
    the per-frame projection the cloth ends outside it, without it the solver leaves it inside."""
    from invisible.bodies import pose_bodies, vertex_normals

    m = _first_frames(1)
    with torch.no_grad():
        body = pose_bodies(body_model, person, m.angles, m.translation).vertices[0]
        swollen = body + 0.015 * vertex_normals(body[None], body_model.faces)[0]
    bodies = torch.stack([body, swollen])
    g = tshirt(body_model)
    once = {"substeps": 1, "iterations": 1}
    kept = simulate_garment(bodies, body_model.faces, g, 30.0, ClothSettings(**once), progress=False)
    free = simulate_garment(
        bodies, body_model.faces, g, 30.0, ClothSettings(**once, project_clearance_m=0.0), progress=False
    )
    inside = cloth_report(free, bodies, body_model.faces)
    report = cloth_report(kept, bodies, body_model.faces)
    print(f"\nswollen: {1000 * inside.penetration_m[1]:.1f} mm inside without the projection, "
          f"{int(kept.projected[1])} particles moved, by up to {1000 * report.max_projection_m:.1f} mm")
    assert inside.penetration_m[1] > 0.005 and free.projected.tolist() == [0, 0]
    assert report.max_penetration_m == 0.0 and int(kept.projected[1]) > 100
    assert 0.005 < report.max_projection_m < 0.03 and report.mean_projected == float(kept.projected[1])
