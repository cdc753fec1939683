"""The graph executor's kernels: TensorFlow padding, oneDNN fast paths, parts GEMMs, weight caches."""

from __future__ import annotations

from pathlib import Path

import pytest
import torch
import torch.nn.functional as F

from invisible.models._graph_ops import (
    conv_same,
    onednn_ok,
    pad_channels_last,
    pointwise,
    pointwise_parts,
    same_padding,
    thin_runs,
)

CL = torch.channels_last


def _cl(*shape, dtype=torch.float32, seed=0):
    g = torch.Generator().manual_seed(seed)
    return torch.randn(*shape, generator=g, dtype=dtype).contiguous(memory_format=CL)


def _tf_reference(x, w, b, stride, padding, groups):
    """TensorFlow's convolution written out: explicit (before, after) zero padding, then VALID."""
    if padding == "SAME":
        ph = same_padding(x.shape[2], w.shape[2], stride)
        pw = same_padding(x.shape[3], w.shape[3], stride)
        x = F.pad(x, (pw[0], pw[1], ph[0], ph[1]))
    return F.conv2d(x, w, b, stride, 0, 1, groups)


CASES = [  # (H, W, stride, groups, padding): even sizes at stride 2 pad (0, 1), odd sizes (1, 1)
    (12, 16, 2, 1, "SAME"), (11, 16, 2, 4, "SAME"), (12, 13, 2, 4, "SAME"), (9, 7, 1, 4, "SAME"),
    (10, 10, 1, 1, "SAME"), (10, 9, 2, 4, "VALID"),
]


@pytest.mark.parametrize("h, w, stride, groups, padding", CASES)
def test_conv_same_is_tensorflow_padding(h, w, stride, groups, padding):
    """The leading-zero-tap form equals explicit asymmetric padding: float64 (plain PyTorch path) to
    rounding, float32 without gradients (the oneDNN path where available) to 1e-5."""
    c, cout = 4, 4 if groups > 1 else 6
    for dtype, tol in ((torch.float64, 1e-12), (torch.float32, 1e-5)):
        x = _cl(2, c, h, w, dtype=dtype)
        wt = _cl(cout, c // groups, 3, 3, dtype=dtype, seed=1)
        b = torch.randn(cout, generator=torch.Generator().manual_seed(2), dtype=dtype)
        ref = _tf_reference(x, wt, b, stride, padding, groups)
        for relu in (False, True):
            with torch.no_grad():
                out = conv_same(x, wt, b, stride, padding, groups, relu)
            assert out.shape == ref.shape and out.is_contiguous(memory_format=CL)
            torch.testing.assert_close(out, ref.relu() if relu else ref, atol=tol, rtol=0)


def test_conv_same_gradients_match_finite_differences():
    """float64 gradcheck on the asymmetric case (stride 2, even size): input, weight and bias."""
    x = _cl(1, 3, 6, 8, dtype=torch.float64).requires_grad_(True)
    w = _cl(3, 1, 3, 3, dtype=torch.float64, seed=1).requires_grad_(True)
    b = torch.randn(3, dtype=torch.float64).requires_grad_(True)
    assert torch.autograd.gradcheck(lambda a, c, d: conv_same(a, c, d, 2, "SAME", 3, True), (x, w, b))


def test_conv_same_on_channel_rows_of_a_depthwise_weight():
    """A depthwise conv on one part of a split concat uses channels rows[0]:rows[1] of the weight."""
    x = _cl(1, 5, 7, 9)
    w = _cl(12, 1, 3, 3, seed=1)
    with torch.no_grad():
        out = conv_same(x, w, None, 1, "SAME", 5, rows=(4, 9))
    torch.testing.assert_close(out, F.conv2d(x, w[4:9], None, 1, 1, 1, 5), atol=1e-5, rtol=0)


@pytest.mark.parametrize("relu", [False, True])
def test_pointwise_float32_fast_path_and_autograd_path_agree(relu):
    x = _cl(2, 24, 5, 7)
    w = torch.randn(16, 24, 1, 1, generator=torch.Generator().manual_seed(1))
    b = torch.randn(16, generator=torch.Generator().manual_seed(2))
    ref = F.conv2d(x, w, b)
    ref = ref.relu() if relu else ref
    with torch.no_grad():
        fast = pointwise(x, w, b, relu)
    xg = x.clone().requires_grad_(True)
    graded = pointwise(xg, w, b, relu)
    for out in (fast, graded):
        assert out.is_contiguous(memory_format=CL)
        torch.testing.assert_close(out, ref, atol=1e-5, rtol=1e-5)
    # the input gradient of sum(out * r) is the transposed GEMM of the ReLU-masked r
    r = torch.randn(ref.shape, generator=torch.Generator().manual_seed(3))
    (graded * r).sum().backward()
    mask = (ref > 0).float() if relu else torch.ones_like(ref)
    torch.testing.assert_close(xg.grad, F.conv_transpose2d(r * mask, w), atol=1e-5, rtol=1e-5)


def test_pointwise_parts_equals_a_conv_of_the_concat():
    parts = (_cl(2, 5, 4, 6), _cl(2, 3, 4, 6, seed=1), _cl(2, 9, 4, 6, seed=2))
    w = torch.randn(7, 17, 1, 1, generator=torch.Generator().manual_seed(3))
    b = torch.randn(7, generator=torch.Generator().manual_seed(4))
    ref = F.conv2d(torch.cat(parts, 1), w, b).relu()
    with torch.no_grad():
        out = pointwise_parts(parts, w, b, True)
    assert out.is_contiguous(memory_format=CL)
    torch.testing.assert_close(out, ref, atol=1e-5, rtol=1e-5)


def test_pointwise_parts_gradients_match_finite_differences():
    parts = tuple(_cl(1, c, 3, 4, dtype=torch.float64, seed=c).requires_grad_(True) for c in (2, 3, 4))
    w = torch.randn(5, 9, 1, 1, dtype=torch.float64).requires_grad_(True)
    b = torch.randn(5, dtype=torch.float64).requires_grad_(True)
    assert torch.autograd.gradcheck(lambda c, d, *p: pointwise_parts(p, c, d, True), (w, b, *parts))


def test_cached_weight_layouts_follow_in_place_weight_changes():
    """oneDNN's packed copies of the weights are cached; an in-place update must invalidate them."""
    x = _cl(1, 8, 6, 6)
    w1 = torch.randn(4, 8, 1, 1, generator=torch.Generator().manual_seed(1))
    wd = _cl(8, 1, 3, 3, seed=2)
    b = torch.zeros(4)
    with torch.no_grad():
        before = pointwise(x, w1, b), conv_same(x, wd, None, 2, "SAME", 8)
        w1.mul_(-2.0)
        wd.add_(1.0)
        after = pointwise(x, w1, b), conv_same(x, wd, None, 2, "SAME", 8)
    torch.testing.assert_close(after[0], F.conv2d(x, w1, b), atol=1e-5, rtol=1e-5)
    torch.testing.assert_close(after[1], _tf_reference(x, wd, None, 2, "SAME", 8), atol=1e-5, rtol=1e-5)
    assert not torch.allclose(before[0], after[0]) and not torch.allclose(before[1], after[1])


def test_pad_channels_last_is_a_zero_pad_in_one_copy():
    x = torch.randn(2, 3, 5, 6, dtype=torch.float64, requires_grad=True)
    out = pad_channels_last(x, (0, 1), (1, 2))
    assert out.is_contiguous(memory_format=CL)
    assert torch.equal(out, F.pad(x, (1, 2, 0, 1)))
    assert torch.autograd.gradcheck(lambda a: pad_channels_last(a, (1, 1), (0, 1)), (x,))


def test_network_output_is_the_same_with_onednn_disabled(mobilenet):
    """The plain PyTorch fallbacks (used for float64, CUDA, or with oneDNN switched off) agree."""
    x = torch.rand(1, 3, 64, 90, generator=torch.Generator().manual_seed(0)) * 255
    assert onednn_ok(x) == torch.backends.mkldnn.is_available()
    with torch.no_grad():
        fast = mobilenet(x).concat()
        torch.backends.mkldnn.enabled = False
        try:
            plain = mobilenet(x).concat()
        finally:
            torch.backends.mkldnn.enabled = True
    torch.testing.assert_close(fast, plain, atol=2e-5, rtol=0)


def test_no_grad_output_is_an_ordinary_tensor(mobilenet):
    """Without gradients the graph runs in inference mode inside; what it returns must still work in
    later autograd code (e.g. clean maps as an attack target) and in place."""
    x = torch.rand(1, 3, 40, 48, generator=torch.Generator().manual_seed(0)) * 255
    with torch.no_grad():
        clean = mobilenet(x)
    assert not clean.heatmaps.is_inference()
    xg = x.clone().requires_grad_(True)
    loss = ((mobilenet(xg).heatmaps - clean.heatmaps) ** 2 * clean.heatmaps).sum()
    loss.backward()
    assert xg.grad is not None and torch.isfinite(xg.grad).all()
    clean.heatmaps.mul_(2.0)


@pytest.mark.parametrize("shape", [(2, 3, 33, 47), (1, 3, 32, 48)])
def test_fused_inference_path_matches_the_eager_one(shape):
    """A shape seen twice in inference is compiled with oneDNN Graph; its output must match the eager
    executor (odd sizes take the -inf max-pool padding and symmetric conv padding, even sizes the
    leading-zero-tap kernels), and it is used from then on."""
    from invisible.models._fused import COMPILE_AFTER, available

    assert available()  # the pinned torch 2.13 CPU wheel has TorchScript's oneDNN Graph fuser
    net = _fused_net()
    x = torch.rand(*shape, generator=torch.Generator().manual_seed(0)) * 255
    with torch.no_grad():
        outs = [net(x) for _ in range(COMPILE_AFTER + 1)]
    assert not net._fused.broken and (tuple(shape), torch.float32) in net._fused.compiled
    torch.testing.assert_close(outs[-1], outs[0], atol=2e-5, rtol=0)
    assert not outs[-1].is_inference() and outs[-1].is_contiguous()
    assert not torch._C._jit_llga_enabled()  # the fuser is only on during our calls


def _fused_net():
    """A fresh mobilenet_thin graph with the compiled path on (tests/conftest.py turns it off)."""
    from invisible.models import load_model

    net = load_model("mobilenet_thin").graph
    net.fuse = True
    return net


def test_fused_path_matches_tensorflow_golden():
    """The compiled path against TensorFlow's own output (odd size, batch 2: the golden file)."""
    import numpy as np

    data = np.load(Path(__file__).parent / "data" / "mobilenet_thin_golden.npz")
    rgb, ref = data["random_odd_97x133_b2__input"], data["random_odd_97x133_b2__output"]
    net = _fused_net()
    x = torch.from_numpy(rgb.copy()).permute(0, 3, 1, 2).float().flip(1)  # the graph's BGR input
    with torch.no_grad():
        for _ in range(3):
            out = net(x)
    assert net._fused.compiled and not net._fused.broken
    assert np.abs(out.permute(0, 2, 3, 1).numpy() - ref).max() <= 1e-4


def test_fused_path_follows_weight_changes_and_can_be_switched_off():
    from invisible.models import load_model

    net = _fused_net()
    x = torch.rand(1, 3, 32, 40, generator=torch.Generator().manual_seed(1)) * 255
    with torch.no_grad():
        for _ in range(3):
            before = net(x)
        last = net.steps[-2].param + "__b"  # the bias of a layer feeding the output
        net.weights[last].add_(1.0)
        after = net(x)
        net.fuse = False
        eager = net(x)
    assert not torch.allclose(before, after)
    torch.testing.assert_close(after, eager, atol=2e-5, rtol=0)
    off = load_model("mobilenet_thin").graph
    off.fuse = False
    with torch.no_grad():
        for _ in range(3):
            off(x)
    assert not off._fused.compiled


def test_a_network_with_compiled_shapes_still_copies_and_pickles():
    import copy
    import pickle

    net = _fused_net()
    x = torch.rand(1, 3, 32, 32) * 255
    with torch.no_grad():
        for _ in range(3):
            net(x)
    assert net._fused.compiled
    twin = copy.deepcopy(net)
    assert not twin._fused.compiled
    restored = pickle.loads(pickle.dumps(net))
    with torch.no_grad():
        torch.testing.assert_close(restored(x), net(x), atol=2e-5, rtol=0)


def test_thin_parts_of_a_split_concat_are_grouped():
    assert thin_runs([38, 19, 864]) == [(38, 19), (864,)]  # the OpenPose stage inputs
    assert thin_runs([200, 5, 6, 300, 7]) == [(200,), (5, 6), (300,), (7,)]
