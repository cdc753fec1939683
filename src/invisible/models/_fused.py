"""An inference-only fast path for :class:`~invisible.models.TFGraphNet` on the CPU: oneDNN Graph.

For one input shape, the graph's steps are written out as plain ATen ops (every padding and channel
split resolved to constants), traced into TorchScript, frozen, and run by TorchScript's oneDNN Graph
fuser (LLGA). oneDNN Graph fuses each 1x1 convolution with the depthwise convolution after it into one
primitive (the depthwise runs on the 1x1 output while it is still in cache), fuses biases, ReLUs and
the sums of split-concat GEMMs, and keeps its compiled kernels between calls, where the eager executor
pays ~25-40 us of primitive set-up in each of its ~130 oneDNN calls.

Measured (mobilenet_thin, 368x432, 1 thread, CPU time): 11-13% less than the eager oneDNN path at
batch 1, ~5% at batch 8; outputs agree with it to ~4e-6. Building a shape takes 1-3 s (trace, freeze,
two profiling runs), so a shape is compiled only once it has been seen :data:`COMPILE_AFTER` times
(a loop over images of one size, not a one-off call); at most :data:`MAX_SHAPES` shapes are kept.

Caveats: TorchScript is deprecated in PyTorch 2.x (its warnings are silenced here) and the fuser is
switched on (``torch.jit.enable_onednn_fusion``) only around these calls. The compiled graph holds
the weights as constants; it is rebuilt when any weight changes in place or is replaced. Set
``TFGraphNet.fuse = False`` (class or instance) to stay on the eager path.
"""

from __future__ import annotations

import math
import warnings
from collections import OrderedDict
from dataclasses import dataclass, field

import torch
import torch.nn.functional as F
from torch import nn

from ._graph_ops import onednn_ok, pad_channels_last, same_padding, thin_runs

COMPILE_AFTER = 3  # no-grad calls at one (shape, dtype) that compile it (on the third)
MAX_SHAPES = 4  # compiled shapes kept per network (least recently used dropped)


@dataclass
class FusedCache:
    """Per-network state: call counts per shape, compiled graphs (LRU), and whether fusing failed."""

    seen: dict[tuple, int] = field(default_factory=dict)
    compiled: OrderedDict = field(default_factory=OrderedDict)  # shape -> (weights stamp, script module)
    broken: str = ""  # why fusing is off for this network, once it failed

    def __deepcopy__(self, memo) -> FusedCache:  # compiled graphs are rebuilt, never copied
        return FusedCache()

    def __getstate__(self) -> dict:
        return {}

    def __setstate__(self, state: dict) -> None:
        self.__init__()


def available() -> bool:
    """TorchScript's oneDNN Graph fuser exists in this build, with JIT optimisation on."""
    return (hasattr(torch._C, "_jit_set_llga_enabled") and torch.backends.mkldnn.is_available()
            and torch._C._get_graph_executor_optimize())


def run_fused(graph, cache: FusedCache, x: torch.Tensor, params: dict[str, torch.Tensor]):
    """The graph's output for x via a compiled graph, or None (not compiled yet, or not possible).

    Call inside ``torch.inference_mode()``; x (N, C, H, W) float32 on the CPU."""
    if cache.broken or not onednn_ok(x) or not available():
        return None
    key = (tuple(x.shape), x.dtype)
    stamp = _stamp(params)
    hit = cache.compiled.get(key)
    if hit is not None and hit[0] != stamp:
        del cache.compiled[key]
        hit = None
    if hit is None:
        if len(cache.seen) > 1024:  # many one-off sizes (e.g. detection on a photo folder)
            cache.seen.clear()
        cache.seen[key] = cache.seen.get(key, 0) + 1
        if cache.seen[key] < COMPILE_AFTER:
            return None
        try:
            module = _compile(graph, key[0], params)
        except Exception as err:  # noqa: BLE001 - any failure means: stay eager
            cache.broken = f"{type(err).__name__}: {err}"
            return None
        cache.compiled[key] = hit = (stamp, module)
        while len(cache.compiled) > MAX_SHAPES:
            cache.compiled.popitem(last=False)
    cache.compiled.move_to_end(key)
    return _call(hit[1], x)


def _stamp(params: dict[str, torch.Tensor]) -> tuple[int, int]:
    """Changes when any weight is changed in place (version counters) or replaced (storage)."""
    return (sum(t._version for t in params.values()), hash(tuple(t.data_ptr() for t in params.values())))


def _call(module, x: torch.Tensor) -> torch.Tensor:
    was = torch._C._jit_llga_enabled()
    torch._C._jit_set_llga_enabled(True)
    try:
        return module(x)
    finally:
        torch._C._jit_set_llga_enabled(was)


def _compile(graph, shape: tuple[int, ...], params: dict[str, torch.Tensor]):
    plain = _Plain(graph, shape, params).eval()
    example = torch.zeros(shape)
    with warnings.catch_warnings():
        warnings.simplefilter("ignore")  # TorchScript's deprecation and tracer warnings
        with torch.inference_mode(False), torch.no_grad():
            module = torch.jit.freeze(torch.jit.trace(plain, example, check_trace=False))
        for _ in range(2):  # the profiling runs, where oneDNN Graph compiles its partitions
            _call(module, example)
    return module


class _Plain(nn.Module):
    """The steps of a TFGraphNet for one input shape as plain ATen ops with constant arguments.

    Split concats stay split (each depthwise conv per part, each 1x1 conv a sum of one conv per part),
    thin parts joined as in the eager executor (``thin_runs``); TensorFlow's asymmetric SAME padding
    is a leading zero tap in the (constant) kernel, as in :func:`._graph_ops.conv_same`, except for the
    entry conv, whose input is padded with its channels-last copy."""

    def __init__(self, graph, shape: tuple[int, ...], params: dict[str, torch.Tensor]):
        super().__init__()
        self.program: list[tuple] = []
        channels = {graph.input_name: shape[1]}
        size = {graph.input_name: (shape[2], shape[3])}
        parts_of: dict[str, list[tuple[int, ...]]] = {}  # split concat -> channel groups of its parts
        entry = graph._entry_conv if graph._entry_conv and graph._entry_conv.padding == "SAME" else None
        self.entry_pad = None  # (top, bottom, left, right): the input padded with its channels-last copy
        if entry is not None:
            self.entry_pad = (same_padding(shape[2], entry.kernel, entry.stride)
                              + same_padding(shape[3], entry.kernel, entry.stride))
        for idx, (st, free) in enumerate(zip(graph.steps, graph.free_after, strict=True)):
            h, w = size[st.inputs[0]]
            if st.kind in ("conv", "dwconv"):
                weight = params[st.param + "__w"].detach()
                bias = params[st.param + "__b"].detach() if st.biased else None
                groups = weight.shape[0] if st.kind == "dwconv" else 1
                pad, lead = (0, 0), (0, 0)
                if st is entry:  # reads the padded copy: a VALID conv with the plain kernel
                    pass
                elif st.padding == "SAME":
                    ph, pw = same_padding(h, st.kernel, st.stride), same_padding(w, st.kernel, st.stride)
                    pad, lead = (ph[1], pw[1]), (ph[1] - ph[0], pw[1] - pw[0])
                if any(lead):
                    weight = F.pad(weight, (lead[1], 0, lead[0], 0))
                    weight = weight.contiguous(memory_format=torch.channels_last)
                self.register_buffer(f"w{idx}", weight)
                if bias is not None:
                    self.register_buffer(f"b{idx}", bias)
                groups_in = parts_of.get(st.inputs[0])
                self.program.append(("conv", idx, st.inputs[0], st.name, free, st.stride, pad, groups,
                                     bias is not None, st.relu, groups_in))
                if groups_in is not None and st.kind == "dwconv":
                    parts_of[st.name] = groups_in
                if st.padding == "SAME":
                    size[st.name] = (math.ceil(h / st.stride), math.ceil(w / st.stride))
                else:
                    size[st.name] = ((h - st.kernel) // st.stride + 1, (w - st.kernel) // st.stride + 1)
                channels[st.name] = weight.shape[0]
            elif st.kind == "concat":
                cs = [channels[i] for i in st.inputs]
                channels[st.name], size[st.name] = sum(cs), (h, w)
                if st.name in graph._split_concats:
                    parts_of[st.name] = thin_runs(cs)
                self.program.append(("concat", idx, st.inputs, st.name, free, parts_of.get(st.name)))
            elif st.kind == "maxpool":
                ph = same_padding(h, st.kernel, st.stride) if st.padding == "SAME" else (0, 0)
                pw = same_padding(w, st.kernel, st.stride) if st.padding == "SAME" else (0, 0)
                size[st.name] = ((h + ph[0] + ph[1] - st.kernel) // st.stride + 1,
                                 (w + pw[0] + pw[1] - st.kernel) // st.stride + 1)
                channels[st.name] = channels[st.inputs[0]]
                self.program.append(("maxpool", idx, st.inputs[0], st.name, free, st.kernel, st.stride,
                                     ph + pw))
            else:  # bias, relu, relu6, identity
                if st.kind == "bias":
                    self.register_buffer(f"b{idx}", params[st.param + "__b"].detach())
                size[st.name], channels[st.name] = (h, w), channels[st.inputs[0]]
                self.program.append((st.kind, idx, st.inputs[0], st.name, free))
        self.input_name, self.output = graph.input_name, graph.output_value

    def forward(self, x: torch.Tensor) -> torch.Tensor:
        if self.entry_pad is None:
            x = x.contiguous(memory_format=torch.channels_last)
        else:
            p = self.entry_pad
            x = pad_channels_last(x, (p[0], p[1]), (p[2], p[3]))
        env: dict[str, object] = {self.input_name: x}
        for op in self.program:
            kind, idx, src, name, free = op[:5]
            if kind == "conv":
                stride, pad, groups, biased, relu, groups_in = op[5:]
                y = self._conv(env[src], idx, stride, pad, groups, biased, groups_in)
                if relu == "relu":
                    y = F.relu(y)
                elif relu == "relu6":
                    y = F.hardtanh(y, 0.0, 6.0)
            elif kind == "concat":
                parts = [env[i] for i in src]
                runs = op[5]
                if runs is None:
                    y = torch.cat(parts, 1)
                else:  # split: thin runs joined, wide parts kept
                    y, at = [], 0
                    for run in runs:
                        y.append(parts[at] if len(run) == 1 else torch.cat(parts[at:at + len(run)], 1))
                        at += len(run)
            elif kind == "maxpool":
                k, s, p = op[5:]
                inp = env[src]
                if any(p):
                    inp = F.pad(inp, (p[2], p[3], p[0], p[1]), value=-math.inf)
                y = F.max_pool2d(inp, k, s)
            elif kind == "bias":
                y = env[src] + getattr(self, f"b{idx}").view(1, -1, 1, 1)
            elif kind == "relu":
                y = F.relu(env[src])
            elif kind == "relu6":
                y = F.hardtanh(env[src], 0.0, 6.0)
            else:
                y = env[src]
            env[name] = y
            for i in free:
                del env[i]
        return env[self.output]

    def _conv(self, inp, idx: int, stride: int, pad, groups: int, biased: bool, groups_in):
        weight = getattr(self, f"w{idx}")
        bias = getattr(self, f"b{idx}") if biased else None
        if groups_in is None:
            return F.conv2d(inp, weight, bias, stride, pad, 1, groups)
        widths = [sum(run) for run in groups_in]
        bounds, c0 = [], 0
        for c in widths:
            bounds.append((c0, c0 + c))
            c0 += c
        if groups > 1:  # depthwise on each part
            return [F.conv2d(t, weight[a:b], None, stride, pad, 1, b - a)
                    for t, (a, b) in zip(inp, bounds, strict=True)]
        order = sorted(range(len(inp)), key=lambda i: -widths[i])  # widest part first, with the bias
        y = None
        for i in order:
            a, b = bounds[i]
            z = F.conv2d(inp[i], weight[:, a:b], bias if y is None else None)
            y = z if y is None else y + z
        return y

