"""Dressed people on a motion: the pool is the gait's frames with a held-out block of phases, garment vertex
overrides replace the skinned geometry (same topology), and a simulated-T-shirt dataset draws the same
samples as the skinned one but renders the simulated cloth."""

from __future__ import annotations

import json
from dataclasses import asdict

import pytest
import torch
import yaml

from invisible._checks import UnknownNameError
from invisible.bodies import gait_frames, sample_people, tshirt
from invisible.data.dressed import (
    DressedConfig,
    DressedDatasetError,
    DressedMotion,
    DressedPeople,
    camera_light,
    create_dressed_dataset,
    draw_dressed_view,
    load_config,
    person_centre,
    pool_translation,
    pose_pool,
    pose_vertices,
    render_layers,
    sample_scene,
    split_pools,
)

MOTION = DressedMotion(frames=60, cycle_frames=30, warmup=5)


def test_motion_pool_is_the_gaits_frames_with_held_out_phases():
    cfg = DressedConfig(motion=MOTION, test_fraction=0.1)
    names, angles = pose_pool(cfg)
    m = gait_frames("run", 65, 30, dtype=torch.float64)
    assert names[0] == "run_005" and names[-1] == "run_064" and angles.shape[0] == 60
    assert torch.equal(angles, m.angles[5:]) and torch.equal(pool_translation(cfg), m.translation[5:])
    assert pool_translation(DressedConfig()) is None
    pools = split_pools(cfg)
    phase = {k: (5 + k) % 30 for k in range(60)}
    test_phases = {phase[k] for k in pools["test"]["poses"]}
    assert test_phases == {2, 3, 4}  # the last 3 (10 % of 30) phases of the pool's first cycle: frames 32-34
    assert not test_phases & {phase[k] for k in pools["train"]["poses"]}  # no test body pose in training
    assert len(pools["test"]["poses"]) == 6 and len(pools["train"]["poses"]) == 54  # both cycles
    for i in range(40):
        v = draw_dressed_view(cfg, i)
        assert v.person in pools[v.split]["people"] and v.pose in pools[v.split]["poses"]
        assert v.pose_name == names[v.pose]
    # A pool shorter than the cycle still holds out its last frames.
    short = split_pools(DressedConfig(motion=DressedMotion(frames=4, warmup=1), test_fraction=0.25))
    assert short["test"]["poses"] == [3] and short["train"]["poses"] == [0, 1, 2]


def test_motion_settings_are_checked_and_read_back(tmp_path):
    assert DressedMotion(gait="running").gait == "run" and DressedMotion(gait="walking").gait == "walk"
    with pytest.raises(DressedDatasetError, match="motion.gait: unknown gait 'dance'"):
        DressedMotion(gait="dance")
    with pytest.raises(UnknownNameError, match="unknown motion.garment .*'draped'; choose one of skinned"):
        DressedMotion(garment="draped")
    with pytest.raises(DressedDatasetError, match="expected frames >= 2"):
        DressedMotion(frames=1)
    with pytest.raises(DressedDatasetError, match="motion: unknown settings \\['fps'\\]"):
        DressedConfig(motion={"fps": 30})
    cfg = DressedConfig(image_size=(64, 64), motion=DressedMotion(garment="simulated", frames=8))
    (tmp_path / "config.yaml").write_text(yaml.safe_dump({"command": "dataset dressed", **asdict(cfg)}))
    back = load_config(tmp_path)
    assert back.motion == cfg.motion and back.image_size == (64, 64)


def test_garment_vertex_override_replaces_the_skinned_tshirt(body_model):
    cfg = DressedConfig(image_size=(64, 64), distance_m=(2.2, 2.6), backgrounds=1, random_poses=0)
    person = sample_people(1)[0]
    verts = pose_vertices(body_model, person, pose_pool(cfg)[1][0][None])
    camera, light = camera_light(person_centre(verts), 0.0, 0.0, 2.4, cfg, 0.5, 0.4)
    g = tshirt(body_model)
    skinned = g.vertices(verts, body_model.faces)  # (1, G, 3)
    plain = render_layers(body_model, person, verts, camera, light)
    same = render_layers(body_model, person, verts, camera, light, garment_vertices={"tshirt": skinned})
    assert torch.equal(same.shade, plain.shade) and torch.equal(same.base, plain.base)
    # The shirt 3 cm further out at the front (towards the camera at azimuth 0, -Y) changes its pixels.
    moved = render_layers(
        body_model, person, verts, camera, light,
        garment_vertices={"tshirt": skinned + torch.tensor([0.0, -0.03, 0.0])},
    )
    changed = (moved.shade[:, 0] - plain.shade[:, 0]).abs()
    assert int((changed > 0.05).sum()) >= 5
    expected = f"garment_vertices\\['tshirt'\\]: expected \\(1, {g.num_vertices}, 3\\)"
    with pytest.raises(DressedDatasetError, match=expected):
        render_layers(body_model, person, verts, camera, light, garment_vertices={"tshirt": skinned[:, :10]})
    with pytest.raises(DressedDatasetError, match="unknown garment 'hat'"):
        render_layers(body_model, person, verts, camera, light, garment_vertices={"hat": skinned})


TINY = {
    "image_size": (64, 64),
    "distance_m": (2.2, 2.6),
    "backgrounds": 1,
    "num_people": 2,
    "test_people": 1,
    "test_fraction": 0.25,
}


def _motion(garment: str) -> DressedMotion:
    return DressedMotion(frames=3, warmup=1, garment=garment, substeps=2, iterations=4)


@pytest.fixture(scope="module")
def skinned_and_simulated(tmp_path_factory):
    """The same 4 draws (2 people, 3 running frames after 1 of warm-up), skinned and simulated T-shirt."""
    root = tmp_path_factory.mktemp("dressed-motion")
    out = {}
    for garment in ("skinned", "simulated"):
        cfg = DressedConfig(**TINY, motion=_motion(garment))
        out[garment] = create_dressed_dataset(root / garment, 4, cfg, progress=False)
    return out


@pytest.mark.slow
def test_simulated_dataset_renders_the_simulated_tshirt(body_model, skinned_and_simulated):
    skin, sim = (DressedPeople(skinned_and_simulated[k], "all") for k in ("skinned", "simulated"))
    assert len(skin) == len(sim) == 4 and len(DressedPeople(sim.root, "test")) == 1
    g = tshirt(body_model)
    cfg = load_config(sim.root)
    assert cfg.motion.garment == "simulated"
    checks = json.loads((sim.root / "cloth.json").read_text())
    assert set(checks["people"]) == {"0", "1"}
    s = checks["summary"]
    assert s["max_penetration_mm"] < 3.0 and s["mean_frame_time_s"] > 0
    # Strain is against the skinned T-shirt before it is pushed out of the skin's folds: the start (pushed
    # out) already stretches a few edges by up to ~17 %.
    assert s["max_stretch_percent"] < 20.0 and s["p99_stretch_percent"] < 5.0
    for i in range(4):
        a, b = skin.meta(i), sim.meta(i)
        keep = ("index", "seed", "split", "person", "pose", "azimuth_deg", "distance_m", "background")
        assert {k: a[k] for k in keep} == {k: b[k] for k in keep}  # the same draws
        assert (a["garment_geometry"], b["garment_geometry"]) == ("skinned", "simulated")
        assert skin.garment_vertices(i) is None
        shirt = sim.garment_vertices(i)["tshirt"]
        assert shirt.shape == (1, g.num_vertices, 3)  # the T-shirt's own topology
        view, person, verts, camera, light = sample_scene(body_model, cfg, sim.ids[i])
        gap = (shirt - g.vertices(verts, body_model.faces)).norm(dim=-1)
        assert float(gap.mean()) > 5e-4 and float(gap.max()) < 0.05  # simulated, and still on the body
        # The stored layers are the render of the simulated vertices, not of the skinned ones (a fresh render
        # may differ from the stored one at a few silhouette pixels, as in test_dressed.py).
        stored = sim[i]
        again = render_layers(body_model, person, verts, camera, light, garment_vertices={"tshirt": shirt})
        err_sim = float((again.shade[0, 0] - stored["shade"][0]).abs().mean())
        err_skin = float((skin[i]["shade"][0] - stored["shade"][0]).abs().mean())
        assert err_sim < 0.2 * err_skin and float((again.base[0] - stored["base"]).abs().mean()) < 0.1
    # A rerun resumes without simulating or rendering again.
    stamp = (sim.root / "cloth.json").stat().st_mtime_ns
    messages = []
    create_dressed_dataset(sim.root, 4, DressedConfig(**TINY, motion=_motion("simulated")), progress=False,
                           log=messages.append)
    assert "0 samples rendered" in messages[-1] and (sim.root / "cloth.json").stat().st_mtime_ns == stamp
