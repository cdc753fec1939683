"""The rendered people dataset: files, determinism, resume, keypoints on the person, gradients, and
the real test of realism: the pretrained network detects the rendered people."""

from __future__ import annotations

import json

import numpy as np
import pytest
import torch

from invisible.bodies import ten_people
from invisible.data.people import (
    LABELS,
    PeopleDatasetConfig,
    PeopleDatasetError,
    RenderedPeople,
    create_people_dataset,
    draw_view,
    render_view,
)
from invisible.pose import decode
from invisible.runs import RunConfigError

TINY = dict(image_size=(96, 112), resolve_folds=False, distance_m=(3.0, 3.5))


def test_files_resume_extend_and_determinism(tmp_path):
    cfg = PeopleDatasetConfig(seed=7, **TINY)
    rep = create_people_dataset(tmp_path / "a", 2, cfg, progress=False)
    assert (rep.rendered, rep.skipped) == (2, 0)
    root = rep.root
    for sub, ext in (("images", "png"), ("masks", "png"), ("labels", "png"), ("meta", "json")):
        assert sorted(p.name for p in (root / sub).iterdir()) == [f"00000.{ext}", f"00001.{ext}"]
    meta = json.loads((root / "meta" / "00000.json").read_text())
    assert len(meta["keypoints_px"]) == 18 and meta["image_size"] == [96, 112]
    assert (root / "split.json").is_file() and (root / "config.yaml").is_file()
    again = create_people_dataset(root, 2, cfg, progress=False)
    assert (again.rendered, again.skipped) == (0, 2)
    more = create_people_dataset(root, 3, cfg, progress=False)
    assert (more.rendered, more.skipped) == (1, 2)
    ds = RenderedPeople(root)
    assert len(ds) == 3
    s = ds[1]
    assert s["image"].shape == (3, 96, 112) and s["mask"].shape == (1, 96, 112)
    assert set(np.unique(s["labels"].numpy())) <= set(range(len(LABELS)))
    assert s["mask"].sum() > 0 and (s["labels"] == 1).sum() > 0  # T-shirt and skin both visible
    # Sample 1 does not depend on what came before it: render it alone in another folder.
    other = create_people_dataset(tmp_path / "b", 2, cfg, progress=False).root
    assert torch.equal(RenderedPeople(other)[1]["image"], s["image"])
    with pytest.raises(RunConfigError, match="another configuration"):
        create_people_dataset(root, 3, PeopleDatasetConfig(seed=8, **TINY), progress=False)


def test_views_are_deterministic_and_independent_of_count():
    cfg = PeopleDatasetConfig(seed=3)
    assert draw_view(cfg, 5) == draw_view(cfg, 5)
    assert draw_view(cfg, 5) != draw_view(cfg, 6)
    assert draw_view(cfg, 5) != draw_view(PeopleDatasetConfig(seed=4), 5)
    yaws = [draw_view(cfg, i).yaw_deg for i in range(40)]
    assert min(yaws) >= -35.0 and max(yaws) <= 35.0
    assert {draw_view(cfg, i).pose == "random" for i in range(40)} == {True, False}


def test_keypoints_land_on_the_person(body_model):
    cfg = PeopleDatasetConfig(
        image_size=(184, 216),
        resolve_folds=False,
        yaw_deg=(0.0, 0.0),
        random_pose_fraction=0.0,
        poses=("t_pose",),
    )
    view = draw_view(cfg, 0)
    with torch.no_grad():
        r = render_view(body_model, ten_people()[view.person], view, cfg)
    xy = r.keypoints[0][r.visible[0]]
    assert len(xy) >= 16  # a frontal T-pose shows nearly every part
    on = r.labels[0, xy[:, 1].long(), xy[:, 0].long()] > 0
    assert float(on.float().mean()) >= 0.9
    x0, y0, x1, y1 = r.box
    assert 0.3 * 184 < r.height_px == y1 - y0 <= 184
    left, right = r.keypoints[0, 5], r.keypoints[0, 2]  # LShoulder, RShoulder (skeleton.JOINTS order)
    assert float(left[0]) > float(right[0])  # facing the camera, the person's left is on the image right


def test_gradients_reach_pose_and_shirt_texture(body_model):
    cfg = PeopleDatasetConfig(
        image_size=(96, 112),
        resolve_folds=True,
        yaw_deg=(0.0, 0.0),
        random_pose_fraction=0.0,
        poses=("a_pose",),
        distance_m=(3.0, 3.0),
    )
    view = draw_view(cfg, 0)
    angles = torch.tensor(view.angles)[None].requires_grad_()
    texture = torch.full((3, 32, 32), 0.5, requires_grad=True)
    r = render_view(body_model, ten_people()[view.person], view, cfg, angles=angles, shirt_texture=texture)
    target = torch.zeros_like(r.image)
    ((r.image - target) ** 2).mean().backward()
    assert angles.grad is not None and torch.isfinite(angles.grad).all() and angles.grad.abs().sum() > 0
    shoulder = angles.grad[0, 4]  # shoulder.L (POSE_JOINTS order)
    assert shoulder.abs().sum() > 0
    assert texture.grad is not None and texture.grad.abs().sum() > 0


def test_config_errors(tmp_path):
    with pytest.raises(PeopleDatasetError, match="unknown"):
        PeopleDatasetConfig(poses=("moonwalk",))
    with pytest.raises(PeopleDatasetError, match="low <= high"):
        PeopleDatasetConfig(yaw_deg=(10.0, -10.0))
    with pytest.raises(PeopleDatasetError, match="not a folder"):
        PeopleDatasetConfig(backgrounds=str(tmp_path / "nope"))
    with pytest.raises(PeopleDatasetError, match="not a people dataset"):
        RenderedPeople(tmp_path)
    with pytest.raises(PeopleDatasetError, match="at least one"):
        create_people_dataset(tmp_path / "x", 0, progress=False)


def _matched_parts(people, gt_xy: torch.Tensor, radius: float) -> int:
    best = 0
    for p in people:
        d = (p.joints[:, :2] - gt_xy).norm(dim=1)
        best = max(best, int((d < radius).sum()))  # NaN (missing joints) never counts
    return best


def test_network_detects_rendered_people(people_detection_set, mobilenet):
    """A detected person with >= 12 of 18 parts within 10% of the person's height of the ground truth,
    on 50 frontal-ish renders (30 library poses, 20 random ones).

    The issue's target, >= 90%, is what this asserts. Measured: 96% (48/50): library poses 29/30,
    random poses 19/20 (86% before the crew neckline, hair shells and face details: most misses were
    left-right swaps, the network reading a front view as a back).
    """
    ds = RenderedPeople(people_detection_set)
    assert len(ds) == 50
    hits, kinds = [], []
    for i in range(len(ds)):
        s = ds[i]
        with torch.no_grad():
            people = decode(mobilenet(s["image"][None]), tuple(s["image"].shape[1:]))[0]
        hits.append(_matched_parts(people, s["keypoints"][:, :2], 0.1 * s["height_px"]) >= 12)
        kinds.append(s["meta"]["pose"] == "random")
    rate = float(np.mean(hits))
    lib = [h for h, k in zip(hits, kinds, strict=True) if not k]
    rnd = [h for h, k in zip(hits, kinds, strict=True) if k]
    print(f"detection rate on rendered people: {rate:.2f} ({sum(hits)}/{len(hits)}); library poses "
          f"{sum(lib)}/{len(lib)}, random poses {sum(rnd)}/{len(rnd)}")
    assert rate >= 0.9
