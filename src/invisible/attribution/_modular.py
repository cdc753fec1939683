"""A module-per-op twin of a :class:`~invisible.models.TFGraphNet`, for DeepLift and LRP.

Why: Captum's DeepLift and LRP find the layers they treat specially through ``nn.Module`` hooks
(DeepLift: ``nn.ReLU`` and ``nn.MaxPool2d`` instances, each used once; LRP: every leaf module must be a
layer with a rule, e.g. ``nn.Conv2d``/``nn.MaxPool2d``, or a known activation, e.g. ``nn.ReLU``).
The ported graph executor calls ``F.conv2d``/``F.relu`` functionally, so on it DeepLift silently
degrades to gradient x (input - baseline) and LRP has no layers. The twin runs the same steps with one
``nn.Conv2d``, ``nn.ReLU`` or ``nn.MaxPool2d`` per op, sharing the original's (frozen) weight tensors;
TensorFlow ``SAME`` padding is applied functionally before each op (zeros before convolutions,
edge replication before max-pooling, which gives the same maximum as -inf padding because every
padded window also contains the replicated edge cell, and keeps DeepLift's differences finite).

Each op gets its own view of its input tensor (``view_as``, no copy): Captum's LRP hooks a layer's input
tensor, and two layers reading one tensor (the stage branches) would otherwise share, and double, one
hook. Its outputs equal the original's bit for bit (tested); the original stays the reference.
"""

from __future__ import annotations

import torch
import torch.nn.functional as F
from torch import nn

from ..models.posenet import PoseMaps, PoseNet
from ..models.tf_graph import TFGraphNet, same_padding


def _same(x: torch.Tensor, kernel: int, stride: int, padding: str) -> tuple[int, int, int, int]:
    if padding == "VALID":
        return 0, 0, 0, 0
    ph = same_padding(x.shape[-2], kernel, stride)
    pw = same_padding(x.shape[-1], kernel, stride)
    return pw[0], pw[1], ph[0], ph[1]


class ModularGraph(nn.Module):
    """The steps of a :class:`TFGraphNet` as one module per op (see the module docstring).

    Shapes: ``forward(x)`` takes (N, C, H, W) in the graph's input units and returns the output node's
    value (N, C', H', W'), like the original.
    """

    def __init__(self, graph: TFGraphNet):
        super().__init__()
        self._steps = graph.steps
        self._free_after = graph.free_after
        self._input, self._output = graph.input_name, graph.output_value
        self.ops = nn.ModuleList()
        self._op_of: list[int] = []  # index into self.ops for each step, -1 if none
        w = graph.weights
        self.__dict__["_biases"] = {st.param: w[st.param + "__b"] for st in graph.steps if st.kind == "bias"}
        self.unsupported = sorted({"relu6" for st in graph.steps if "relu6" in (st.kind, st.relu)})
        for st in graph.steps:
            if st.kind in ("conv", "dwconv"):
                weight, bias = w[st.param + "__w"], w[st.param + "__b"]
                groups = weight.shape[0] if st.kind == "dwconv" else 1
                conv = nn.Conv2d(weight.shape[1] * groups, weight.shape[0], st.kernel, st.stride, 0,
                                 groups=groups)
                conv.weight, conv.bias = weight, bias  # shared, frozen
                block = [conv]
                if st.relu == "relu":
                    block.append(nn.ReLU())
                elif st.relu == "relu6":
                    block.append(nn.ReLU6())
                self.ops.append(nn.Sequential(*block) if len(block) > 1 else conv)
            elif st.kind == "relu":
                self.ops.append(nn.ReLU())
            elif st.kind == "relu6":
                self.ops.append(nn.ReLU6())
            elif st.kind == "maxpool":
                self.ops.append(nn.MaxPool2d(st.kernel, st.stride))
            else:
                self._op_of.append(-1)
                continue
            self._op_of.append(len(self.ops) - 1)

    def forward(self, x: torch.Tensor) -> torch.Tensor:
        env: dict[str, torch.Tensor] = {self._input: x.contiguous(memory_format=torch.channels_last)}
        for st, op_i, free in zip(self._steps, self._op_of, self._free_after, strict=True):
            if st.kind in ("conv", "dwconv"):
                inp = env[st.inputs[0]]
                pad = _same(inp, st.kernel, st.stride, st.padding)
                y = self.ops[op_i](F.pad(inp, pad) if any(pad) else inp.view_as(inp))
            elif st.kind == "maxpool":
                inp = env[st.inputs[0]]
                pad = _same(inp, st.kernel, st.stride, st.padding)
                y = self.ops[op_i](F.pad(inp, pad, mode="replicate") if any(pad) else inp.view_as(inp))
            elif st.kind == "bias":
                y = env[st.inputs[0]] + self._biases[st.param].view(1, -1, 1, 1)
            elif st.kind == "concat":
                y = torch.cat([env[i] for i in st.inputs], dim=1)
            elif st.kind == "identity":
                y = env[st.inputs[0]]
            else:  # relu / relu6 as standalone modules
                y = self.ops[op_i](env[st.inputs[0]])
            env[st.name] = y
            for i in free:
                env.pop(i, None)
        return env[self._output].contiguous()


class ModularPoseNet(PoseNet):
    """A :class:`PoseNet` whose graph runs as :class:`ModularGraph`; same input and output as ``model``.

    The original model is kept outside the module tree (so LRP sees only the per-op layers) and only
    its ``preprocess`` (RGB -> the network's input layout) is used.
    """

    captum_layers = True

    def __init__(self, model: PoseNet):
        super().__init__()
        self.name, self.stride = f"{model.name}_modular", model.stride
        self.__dict__["_source"] = model  # not registered as a submodule on purpose
        self.net = ModularGraph(model.graph)

    def preprocess(self, images: torch.Tensor) -> torch.Tensor:
        return self._source.preprocess(images)

    def _forward_raw(self, x: torch.Tensor) -> torch.Tensor:
        return self.net(x)

    def forward(self, images: torch.Tensor) -> PoseMaps:
        return super().forward(images)


def module_layers(model: nn.Module) -> nn.Module | None:
    """A model Captum's DeepLift/LRP can hook: the modular twin of a graph-executor model, ``model``
    itself when it declares ``captum_layers = True`` (every nonlinearity an ``nn.Module`` used once),
    otherwise None."""
    if isinstance(getattr(model, "graph", None), TFGraphNet):
        return ModularPoseNet(model)
    if getattr(model, "captum_layers", False):
        return model
    return None
