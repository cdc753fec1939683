"""A PyTorch module that runs a frozen TensorFlow inference graph of convolutions.

Supported ops: ``Placeholder``, ``Const``, ``Conv2D``, ``DepthwiseConv2dNative``, ``BiasAdd``, ``Relu``,
``Relu6``, ``ConcatV2`` (channel axis), ``MaxPool``, ``Identity``; NHWC graphs with ``SAME`` or ``VALID``
padding. Convolution + BiasAdd (+ Relu) chains are fused into one step. Weights become frozen
parameters, so gradients flow to the input only unless the caller unfreezes them.

Convention: ``forward`` takes and returns NCHW tensors (weights are transposed at load time); inside, it
computes in PyTorch's channels-last memory format, which oneDNN runs 1.5-3x faster on the CPU than
contiguous NCHW for depthwise and 1x1 convolutions; 1x1 convolutions are single GEMMs on the
channels-last view. A 1x1 depthwise convolution feeding a 1x1 convolution (the last layer of each
OpenPose stage) is folded into it (exact up to rounding). TensorFlow's ``SAME`` padding is reproduced
exactly, including its asymmetric case (a stride-2 convolution on an even size pads 0 before and 1 after);
the first convolution gets its padding with the channels-last copy of the input. The kernels and their
oneDNN fast paths live in :mod:`._graph_ops`.
"""

from __future__ import annotations

from dataclasses import dataclass
from pathlib import Path

import torch
import torch.nn.functional as F
from torch import nn

from ._fused import FusedCache, run_fused
from ._graph_ops import (
    conv_same,
    maxpool_same,
    pad_channels_last,
    pointwise,
    pointwise_parts,
    same_padding,
    thin_runs,
)
from .graphdef import Node, read_graphdef

_SUPPORTED = {"Placeholder", "Const", "Conv2D", "DepthwiseConv2dNative", "BiasAdd", "Relu", "Relu6",
              "ConcatV2", "MaxPool", "Identity"}


class UnsupportedGraphError(ValueError):
    """The GraphDef uses an op, layout or attribute this port does not implement."""


@dataclass(frozen=True)
class GraphStep:
    """One fused op: ``kind`` in conv|dwconv|concat|maxpool|bias|relu|relu6|identity."""

    name: str
    kind: str
    inputs: tuple[str, ...]
    stride: int = 1
    kernel: int = 1
    padding: str = "SAME"
    relu: str = ""  # "", "relu" or "relu6" fused after the op
    param: str = ""  # key into the module's parameter dict
    biased: bool = False  # a BiasAdd was fused into this conv (else its bias parameter is zeros, unused)


@dataclass(frozen=True)
class _Parts:
    """A channel concat kept as its parts (see ``TFGraphNet._find_split_concats``)."""

    tensors: tuple[torch.Tensor, ...]


def _activate(y: torch.Tensor, relu: str) -> torch.Tensor:
    """The fused activation of a step, in place: "" (none), "relu" or "relu6"."""
    if relu == "relu":
        return F.relu_(y)
    if relu == "relu6":
        return F.hardtanh_(y, 0.0, 6.0)
    return y


def _join_thin(parts: list[torch.Tensor]) -> tuple[torch.Tensor, ...]:
    """A split concat's parts with adjacent thin ones concatenated, grouped by :func:`thin_runs` (the
    OpenPose stage inputs: 38 + 19 channels -> one 57-channel part beside the 864-channel features)."""
    out, at = [], 0
    for run in thin_runs([t.shape[1] for t in parts]):
        out.append(parts[at] if len(run) == 1 else torch.cat(parts[at:at + len(run)], dim=1))
        at += len(run)
    return tuple(out)


def _plain(name: str) -> str:
    return name.replace("/", "__").replace(".", "_").replace(":", "_")


def _check_nhwc(node: Node) -> None:
    fmt = node.attrs.get("data_format", "NHWC")
    if fmt != "NHWC":
        raise UnsupportedGraphError(f"node {node.name}: data_format {fmt} (only NHWC graphs are supported)")
    dil = node.attrs.get("dilations", [1, 1, 1, 1])
    if list(dil) != [1, 1, 1, 1]:
        raise UnsupportedGraphError(f"node {node.name}: dilations {dil} are not supported")


class TFGraphNet(nn.Module):
    """Executes a frozen NHWC TensorFlow graph in PyTorch (NCHW).

    Args:
        nodes: parsed graph nodes (see :func:`read_graphdef`).
        input_name: the ``Placeholder`` fed by ``forward``.
        output_name: the node whose value ``forward`` returns.

    Shapes: ``forward(x)`` takes (N, C, H, W) float in the graph's own input units and returns the output
    node's value as (N, C', H', W').
    """

    fuse: bool = True  # compile repeated inference shapes with oneDNN Graph on the CPU (see _fused)

    def __init__(self, nodes: list[Node], input_name: str, output_name: str):
        super().__init__()
        self._fused = FusedCache()
        by_name = {n.name: n for n in nodes}
        for key in (input_name, output_name):
            if key not in by_name:
                raise UnsupportedGraphError(f"graph has no node named {key!r}")
        consumers: dict[str, int] = {}
        for n in nodes:
            for i in n.inputs:
                consumers[i] = consumers.get(i, 0) + 1
        self.input_name, self.output_name = input_name, output_name
        self.weights = nn.ParameterDict()
        steps: list[GraphStep] = []
        alias: dict[str, str] = {}  # fused-away node -> node that now carries its value
        folded: dict[str, torch.Tensor] = {}  # 1x1 depthwise node -> its scale, awaiting its consumer
        done: set[str] = set()

        # topological order from the output backwards
        order: list[str] = []
        seen: set[str] = set()

        def visit(name: str) -> None:
            stack = [(name, False)]
            while stack:
                cur, expanded = stack.pop()
                if expanded:
                    order.append(cur)
                    continue
                if cur in seen:
                    continue
                seen.add(cur)
                stack.append((cur, True))
                for i in by_name[cur].inputs:
                    if i not in by_name:
                        raise UnsupportedGraphError(f"node {cur}: input {i!r} is not in the graph")
                    stack.append((i, False))

        visit(output_name)

        def const(name: str) -> torch.Tensor:
            node = by_name[name]
            if node.op != "Const":
                raise UnsupportedGraphError(f"expected a Const for {name}, got {node.op}")
            return torch.from_numpy(node.attrs["value"])

        def single_consumer(name: str, op: str) -> Node | None:
            nxt = [n for n in nodes if name in n.inputs]
            if len(nxt) == 1 and consumers.get(name) == 1 and nxt[0].op == op and name != output_name:
                return nxt[0]
            return None

        for name in order:
            node = by_name[name]
            if node.op not in _SUPPORTED:
                raise UnsupportedGraphError(f"node {name}: op {node.op} is not supported by TFGraphNet")
            if name in done or node.op in ("Const", "Placeholder"):
                continue
            src = lambda i: alias.get(i, i)  # noqa: E731
            if node.op in ("Conv2D", "DepthwiseConv2dNative"):
                _check_nhwc(node)
                w = const(node.inputs[1])  # (kh, kw, cin, cout) or (kh, kw, cin, mult)
                scale = None
                if node.op == "Conv2D" and tuple(w.shape[:2]) == (1, 1):
                    prev = by_name[node.inputs[0]]
                    if prev.name in folded:  # 1x1 depthwise scale folded into this 1x1 conv
                        scale = folded.pop(prev.name)
                        node = Node(node.name, node.op, (prev.inputs[0], node.inputs[1]), node.attrs)
                kh, kw = w.shape[:2]
                if kh != kw:
                    raise UnsupportedGraphError(f"node {name}: non-square kernel {kh}x{kw}")
                strides = node.attrs.get("strides", [1, 1, 1, 1])
                if strides[1] != strides[2]:
                    raise UnsupportedGraphError(f"node {name}: unequal strides {strides}")
                if node.op == "DepthwiseConv2dNative" and self._foldable(node, w, by_name, consumers,
                                                                         output_name, nodes):
                    folded[name] = w[0, 0, :, 0].clone()  # per-channel scale, applied by the consumer
                    continue
                if node.op == "Conv2D":
                    weight = w.permute(3, 2, 0, 1).contiguous()
                    if scale is not None:
                        weight = weight * scale.view(1, -1, 1, 1)
                    kind = "conv"
                else:
                    cin, mult = w.shape[2], w.shape[3]
                    weight = w.permute(2, 3, 0, 1).reshape(cin * mult, 1, kh, kw).contiguous()
                    kind = "dwconv"
                bias = torch.zeros(weight.shape[0])
                out_name = name
                nxt = single_consumer(name, "BiasAdd")
                biased = nxt is not None
                if nxt is not None:
                    bias = const(nxt.inputs[1]).float()
                    alias[out_name] = nxt.name
                    done.add(nxt.name)
                    out_name = nxt.name
                relu = ""
                for op, tag in (("Relu", "relu"), ("Relu6", "relu6")):
                    r = single_consumer(out_name, op)
                    if r is not None:
                        relu = tag
                        done.add(r.name)
                        out_name = r.name
                        break
                key = _plain(name)
                weight = weight.float().contiguous(memory_format=torch.channels_last)
                self.weights[key + "__w"] = nn.Parameter(weight, requires_grad=False)
                self.weights[key + "__b"] = nn.Parameter(bias, requires_grad=False)
                steps.append(GraphStep(out_name, kind, (src(node.inputs[0]),), int(strides[1]), int(kh),
                                   node.attrs.get("padding", "SAME"), relu, key, biased))
            elif node.op == "BiasAdd":
                key = _plain(name)
                self.weights[key + "__b"] = nn.Parameter(const(node.inputs[1]).float(), requires_grad=False)
                steps.append(GraphStep(name, "bias", (src(node.inputs[0]),), param=key))
            elif node.op in ("Relu", "Relu6", "Identity"):
                steps.append(GraphStep(name, node.op.lower(), (src(node.inputs[0]),)))
            elif node.op == "ConcatV2":
                axis = int(const(node.inputs[-1]).item())
                if axis not in (3, -1):
                    raise UnsupportedGraphError(f"node {name}: concat on axis {axis} (only channels)")
                steps.append(GraphStep(name, "concat", tuple(src(i) for i in node.inputs[:-1])))
            elif node.op == "MaxPool":
                _check_nhwc(node)
                k = node.attrs["ksize"]
                s = node.attrs["strides"]
                if k[1] != k[2] or s[1] != s[2]:
                    raise UnsupportedGraphError(f"node {name}: non-square pooling {k} {s}")
                steps.append(GraphStep(name, "maxpool", (src(node.inputs[0]),), int(s[1]), int(k[1]),
                                   node.attrs.get("padding", "SAME")))
        if folded:
            raise UnsupportedGraphError(f"internal: unconsumed folded nodes {sorted(folded)}")
        self._steps = steps
        self._output = alias.get(output_name, output_name)
        # how many later steps read each value, so intermediate tensors are freed early
        last_use: dict[str, int] = {}
        for idx, st in enumerate(steps):
            for i in st.inputs:
                last_use[i] = idx
        self._free_after = [[i for i in st.inputs if last_use.get(i) == idx and i != self._output]
                            for idx, st in enumerate(steps)]
        self._split_concats = self._find_split_concats()
        # a k x k conv that is the graph input's only reader gets its padding with the channels-last copy
        readers = [st for st in steps if self.input_name in st.inputs]
        self._entry_conv = (readers[0] if len(readers) == 1 and readers[0].kind in ("conv", "dwconv")
                            and readers[0].kernel > 1 and readers[0].inputs == (self.input_name,) else None)

    @property
    def steps(self) -> tuple[GraphStep, ...]:
        """The fused ops in execution order (for other executors of the same graph, e.g. attribution)."""
        return tuple(self._steps)

    @property
    def free_after(self) -> tuple[tuple[str, ...], ...]:
        """Per step, the values whose last reader it is (an executor may drop them after the step)."""
        return tuple(tuple(f) for f in self._free_after)

    @property
    def output_value(self) -> str:
        """The value the network returns: ``output_name``, or what an Identity chain aliases it to."""
        return self._output

    def _find_split_concats(self) -> frozenset[str]:
        """Concats that need not be materialised: every consumer is a bias-free, ReLU-free, stride-1
        depthwise conv, and every consumer of those is a 1x1 conv. Depthwise acts per channel and a 1x1
        conv is a sum over channel blocks, so the concat's parts are carried separately and the 1x1
        conv accumulates one GEMM per part (the OpenPose stage inputs: 921 channels, 5 stages)."""
        readers: dict[str, list[GraphStep]] = {}
        for st in self._steps:
            for i in st.inputs:
                readers.setdefault(i, []).append(st)
        found = set()
        for st in self._steps:
            if st.kind != "concat" or st.name == self._output:
                continue
            dws = readers.get(st.name, [])
            ok = bool(dws) and all(
                d.kind == "dwconv" and d.stride == 1 and d.kernel % 2 == 1 and d.padding == "SAME"
                and not d.relu and d.name != self._output
                and not torch.any(self.weights[d.param + "__b"]).item()
                and readers.get(d.name)
                and all(r.kind == "conv" and r.kernel == 1 and r.stride == 1 for r in readers[d.name])
                for d in dws)
            if ok:
                found.add(st.name)
        return frozenset(found)

    @staticmethod
    def _foldable(node: Node, w: torch.Tensor, by_name, consumers, output_name, nodes) -> bool:
        """A 1x1, multiplier-1, stride-1 depthwise conv whose only consumer is a 1x1 Conv2D."""
        if tuple(w.shape[:2]) != (1, 1) or w.shape[3] != 1 or node.name == output_name:
            return False
        if list(node.attrs.get("strides", [1, 1, 1, 1])) != [1, 1, 1, 1] or consumers.get(node.name) != 1:
            return False
        nxt = [n for n in nodes if node.name in n.inputs]
        if len(nxt) != 1 or nxt[0].op != "Conv2D" or nxt[0].inputs[0] != node.name:
            return False
        wn = by_name[nxt[0].inputs[1]]
        return wn.op == "Const" and tuple(wn.attrs["value"].shape[:2]) == (1, 1)

    def forward(self, x: torch.Tensor) -> torch.Tensor:
        """Run the graph: x (N, C, H, W) in the graph's input units -> output node value (N, C', H', W').

        When no gradient can be asked for (grad mode off, or neither x nor any weight requires grad),
        the steps run in inference mode, which skips autograd's bookkeeping on every call (~1 ms per
        pass), and on the CPU an input shape seen repeatedly is compiled with oneDNN Graph (see
        :mod:`._fused`; ``fuse = False`` turns that off); the returned tensor is an ordinary one."""
        p = self.weights._parameters  # plain dict: ParameterDict lookups cost ~2 us each, 250 per pass
        if torch.is_inference_mode_enabled():
            out = run_fused(self, self._fused, x, p) if self.fuse else None
            return (self._run(x, p) if out is None else out).contiguous()
        if not torch.is_grad_enabled() or not (x.requires_grad or any(t.requires_grad for t in p.values())):
            with torch.inference_mode():
                out = run_fused(self, self._fused, x, p) if self.fuse else None
                if out is None:
                    out = self._run(x, p)
            return out.clone(memory_format=torch.contiguous_format)  # not an inference tensor
        return self._run(x, p).contiguous()

    def _run(self, x: torch.Tensor, p: dict[str, torch.Tensor]) -> torch.Tensor:
        """The steps on x (N, C, H, W); returns the output node's value (channels-last memory)."""
        entry = self._entry_conv
        if entry is not None and entry.padding == "SAME":  # pad while converting to channels-last
            x = pad_channels_last(x, same_padding(x.shape[-2], entry.kernel, entry.stride),
                                  same_padding(x.shape[-1], entry.kernel, entry.stride))
        else:
            x = x.contiguous(memory_format=torch.channels_last)
        env: dict[str, torch.Tensor | _Parts] = {self.input_name: x}
        for st, free in zip(self._steps, self._free_after, strict=True):
            kind = st.kind
            first = env[st.inputs[0]]
            if kind in ("conv", "dwconv"):
                weight = p[st.param + "__w"]
                bias = p[st.param + "__b"] if st.biased else None  # oneDNN spends ~20 us on a bias
                if isinstance(first, _Parts):
                    y = self._on_parts(st, first, weight, bias)
                elif kind == "conv" and st.kernel == 1 and st.stride == 1 and st.relu != "relu6":
                    y = pointwise(first, weight, bias, st.relu == "relu")
                else:
                    groups = weight.shape[0] if kind == "dwconv" else 1
                    padding = "VALID" if st is entry else st.padding  # the entry conv's input is padded
                    if st.relu == "relu6":
                        y = _activate(conv_same(first, weight, bias, st.stride, padding, groups), "relu6")
                    else:
                        y = conv_same(first, weight, bias, st.stride, padding, groups, st.relu == "relu")
            elif kind == "concat":
                parts = [env[i] for i in st.inputs]
                y = _Parts(_join_thin(parts)) if st.name in self._split_concats else torch.cat(parts, dim=1)
            elif kind == "maxpool":
                y = maxpool_same(first, st.kernel, st.stride, st.padding)
            elif kind == "bias":
                y = first + p[st.param + "__b"].view(1, -1, 1, 1)
            elif kind == "relu":
                y = F.relu(first)
            elif kind == "relu6":
                y = F.relu6(first)
            else:  # identity
                y = first
            env[st.name] = y
            for i in free:
                del env[i]
        return env[self._output]

    @staticmethod
    def _on_parts(st: GraphStep, parts: _Parts, weight: torch.Tensor, bias: torch.Tensor):
        """A depthwise conv (-> parts) or 1x1 conv (-> one tensor) applied to a split concat."""
        if st.kind == "dwconv":
            out, c0 = [], 0
            for t in parts.tensors:
                c1 = c0 + t.shape[1]
                out.append(conv_same(t, weight, None, 1, "SAME", c1 - c0, rows=(c0, c1)))
                c0 = c1
            return _Parts(tuple(out))
        if st.relu == "relu6":
            return _activate(pointwise_parts(parts.tensors, weight, bias), "relu6")
        return pointwise_parts(parts.tensors, weight, bias, st.relu == "relu")

    @classmethod
    def from_file(cls, path: str | Path, input_name: str, output_name: str) -> TFGraphNet:
        """Build from a ``.pb`` file; see :func:`read_graphdef` for the errors it raises."""
        return cls(read_graphdef(path), input_name, output_name)
