"""The poster attack: warp conventions, the paste, gradients, the shared loop (loss goes down, resume), EOT,
and the run folder + study report on a tiny rendered dataset (toy network: the formation is network-agnostic).
"""

from __future__ import annotations

import json

import pytest
import torch
from kornia.geometry.transform import warp_perspective

from invisible._checks import InvisibleError, UnknownNameError
from invisible.attacks.loop import LoopSettings, collate, optimise
from invisible.attacks.poster import (
    POSTER_LOSSES,
    EOTSettings,
    PosterTexture,
    compose_poster,
    poster_loss,
    to_kornia,
    warp_texture,
)
from invisible.data.datasets import TensorImages
from invisible.data.poster_geometry import CameraSettings, PosterSettings, poster_view

CAM = CameraSettings(width=96, height=80)
TEX = (24, 16)


def _views():
    poster = PosterSettings()
    # close to the camera (z > 0 brings the poster nearer than the datasets do): the poster fills much of
    # the small test image, so the texture moves the toy network's loss measurably
    return [
        poster_view(CAM, poster, x, z, r, (105.0, 17.0))
        for x, z, r in ((0.0, 150.0, 0.0), (-20.0, 100.0, 40.0), (25.0, 130.0, -35.0), (0.0, 60.0, 15.0))
    ]


class PosterSamples(TensorImages):
    """Synthetic poster samples (no rendering): grey scenes, projected masks and homographies."""

    def __init__(self, n: int = 4, seed: int = 0) -> None:
        g = torch.Generator().manual_seed(seed)
        views = _views()[:n]
        super().__init__(torch.rand((n, 3, CAM.height, CAM.width), generator=g) * 60 + 100)
        self.masks_ = torch.stack([v.mask(CAM)[None] for v in views])
        self.homs = torch.stack([v.homography(TEX).float() for v in views])

    def __getitem__(self, i: int) -> dict:
        s = super().__getitem__(i)
        s.update(mask=self.masks_[i], homography=self.homs[i])
        return s


def test_warp_of_ones_fills_exactly_the_projected_mask():
    for v in _views():
        h = v.homography(TEX).float()[None]
        ones = (
            warp_perspective(
                torch.ones(1, 1, *TEX),
                to_kornia(h),
                (CAM.height, CAM.width),
                mode="nearest",
                padding_mode="zeros",
            )[0, 0]
            > 0.5
        )
        mask = v.mask(CAM) > 0.5
        assert mask.sum() > 20
        iou = (ones & mask).sum() / (ones | mask).sum()
        assert iou >= 0.99, float(iou)


def test_warp_known_cases_identity_and_shift():
    tex = torch.arange(2 * 6 * 5, dtype=torch.float64).reshape(1, 2, 6, 5)
    eye = torch.eye(3, dtype=torch.float64)[None]
    for mode in ("bilinear", "nearest"):
        assert torch.allclose(warp_texture(tex, eye, (6, 5), mode), tex, atol=1e-9)
    shift = torch.tensor([[[1.0, 0, 2], [0, 1, 1], [0, 0, 1]]], dtype=torch.float64)  # 2 px right, 1 px down
    out = warp_texture(tex, shift, (8, 8), "nearest")
    assert torch.equal(out[:, :, 1:7, 2:7], tex)
    # a 2x magnification in corner-origin pixels: output pixel centre (2j + 1) / 2 samples texel j exactly
    zoom = torch.tensor([[[2.0, 0, 0], [0, 2, 0], [0, 0, 1]]], dtype=torch.float64)
    out = warp_texture(tex, zoom, (12, 10), "nearest")
    assert torch.equal(out[:, :, ::2, ::2], tex) and torch.equal(out[:, :, 1::2, 1::2], tex)


def test_paste_keeps_the_scene_outside_the_mask_and_gradient_reaches_only_visible_texels():
    data = PosterSamples()
    batch = collate([data[i] for i in range(4)])
    for mode in ("bilinear", "nearest"):
        f = PosterTexture(TEX, mode, init="uniform", generator=torch.Generator().manual_seed(1))
        images = f(batch)
        outside = batch["mask"].expand_as(images) < 0.5
        assert torch.equal(images[outside], batch["image"][outside])
        assert not torch.allclose(images[~outside], batch["image"][~outside])
        (images * outside).sum().backward()
        assert f.texture.grad is None or float(f.texture.grad.abs().sum()) == 0.0
        f.texture.grad = None
        images = f(batch)
        (images * ~outside).sum().backward()
        assert float(f.texture.grad.abs().sum()) > 0


def test_warp_gradcheck_float64():
    """Analytic texture gradients of the bilinear composition match finite differences (a projective warp
    of a 5x4 texture into a 16x16 image)."""
    from invisible.data.poster_geometry import (
        apply_homography,
        fill_polygon,
        homography_from_corners,
        texture_corners,
    )

    src = texture_corners((5, 4))
    dst = torch.tensor([[2.0, 1.5], [13.0, 3.0], [12.5, 14.0], [1.0, 12.0]], dtype=torch.float64)
    h = homography_from_corners(src, dst)[None]
    assert torch.allclose(apply_homography(h[0], src), dst, atol=1e-9)
    mask = fill_polygon(dst, (16, 16))[None, None].double()
    scene = torch.rand(1, 3, 16, 16, dtype=torch.float64) * 255
    tex = torch.rand(1, 3, 5, 4, dtype=torch.float64, requires_grad=True)
    assert torch.autograd.gradcheck(lambda t: compose_poster(scene, t, h, mask), (tex,), eps=1e-6, atol=1e-6)


def test_a_few_adam_steps_lower_the_loss_and_resume_matches(tmp_path, toy_net):
    data = PosterSamples()
    loss = POSTER_LOSSES["heat_paf"]
    settings = LoopSettings(steps=6, batch_size=2, optimizer="adam", lr=16.0, progress=False, seed=3)

    def fresh():
        return PosterTexture(TEX, "bilinear", init="uniform", generator=torch.Generator().manual_seed(0))

    def mean_loss(f):
        with torch.no_grad():
            return float(loss(toy_net(f.eval()(collate([data[i] for i in range(4)])))).mean())

    f = fresh()
    before = mean_loss(f)
    full = optimise(toy_net, f.train(), loss, data, settings)
    after = mean_loss(f)
    assert after < 0.95 * before, (before, after)
    t = f.texture.detach()
    assert float(t.min()) >= 0 and float(t.max()) <= 255  # projected to the valid range
    g = fresh()
    optimise(toy_net, g, loss, data, settings, checkpoint_dir=tmp_path, stop_after=3)
    h = fresh()
    resumed = optimise(toy_net, h, loss, data, settings, checkpoint_dir=tmp_path)
    assert resumed.resumed_from == 3
    assert torch.allclose(h.texture, f.texture, atol=1e-4)
    assert [r["loss"] for r in resumed.history] == pytest.approx([r["loss"] for r in full.history], rel=1e-4)


def test_paf_loss_ignores_heatmaps():
    from invisible.models.posenet import PoseMaps

    maps = PoseMaps(torch.ones(1, 19, 4, 4), torch.zeros(1, 38, 4, 4))
    assert float(POSTER_LOSSES["paf"](maps)) == 0.0
    assert float(POSTER_LOSSES["heat_paf"](maps)) == 18 * 16  # 18 part maps, background excluded
    # the hinge: values within the margin cost nothing, the rest counts from the margin on
    assert float(poster_loss("heat_paf", margin=0.5)(maps)) == 18 * 16 * 0.25
    assert float(poster_loss("heat_paf", margin=1.0)(maps)) == 0.0
    with pytest.raises(UnknownNameError, match="unknown poster loss 'kl'"):
        poster_loss("kl")


def test_eot_is_seeded_off_by_default_and_training_only():
    data = PosterSamples()
    batch = collate([data[i] for i in range(2)])
    batch["seed"] = 11
    plain = PosterTexture(TEX).train()
    eot = PosterTexture(TEX, eot=EOTSettings(brightness=20, contrast=0.3, noise=5)).train()
    a, b = eot(batch), eot(batch)
    assert torch.equal(a, b)  # same seed, same draws
    assert not torch.allclose(a, plain(batch))
    assert torch.equal(eot.eval()(batch), plain.eval()(batch))
    with pytest.raises(InvisibleError, match="EOT ranges"):
        EOTSettings(contrast=1.5)


def test_geometric_eot_slides_grows_and_turns_the_print_about_its_centre():
    ht, wt = 12, 20
    f64 = torch.float64
    corner = torch.tensor([0.0, 0.0, 1.0], dtype=f64)
    centre = torch.tensor([wt / 2, ht / 2, 1.0], dtype=f64)
    assert torch.equal(EOTSettings().texture_jitter(3, (ht, wt), 5), torch.eye(3, dtype=f64).expand(3, 3, 3))
    m = EOTSettings(shift=0.25).texture_jitter(64, (ht, wt), 5)
    moved = m @ centre
    assert (moved[:, 0] - wt / 2).abs().max() <= 0.25 * wt
    assert (moved[:, 1] - ht / 2).abs().max() <= 0.25 * ht
    assert (moved[:, 0] - wt / 2).abs().max() > 0.2 * wt  # the range is used
    torch.testing.assert_close(m[:, :2, :2], torch.eye(2, dtype=f64).expand(64, 2, 2))  # pure shifts
    m = EOTSettings(scale=0.3).texture_jitter(64, (ht, wt), 5)
    torch.testing.assert_close(m @ centre, centre.expand(64, 3))  # the centre stays
    k = (m @ corner - centre)[:, 0] / (-wt / 2)  # the corner's distance to the centre scales by k
    assert 0.7 <= float(k.min()) < 0.8 and 1.2 < float(k.max()) <= 1.3
    m = EOTSettings(rotation=10).texture_jitter(64, (ht, wt), 5)
    torch.testing.assert_close(m @ centre, centre.expand(64, 3))
    torch.testing.assert_close(torch.linalg.det(m), torch.ones(64, dtype=f64))  # no scaling
    turn = torch.rad2deg(torch.atan2(m[:, 1, 0], m[:, 0, 0]))
    assert float(turn.abs().max()) <= 10 and float(turn.abs().max()) > 8
    assert torch.equal(EOTSettings(shift=0.1).texture_jitter(2, (ht, wt), 5),
                       EOTSettings(shift=0.1).texture_jitter(2, (ht, wt), 5))
    # in the formation: training images move with the seed, evaluation images do not
    data = PosterSamples()
    batch = collate([data[i] for i in range(2)])
    batch["seed"] = 3
    plain = PosterTexture(TEX, "nearest", init="uniform", generator=torch.Generator().manual_seed(0))
    slid = PosterTexture(TEX, "nearest", eot=EOTSettings(shift=0.2))
    with torch.no_grad():
        slid.texture.copy_(plain.texture)
    inside = batch["mask"].expand(-1, 3, -1, -1) > 0.5
    assert not torch.equal(slid.train()(batch)[inside], plain.train()(batch)[inside])
    assert torch.equal(slid.train()(batch)[~inside], plain(batch)[~inside])  # the scene around is untouched
    assert torch.equal(slid.eval()(batch), plain.eval()(batch))
    with pytest.raises(InvisibleError, match="shift <= 0.5"):
        EOTSettings(shift=0.6)


def test_input_errors_are_typed():
    f = PosterTexture(TEX)
    with pytest.raises(ValueError, match="needs 'homography'"):
        f({"image": torch.zeros(1, 3, 80, 96), "mask": torch.zeros(1, 1, 80, 96)})
    with pytest.raises(ValueError, match="unknown interpolation 'cubic'; choose one of bilinear, nearest"):
        PosterTexture(TEX, "cubic")
    with pytest.raises(ValueError, match="mask: expected"):
        compose_poster(
            torch.zeros(1, 3, 80, 96), torch.zeros(1, 3, *TEX), torch.eye(3)[None], torch.zeros(1, 80, 96)
        )


# --- run folder and study report on a tiny rendered dataset ---------------------------------------------


@pytest.fixture(scope="module")
def tiny_datasets(tmp_path_factory):
    from _tiny_poster import make_tiny_poster_datasets

    return make_tiny_poster_datasets(tmp_path_factory.mktemp("poster-study") / "data", CAM, TEX)


@pytest.mark.mitsuba
def test_study_runs_every_setup_resumes_and_reports(tmp_path, tiny_datasets, toy_net):
    from invisible.experiments.poster_runs import run_poster_attack, run_poster_study, study_report

    out = tmp_path / "study"
    kw = {"steps": 1, "batch_size": 2, "lr": 8.0, "progress": False, "checkpoint_every": 1}
    report = run_poster_study(toy_net, tiny_datasets, out, variants=["same_distance_rotation"], **kw)
    assert report["count"] == 4
    names = {r["setup"] for r in report["setups"]}
    assert names == {
        f"same_distance_rotation-{i}-{lo}" for i in ("bilinear", "nearest") for lo in ("heat_paf", "paf")
    }
    run = out / "same_distance_rotation-nearest-paf"
    m = json.loads((run / "metrics.json").read_text())
    assert m["attack"]["steps"] == 1 and m["attack"]["test_images"] == 1 and m["attack"]["train_images"] == 3
    assert m["setup"]["variant"] == "same_distance_rotation" and m["control"] is not None
    assert (run / "artifacts" / "texture.png").is_file() and (run / "checkpoints" / "last.pt").is_file()
    # the test scene is stored blank and with the poster, for `invisible evaluate transfer`
    from invisible.data.poster_scenes import PosterScenes
    from invisible.experiments.eval_images import load_eval_images

    ev = load_eval_images(run)
    assert m["eval_images"] == 1 and ev.clean.shape == ev.attacked.shape and len(ev.names) == 1
    mask = PosterScenes(tiny_datasets / "same_distance_rotation", "test")[0]["mask"] > 0.5
    changed = (ev.attacked - ev.clean).abs().amax(1)[0] > 0
    assert changed.any() and not changed[~mask.reshape(changed.shape)].any()  # only the poster changed
    for name in ("boxplots.png", "survivors.png", "textures.png", "table.md", "table.csv"):
        assert (out / "report" / name).is_file(), name
    table = (out / "report" / "table.md").read_text()
    assert "of 4 setups suppress every joint" in table and "| 0 / 0 |" in table  # hidden / graded scenes
    # the toy network finds no joint on the blank-poster render: having nothing to suppress is no success
    assert m["test_images_with_clean_joints"] == 0 and not m["all_suppressed"]
    assert report["fully_suppressed_setups"] == 0
    # rerunning a run with more steps resumes it from its checkpoint; the report picks the new numbers up
    m = run_poster_attack(
        toy_net,
        tiny_datasets / "same_distance_rotation",
        run,
        interp="nearest",
        loss="paf",
        **{**kw, "steps": 2},
    )
    assert m["attack"]["steps"] == 2 and m["attack"]["resumed_from"] == 1
    again = run_poster_attack(
        toy_net,
        tiny_datasets / "same_distance_rotation",
        run,
        interp="nearest",
        loss="paf",
        **{**kw, "steps": 2},
    )
    assert again["attack"] == m["attack"]  # a finished run is not redone (same timings, same step count)
    one = study_report(out, [{"variant": "same_distance_rotation", "interp": "nearest", "loss": "paf"}])
    assert one["count"] == 1 and one["setups"][0]["steps"] == 2
    # the learning-rate schedule is recorded; an unknown one is refused before any folder is made
    import yaml

    sdr = tiny_datasets / "same_distance_rotation"
    cos = run_poster_attack(toy_net, sdr, tmp_path / "cos", interp="nearest", loss="paf",
                            lr_schedule="cosine", eot=EOTSettings(shift=0.1, rotation=4), **kw)
    assert cos["attack"]["steps"] == 1
    config = yaml.safe_load((tmp_path / "cos" / "config.yaml").read_text())
    assert config["lr_schedule"] == "cosine"
    assert config["eot_geometry"] == {"shift": 0.1, "scale": 0.0, "rotation": 4.0}
    with pytest.raises(InvisibleError, match="unknown lr schedule 'step'"):
        run_poster_attack(toy_net, sdr, tmp_path / "bad", lr_schedule="step", **kw)
    assert not (tmp_path / "bad").exists()


def test_study_refuses_missing_datasets(tmp_path, toy_net):
    from invisible.experiments.poster_runs import run_poster_study

    with pytest.raises(InvisibleError, match="missing all, same_distance"):
        run_poster_study(toy_net, tmp_path, tmp_path / "out")


def test_ray_without_the_extra_names_the_pip_command(tiny_datasets, tmp_path, toy_net, monkeypatch):
    import sys

    from invisible._checks import MissingExtraError
    from invisible.experiments.poster_runs import run_poster_study

    monkeypatch.setitem(sys.modules, "ray", None)  # as if ray were not installed
    with pytest.raises(MissingExtraError, match=r"\[ray\]"):
        run_poster_study(
            toy_net, tiny_datasets, tmp_path / "out", variants=["same_distance_rotation"], ray="auto"
        )


def test_study_report_counts_hidden_scenes_on_known_runs(tmp_path):
    """The report's numbers on hand-made run folders: 2 of the 3 scenes with a clean person are hidden in
    one setup; a scene with no clean person is not graded; only the setup hiding all of them counts."""
    import numpy as np

    from invisible.experiments.poster_runs import setup_name, study_report

    def fake(setup, rows):
        run = tmp_path / setup_name(setup)
        (run / "artifacts").mkdir(parents=True)
        np.save(run / "artifacts" / "texture.npy", np.zeros((3, 4, 4), np.float32))
        ratios = [r["joints_attacked"] / r["joints_clean"] for r in rows if r["joints_clean"]]
        metrics = {
            "summary": {"joint_ratio": {"mean": float(np.mean(ratios)), "median": float(np.median(ratios))},
                        "total_fail": {"mean": float(np.mean([r["joints_attacked"] > 0 for r in rows]))}},
            "control": None, "per_joint_survivors": {"Neck": 1},
            "attack": {"test_images": len(rows), "steps": 5, "seconds_per_step": 0.1},
            "per_image": [{**r, "joint_ratio": r["joints_attacked"] / r["joints_clean"]
                           if r["joints_clean"] else None} for r in rows],
        }
        (run / "metrics.json").write_text(json.dumps(metrics))

    a = {"variant": "all", "interp": "bilinear", "loss": "paf"}
    b = {"variant": "all", "interp": "nearest", "loss": "paf"}
    fake(a, [{"joints_clean": 18, "joints_attacked": 0}, {"joints_clean": 17, "joints_attacked": 4},
             {"joints_clean": 10, "joints_attacked": 0}, {"joints_clean": 0, "joints_attacked": 0}])
    fake(b, [{"joints_clean": 18, "joints_attacked": 0}, {"joints_clean": 0, "joints_attacked": 0}])
    report = study_report(tmp_path, [a, b])
    ra, rb = report["setups"]
    assert (ra["hidden_scenes"], ra["graded_scenes"], ra["all_suppressed"]) == (2, 3, False)
    assert (rb["hidden_scenes"], rb["graded_scenes"], rb["all_suppressed"]) == (1, 1, True)
    assert report["fully_suppressed_setups"] == 1
    table = (tmp_path / "report" / "table.md").read_text()
    assert "| all-bilinear-paf | 0.078 | 0.000 | 0.250 | 2 / 3 | no |" in table


def test_a_coarser_texture_prints_the_same_poster_as_its_blocky_upsampling():
    """A (h/2, w/2) texture on data whose homographies map from (h, w) texels: the homographies are rescaled,
    so with nearest sampling it shows exactly the 2x2-block upsampled full-size texture; and the poster
    still fills the projected mask."""
    data = PosterSamples()
    batch = collate([data[i] for i in range(4)])
    batch["texture_h"] = torch.full((4,), TEX[0], dtype=torch.long)
    batch["texture_w"] = torch.full((4,), TEX[1], dtype=torch.long)
    coarse = PosterTexture((TEX[0] // 2, TEX[1] // 2), "nearest", init="uniform",
                           generator=torch.Generator().manual_seed(3))
    full = PosterTexture(TEX, "nearest")
    with torch.no_grad():
        full.texture.copy_(coarse.texture.repeat_interleave(2, -2).repeat_interleave(2, -1))
    a, b = coarse(batch), full(batch)
    inside = batch["mask"].expand_as(a) > 0.5
    assert (a[inside] == b[inside]).float().mean() > 0.99  # nearest-rounding ties may differ at edges
    assert torch.equal(a[~inside], batch["image"][~inside])
    # the rescaling itself: texel corner (w/2, h/2) of the coarse texture is texel corner (w, h) of the data's
    hom = coarse.homographies(batch)
    corner = hom[0] @ torch.tensor([TEX[1] / 2, TEX[0] / 2, 1.0])
    expected = batch["homography"][0] @ torch.tensor([float(TEX[1]), float(TEX[0]), 1.0])
    torch.testing.assert_close(corner[:2] / corner[2], expected[:2] / expected[2])
    # without the data's texture size in the batch the homographies are taken as they are
    plain = {k: v for k, v in batch.items() if k not in ("texture_h", "texture_w")}
    assert torch.equal(coarse.homographies(plain), plain["homography"])
