"""Attack losses: known values on hand-made maps, per-sample shapes, gradients vs finite differences,
and the background-channel experiment on the real network."""

from __future__ import annotations

import math

import pytest
import torch

from invisible._checks import InvisibleError, ShapeError, UnknownNameError
from invisible.attacks.losses import (
    NUM_CHANNELS,
    PoseLoss,
    channel_weights,
    color_laplacian,
    kl_to_uniform,
    lp_norm,
    mesh_neighbours,
    non_printability,
    suppression_l2,
    target_l2,
    total_variation,
)
from invisible.models import PoseMaps
from invisible.pose.skeleton import BACKGROUND, NUM_HEATMAPS


def _maps(n=2, h=5, w=6, dtype=torch.float64, seed=0) -> PoseMaps:
    g = torch.Generator().manual_seed(seed)
    heat = torch.rand(n, NUM_HEATMAPS, h, w, generator=g, dtype=dtype)
    pafs = torch.rand(n, 38, h, w, generator=g, dtype=dtype) * 2 - 1
    return PoseMaps(heat, pafs)


def _background_only(n=1, h=4, w=5) -> PoseMaps:
    heat = torch.zeros(n, NUM_HEATMAPS, h, w)
    heat[:, BACKGROUND] = 1.0
    return PoseMaps(heat, torch.zeros(n, 38, h, w))


def test_suppression_background_handling_on_an_empty_scene():
    maps = _background_only(h=4, w=5)
    assert suppression_l2(maps).item() == 0.0  # default: background excluded
    assert suppression_l2(maps, background="towards_one").item() == 0.0
    assert suppression_l2(maps, background="literal").item() == 20.0  # 4 * 5 cells of 1^2
    empty_bg = PoseMaps(torch.zeros(1, 19, 4, 5), torch.zeros(1, 38, 4, 5))
    assert suppression_l2(empty_bg, background="towards_one").item() == 20.0


def test_suppression_parts_and_weights_known_values():
    maps = _maps(n=3)
    heat_sq = (maps.heatmaps[:, :18] ** 2).sum(dim=(1, 2, 3))
    paf_sq = (maps.pafs ** 2).sum(dim=(1, 2, 3))
    bg_sq = (maps.heatmaps[:, 18] ** 2).sum(dim=(1, 2))
    torch.testing.assert_close(suppression_l2(maps), heat_sq + paf_sq)
    torch.testing.assert_close(suppression_l2(maps, part="pafs"), paf_sq)
    torch.testing.assert_close(suppression_l2(maps, part="heatmaps"), heat_sq)
    torch.testing.assert_close(suppression_l2(maps, background="literal"), heat_sq + paf_sq + bg_sq)
    w = torch.zeros(NUM_CHANNELS, dtype=torch.float64)
    w[3] = 2.0
    expected = 2 * (maps.heatmaps[:, 3] ** 2).sum(dim=(1, 2))
    torch.testing.assert_close(suppression_l2(maps, weights=w), expected)
    assert suppression_l2(maps).shape == (3,)


def test_suppression_margin_is_a_hinge_known_values_and_zero_gradient_below_it():
    heat = torch.zeros(1, NUM_HEATMAPS, 2, 3, dtype=torch.float64)
    pafs = torch.zeros(1, 38, 2, 3, dtype=torch.float64)
    heat[0, 1, 0, 0], heat[0, 2, 1, 2] = 0.10, 0.02  # one cell above the margin, one under it
    pafs[0, 5, 1, 1], pafs[0, 6, 0, 1] = -0.25, 0.03  # sign does not matter; 0.03 sits on the hinge
    heat.requires_grad_(True)
    maps = PoseMaps(heat, pafs)
    loss = suppression_l2(maps, margin=0.03)
    assert loss.item() == pytest.approx(0.07**2 + 0.22**2)
    assert suppression_l2(maps, part="pafs", margin=0.03).item() == pytest.approx(0.22**2)
    assert suppression_l2(maps, margin=0.0).item() == pytest.approx(0.1**2 + 0.02**2 + 0.25**2 + 0.03**2)
    loss.backward()
    assert heat.grad[0, 1, 0, 0].item() == pytest.approx(2 * 0.07)
    assert heat.grad[0, 2, 1, 2].item() == 0.0  # under the margin: no step is spent on it
    assert PoseLoss("suppress", part="pafs", margin=0.03)(maps).item() == pytest.approx(0.22**2)
    with pytest.raises(InvisibleError, match="margin must be >= 0"):
        PoseLoss("suppress", margin=-0.1)
    with pytest.raises(InvisibleError, match="margin must be >= 0"):
        suppression_l2(maps, margin=float("nan"))


def test_channel_weights_rejects_bad_input():
    with pytest.raises(UnknownNameError, match="unknown part 'paf'"):
        channel_weights("paf")
    with pytest.raises(UnknownNameError, match="background handling"):
        suppression_l2(_maps(), background="ignore")
    with pytest.raises(ShapeError, match=r"weights: expected shape \(57\)"):
        channel_weights(weights=torch.ones(19))
    with pytest.raises(ShapeError, match="maps: expected shape"):
        suppression_l2(torch.zeros(1, 19, 4, 4))


def test_target_l2_zero_at_target_and_known_offset():
    maps = _maps(n=2)
    assert torch.all(target_l2(maps, maps) == 0)
    shifted = PoseMaps(maps.heatmaps + 0.5, maps.pafs)
    h, w = maps.heatmaps.shape[-2:]
    expected = torch.full((2,), 19 * h * w * 0.25, dtype=torch.float64)
    torch.testing.assert_close(target_l2(shifted, maps), expected)
    # one shared target (1, 57, h, w) broadcasts over the batch; a wrong size is refused
    torch.testing.assert_close(target_l2(maps, maps.concat()[:1])[0], torch.tensor(0.0, dtype=torch.float64))
    with pytest.raises(ShapeError, match="target maps"):
        target_l2(maps, torch.zeros(1, 57, h + 1, w))


def test_kl_to_uniform_flat_is_zero_peak_is_log_cells():
    h, w = 4, 6
    flat = PoseMaps(torch.full((1, 19, h, w), 0.3), torch.zeros(1, 38, h, w))
    assert kl_to_uniform(flat).item() == pytest.approx(0.0, abs=1e-5)
    heat = torch.zeros(1, 19, h, w)
    heat[:, :18, 1, 2] = 1.0
    peak = PoseMaps(heat, torch.zeros(1, 38, h, w))
    assert kl_to_uniform(peak, eps=1e-9).item() == pytest.approx(18 * math.log(h * w), rel=1e-4)
    pafs = PoseMaps(torch.full((1, 19, h, w), 0.3), torch.full((1, 38, h, w), 0.5))
    assert kl_to_uniform(pafs, paf_weight=2.0).item() == pytest.approx(2 * 38 * h * w * 0.25, rel=1e-5)


@pytest.mark.parametrize("fn", [
    lambda m: suppression_l2(m),
    lambda m: suppression_l2(m, background="towards_one", part="heatmaps"),
    lambda m: suppression_l2(m, margin=0.01),
    lambda m: target_l2(m, _maps(h=3, w=3, seed=3)),
    lambda m: kl_to_uniform(m),
    lambda m: kl_to_uniform(m, normalise="softmax"),
], ids=["suppress", "towards_one", "hinge", "target", "kl_sum", "kl_softmax"])
def test_pose_losses_gradients_match_finite_differences(fn):
    base = _maps(n=2, h=3, w=3)
    heat = (base.heatmaps + 0.05).requires_grad_(True)  # keep clamp(.,0) away from its kink
    pafs = base.pafs.clone().requires_grad_(True)
    assert torch.autograd.gradcheck(lambda a, b: fn(PoseMaps(a, b)), (heat, pafs), eps=1e-6, atol=1e-5)


def test_total_variation_known_values_and_gradient():
    x = torch.zeros(1, 1, 3, 4)
    x[..., 2:] = 10.0  # one vertical edge of height 10 over 3 rows
    assert total_variation(x).item() == 30.0
    assert total_variation(x, p=2).item() == 300.0
    assert total_variation(torch.zeros(3, 5, 5)).shape == (1,)
    y = torch.rand(2, 3, 4, 4, dtype=torch.float64, requires_grad=True)
    assert torch.autograd.gradcheck(lambda t: total_variation(t, p=2), (y,))


def test_color_laplacian_known_values_and_gradient():
    faces = torch.tensor([[0, 1, 2], [0, 2, 3]])
    assert mesh_neighbours(faces, 4).tolist() == [[0, 1], [0, 2], [0, 3], [1, 2], [2, 3]]
    const = torch.full((4, 3), 7.0)
    assert color_laplacian(const, faces).item() == 0.0
    c = torch.zeros(4, 3)
    c[0] = torch.tensor([3.0, 0, 0])
    # vertex 0: neighbours 1,2,3 -> mean 0 -> |3|^2 = 9; v1: nbrs 0,2 -> mean 1.5 -> 2.25; v2: nbrs 0,1,3 ->
    # mean 1 -> 1; v3: nbrs 0,2 -> mean 1.5 -> 2.25
    assert color_laplacian(c, faces).item() == pytest.approx(9 + 2.25 + 1 + 2.25)
    cc = torch.rand(2, 4, 3, dtype=torch.float64, requires_grad=True)
    assert torch.autograd.gradcheck(lambda t: color_laplacian(t, faces), (cc,))
    with pytest.raises(ShapeError, match="faces: indices must lie in 0..3"):
        color_laplacian(c, torch.tensor([[0, 1, 9]]))


def test_non_printability_zero_on_palette_and_gradient():
    palette = torch.tensor([[255.0, 0, 0], [0, 0, 255.0]])
    red = torch.zeros(1, 3, 2, 2)
    red[:, 0] = 255
    assert non_printability(red, palette).item() == pytest.approx(0.0, abs=1e-5)
    grey = torch.full((1, 3, 2, 2), 127.5)
    # distance of grey to each primary in 0..1 units: sqrt(0.25*3) each -> product 0.75
    assert non_printability(grey, palette).item() == pytest.approx(0.75, rel=1e-5)
    x = (torch.rand(1, 3, 2, 2, dtype=torch.float64) * 200 + 20).requires_grad_(True)
    assert torch.autograd.gradcheck(lambda t: non_printability(t, palette.double()), (x,))


def test_lp_norm_values():
    d = torch.tensor([[[[3.0, -4.0]]]]).expand(2, 1, 1, 2)
    assert lp_norm(d, 2).tolist() == [5.0, 5.0]
    assert lp_norm(d, 1).tolist() == [7.0, 7.0]
    assert lp_norm(d, float("inf")).tolist() == [4.0, 4.0]
    with pytest.raises(ShapeError, match="p must be 1, 2 or inf"):
        lp_norm(d, 3)


def test_pose_loss_dispatch_and_errors():
    maps = _maps()
    torch.testing.assert_close(PoseLoss("suppress_literal")(maps), suppression_l2(maps, background="literal"))
    torch.testing.assert_close(PoseLoss("kl", paf_weight=0.5)(maps), kl_to_uniform(maps, paf_weight=0.5))
    with pytest.raises(ShapeError, match="needs target maps"):
        PoseLoss("target")(maps)
    with pytest.raises(UnknownNameError, match="unknown loss 'l3'"):
        PoseLoss("l3")


def test_background_dominates_the_literal_sum_on_the_real_network(mobilenet, astronaut):
    """The issue's measurement: on a real photo the background channel is most of eq. 4.8's literal sum."""
    from invisible.data.images import resize

    maps = mobilenet(resize(astronaut, (256, 256)))
    literal = suppression_l2(maps, background="literal").item()
    default = suppression_l2(maps).item()
    assert (literal - default) / literal > 0.85
