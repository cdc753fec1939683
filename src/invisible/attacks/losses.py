"""Attack losses and regularisers, one module for every attack in the project.

Every loss returns one value per sample, shape (N,), so the shared loop (:mod:`invisible.attacks.loop`)
can report per-image numbers and average over a batch itself.

Convention:
    - Maps are :class:`invisible.models.PoseMaps`: heat maps (N, 19, h, w) with channel
      :data:`~invisible.pose.skeleton.BACKGROUND` the background, PAFs (N, 38, h, w). The 57 channels of
      :meth:`PoseMaps.concat` are heat maps first, then PAFs. Sums run over map cells (not input pixels).
    - Images and perturbations are (N, 3, H, W) float RGB in 0..255; palettes and vertex colours are RGB
      in 0..255 too.

The background channel: the network's background map is near 1 everywhere, so a literal 57-channel
suppression sum (thesis eq. 4.8) is dominated by it (about 2,400 of 2,460 per 368x432 image), and pushing
it down *raises* the part maps, so the decoder finds phantom people. :func:`suppression_l2` therefore
excludes it by default (``background="exclude"``), can pull it towards 1 (``"towards_one"``), and keeps
the thesis's literal form as ``background="literal"``.
"""

from __future__ import annotations

from dataclasses import dataclass
from typing import Literal

import torch

from .._checks import InvisibleError, ShapeError, UnknownNameError, check_shape
from ..models.posenet import PoseMaps
from ..pose.skeleton import BACKGROUND, NUM_HEATMAPS, NUM_JOINTS, NUM_PAFS

NUM_CHANNELS = NUM_HEATMAPS + NUM_PAFS
"""57: the channels of :meth:`PoseMaps.concat`."""

Part = Literal["all", "heatmaps", "pafs"]
Background = Literal["exclude", "towards_one", "literal"]
PARTS = ("all", "heatmaps", "pafs")
BACKGROUNDS = ("exclude", "towards_one", "literal")


def _check_choice(value: str, choices: tuple[str, ...], what: str) -> None:
    if value not in choices:
        raise UnknownNameError(f"unknown {what} {value!r}; choose one of {', '.join(choices)}")


def channel_weights(part: Part = "all", background: Background = "exclude",
                    weights: torch.Tensor | None = None, *, device=None, dtype=None) -> torch.Tensor:
    """The (57,) weight of each channel of :meth:`PoseMaps.concat` for an L2 loss.

    Args:
        part: ``"all"`` (heat maps and PAFs), ``"heatmaps"`` (channels 0-18) or ``"pafs"`` (19-56).
        background: how the background heat map (channel 18) enters: ``"exclude"`` (weight 0),
            ``"towards_one"`` or ``"literal"`` (weight 1; the two differ in their target, see
            :func:`suppression_l2`). Ignored for ``part="pafs"``.
        weights: optional (57,) extra per-channel factors, multiplied in.
    """
    _check_choice(part, PARTS, "part")
    _check_choice(background, BACKGROUNDS, "background handling")
    w = torch.ones(NUM_CHANNELS, device=device, dtype=dtype or torch.get_default_dtype())
    if part == "heatmaps":
        w[NUM_HEATMAPS:] = 0
    elif part == "pafs":
        w[:NUM_HEATMAPS] = 0
    if background == "exclude":
        w[BACKGROUND] = 0
    if weights is not None:
        check_shape(weights, (NUM_CHANNELS,), "weights")
        w = w * weights.to(w)
    return w


def _maps_tensor(maps: PoseMaps | torch.Tensor, name: str) -> torch.Tensor:
    x = maps.concat() if isinstance(maps, PoseMaps) else maps
    check_shape(x, ("N", NUM_CHANNELS, "h", "w"), name)
    return x


def weighted_l2(maps: PoseMaps | torch.Tensor, target: PoseMaps | torch.Tensor,
                weights: torch.Tensor, margin: float = 0.0) -> torch.Tensor:
    """sum_c weights_c * sum_cells max(|S_c - y_c| - margin, 0)^2 per sample, shape (N,).

    Args:
        maps: network output, PoseMaps or (N, 57, h, w).
        target: PoseMaps or a tensor broadcastable to (N, 57, h, w) (e.g. (1, 57, h, w) for one target
            pose shared by the batch).
        weights: (57,) per-channel weights, see :func:`channel_weights`.
        margin: a hinge in map units (0 = the plain squared error): differences within +-margin cost
            nothing, so the optimiser stops spending steps on cells no detection sees (the decoder's
            thresholds are 0.05, :mod:`invisible.pose.settings`).
    """
    if not margin >= 0:
        raise InvisibleError(f"margin must be >= 0 (map units), got {margin}")
    x = _maps_tensor(maps, "maps")
    y = target.concat() if isinstance(target, PoseMaps) else target
    if y.dim() != 4 or y.shape[1] != NUM_CHANNELS or tuple(y.shape[-2:]) != tuple(x.shape[-2:]) \
            or y.shape[0] not in (1, x.shape[0]):
        raise ShapeError(f"target maps: expected shape (1 or {x.shape[0]}, {NUM_CHANNELS}, "
                         f"{x.shape[2]}, {x.shape[3]}) to match the network output, got {tuple(y.shape)}; "
                         "build the target at the attacked image size")
    d = x - y.to(x)
    sq = (d.abs() - margin).clamp_min(0) ** 2 if margin else d**2  # (N, 57, h, w)
    return (sq.sum(dim=(2, 3)) * weights.to(x)).sum(dim=1)


def target_l2(maps: PoseMaps | torch.Tensor, target: PoseMaps | torch.Tensor, *, part: Part = "all",
              weights: torch.Tensor | None = None) -> torch.Tensor:
    """Targeted L2 (thesis eq. 4.5): sum over channels of ||S(x)_i - y_i||^2, shape (N,).

    ``target`` is the network's output on an image of a person in the wanted pose, or a pose drawn as maps
    (:func:`invisible.pose.targets.render_pose_maps`). All 57 channels count by default (the target's
    background map is a real target here, unlike in suppression).
    """
    w = channel_weights(part, "literal", weights)
    return weighted_l2(maps, target, w)


def suppression_l2(maps: PoseMaps | torch.Tensor, *, part: Part = "all",
                   background: Background = "exclude", weights: torch.Tensor | None = None,
                   margin: float = 0.0) -> torch.Tensor:
    """Suppression L2 (thesis eq. 4.8): sum ||S(x)_i||^2 over the chosen channels, shape (N,).

    Args:
        part: ``"all"``, ``"heatmaps"`` or ``"pafs"``.
        background: ``"exclude"`` (default: channel 18 is left out), ``"towards_one"`` (adds
            ``sum (1 - S_18)^2``: "no person anywhere" means background 1) or ``"literal"`` (the thesis's
            plain sum over all 57 channels, which pushes the background down and creates phantom parts).
        weights: optional (57,) per-channel factors.
        margin: hinge in map units (see :func:`weighted_l2`); 0 is the thesis's loss.
    """
    x = _maps_tensor(maps, "maps")
    w = channel_weights(part, background, weights, device=x.device, dtype=x.dtype)
    y = torch.zeros(1, NUM_CHANNELS, 1, 1, device=x.device, dtype=x.dtype)
    if background == "towards_one":
        y[0, BACKGROUND] = 1.0
    return weighted_l2(x, y.expand(1, NUM_CHANNELS, *x.shape[2:]), w, margin)


def kl_to_uniform(maps: PoseMaps, *, paf_weight: float = 1.0, normalise: Literal["sum", "softmax"] = "sum",
                  eps: float = 1e-6) -> torch.Tensor:
    """KL divergence of each joint heat map to the uniform distribution plus L2 on the PAFs (thesis 5.1.1).

    Each joint channel c (0-17, not the background) becomes a distribution p_c over its h*w cells:
    ``"sum"`` normalises ``max(S_c, 0) + eps`` by its sum, ``"softmax"`` takes a spatial softmax.
    KL(p_c || U) = sum p log p + log(h*w) is 0 for a flat map and log(h*w) for a single peak.

    Returns:
        (N,): sum over the 18 joint channels of KL(p_c || U) + ``paf_weight`` * sum ||PAF||^2.
    """
    _check_choice(normalise, ("sum", "softmax"), "normalisation")
    heat = maps.heatmaps[:, :NUM_JOINTS].flatten(2)  # (N, 18, h*w)
    cells = heat.shape[-1]
    if normalise == "sum":
        q = heat.clamp_min(0) + eps
        logp = q.log() - q.sum(-1, keepdim=True).log()
    else:
        logp = torch.log_softmax(heat, dim=-1)
    kl = (logp.exp() * logp).sum(-1) + torch.log(torch.tensor(float(cells), dtype=heat.dtype))
    return kl.sum(1) + paf_weight * (maps.pafs ** 2).sum(dim=(1, 2, 3))


# --- regularisers ---------------------------------------------------------------------------------


def _batched(x: torch.Tensor, dims: int) -> torch.Tensor:
    return x[None] if x.dim() == dims - 1 else x


def total_variation(x: torch.Tensor, p: int = 1) -> torch.Tensor:
    """Anisotropic total variation of (N, C, H, W) or (C, H, W) images, shape (N,) (or (1,)).

    ``p=1``: sum |x[i+1,j] - x[i,j]| + |x[i,j+1] - x[i,j]|; ``p=2``: the same with squares. In the
    units of ``x`` (0..255 for images and perturbations).
    """
    x = _batched(x, 4)
    if x.dim() != 4:
        raise ShapeError(f"total_variation: expected (N, C, H, W) or (C, H, W), got {tuple(x.shape)}")
    dy = x[:, :, 1:, :] - x[:, :, :-1, :]
    dx = x[:, :, :, 1:] - x[:, :, :, :-1]
    if p == 1:
        return dy.abs().sum(dim=(1, 2, 3)) + dx.abs().sum(dim=(1, 2, 3))
    if p == 2:
        return (dy ** 2).sum(dim=(1, 2, 3)) + (dx ** 2).sum(dim=(1, 2, 3))
    raise ShapeError(f"total_variation: p must be 1 or 2, got {p}")


def mesh_neighbours(faces: torch.Tensor, num_vertices: int) -> torch.Tensor:
    """Undirected edges (E, 2) of a triangle mesh ``faces`` (F, 3), each edge once, i < j."""
    check_shape(faces, ("F", 3), "faces")
    if faces.numel() and (int(faces.min()) < 0 or int(faces.max()) >= num_vertices):
        raise ShapeError(f"faces: indices must lie in 0..{num_vertices - 1}, "
                         f"got {int(faces.min())}..{int(faces.max())}")
    f = faces.long()
    e = torch.cat([f[:, [0, 1]], f[:, [1, 2]], f[:, [2, 0]]], dim=0)
    e = torch.sort(e, dim=1).values
    return torch.unique(e, dim=0)


def color_laplacian(colors: torch.Tensor, faces: torch.Tensor) -> torch.Tensor:
    """Colour Laplacian of per-vertex colours (thesis eq. 5.1), shape (N,) (or (1,)).

    For every vertex i with mesh neighbours N(i): || c_i - mean_{j in N(i)} c_j ||^2, summed over
    vertices. Vertices without neighbours contribute 0.

    Args:
        colors: (N, V, 3) or (V, 3) vertex colours (any units, e.g. RGB 0..255 or 0..1).
        faces: (F, 3) long triangle indices into the V vertices.
    """
    c = _batched(colors, 3)
    check_shape(c, ("N", "V", "C"), "colors")
    v = c.shape[1]
    edges = mesh_neighbours(faces.to(c.device), v)
    i = torch.cat([edges[:, 0], edges[:, 1]])
    j = torch.cat([edges[:, 1], edges[:, 0]])
    deg = torch.zeros(v, device=c.device, dtype=c.dtype).index_add_(0, i, torch.ones_like(i, dtype=c.dtype))
    nsum = torch.zeros_like(c).index_add_(1, i, c[:, j])  # (N, V, C) sum of neighbour colours
    has = deg > 0
    mean = nsum / deg.clamp_min(1)[None, :, None]
    diff = (c - mean) * has[None, :, None]
    return (diff ** 2).sum(dim=(1, 2))


def non_printability(x: torch.Tensor, palette: torch.Tensor) -> torch.Tensor:
    """Non-printability score against a printable palette, shape (N,).

    For each pixel, the product over palette colours of the Euclidean RGB distance (colours scaled to
    0..1), averaged over pixels (Sharif et al.'s score, per-pixel mean so it does not grow with size).
    It is 0 where a pixel equals a printable colour.

    Args:
        x: (N, 3, H, W) or (3, H, W) RGB 0..255 (an image or a texture).
        palette: (P, 3) printable colours, RGB 0..255.
    """
    x = _batched(x, 4)
    check_shape(x, ("N", 3, "H", "W"), "x")
    check_shape(palette, ("P", 3), "palette")
    px = x.flatten(2).transpose(1, 2)[:, :, None, :] / 255.0  # (N, HW, 1, 3)
    pal = palette.to(x)[None, None] / 255.0  # (1, 1, P, 3)
    d = ((px - pal) ** 2).sum(-1).add(1e-12).sqrt()  # (N, HW, P)
    return d.prod(-1).mean(-1)


def lp_norm(delta: torch.Tensor, p: float = 2) -> torch.Tensor:
    """||delta||_p per sample, shape (N,) (for (N, ...) tensors; a (3, H, W) one counts as N=1).

    ``p`` may be 1, 2 or ``float("inf")``; units of ``delta`` (0..255 for image perturbations).
    """
    d = delta[None] if delta.dim() == 3 else delta
    flat = d.flatten(1)
    if p == float("inf"):
        return flat.abs().amax(1)
    if p == 2:
        return flat.norm(dim=1)
    if p == 1:
        return flat.abs().sum(1)
    raise ShapeError(f"lp_norm: p must be 1, 2 or inf, got {p}")


# --- configured losses, for the loop and the CLI -----------------------------------------------------

LOSSES = ("suppress", "suppress_literal", "target", "kl")


@dataclass(frozen=True)
class PoseLoss:
    """A configured per-sample loss on network output: ``loss(maps, target=None) -> (N,)``.

    Attributes:
        kind: ``"suppress"`` (:func:`suppression_l2`), ``"suppress_literal"`` (the thesis's 57-channel
            sum, i.e. ``background="literal"``), ``"target"`` (:func:`target_l2`, needs a target) or
            ``"kl"`` (:func:`kl_to_uniform`).
        part: channels for the L2 losses: ``"all"``, ``"heatmaps"`` or ``"pafs"``.
        background: background handling for ``"suppress"`` (see :func:`suppression_l2`).
        paf_weight: PAF factor of ``"kl"``.
        margin: hinge of the ``"suppress"`` kinds in map units (:func:`weighted_l2`; 0 = plain L2).
    """

    kind: str = "suppress"
    part: str = "all"
    background: str = "exclude"
    paf_weight: float = 1.0
    margin: float = 0.0

    def __post_init__(self) -> None:
        _check_choice(self.kind, LOSSES, "loss")
        if not self.margin >= 0:
            raise InvisibleError(f"loss margin must be >= 0 (map units), got {self.margin}")
        _check_choice(self.part, PARTS, "part")
        _check_choice(self.background, BACKGROUNDS, "background handling")

    @property
    def needs_target(self) -> bool:
        return self.kind == "target"

    def __call__(self, maps: PoseMaps, target: PoseMaps | torch.Tensor | None = None) -> torch.Tensor:
        if self.kind == "target":
            if target is None:
                raise ShapeError("loss 'target' needs target maps (a target image or a drawn pose)")
            return target_l2(maps, target, part=self.part)
        if self.kind == "kl":
            return kl_to_uniform(maps, paf_weight=self.paf_weight)
        background = "literal" if self.kind == "suppress_literal" else self.background
        return suppression_l2(maps, part=self.part, background=background, margin=self.margin)


__all__ = [
    "BACKGROUNDS", "LOSSES", "NUM_CHANNELS", "PARTS", "PoseLoss", "channel_weights",
    "color_laplacian", "kl_to_uniform", "lp_norm", "mesh_neighbours", "non_printability",
    "suppression_l2", "target_l2", "total_variation", "weighted_l2",
]
