"""``invisible explain``: attribute a joint's heat-map peak to the input pixels and write a run folder.

Run folder (see :mod:`.runs`)::

    OUT/config.yaml          the resolved command configuration
    OUT/figures/explain.png  input | joint heat map + mask | one panel per method (over input edges)
    OUT/figures/occlusion_study.png   with --occlude: skeletons before/after + attributions when hidden
    OUT/artifacts/input.png, target_weights.npy (57, h, w), <method>.npy (3, H, W), <method>_heat.npy (H, W)
    OUT/artifacts/occluded.png, occluded_<method>.npy, occluded_<method>_heat.npy   (with --occlude)
    OUT/metrics.json, metrics.csv   target values, completeness gaps, seconds per method; people counts
    OUT/log.txt

Attribution arrays are in the pixels of the network input (the image after ``--size`` resizing).
Resuming the same folder with the same configuration reuses the methods already written.
"""

from __future__ import annotations

import json
from collections.abc import Mapping, Sequence
from dataclasses import dataclass
from pathlib import Path

import numpy as np
import torch

from .._checks import check_choice
from ..attribution.explain import METHODS, SIGNED, Attribution, explain, method_options
from ..attribution.occlusion_study import OcclusionStudy, occlusion_study
from ..attribution.targets import PeakTarget
from ..data.images import DEFAULT_MAX_PIXELS, fit_size, load_image, resize, save_image
from ..models import PoseNet
from ..pose.decode import decode
from ..runs import RunFolder, atomic_write_text


@dataclass(frozen=True)
class ExplainRun:
    """What :func:`run_explain` computed: the network input (1, 3, H, W), the target, per-method
    attributions on it, and the occlusion study when rectangles were given."""

    images: torch.Tensor
    target: PeakTarget
    attributions: dict[str, Attribution]
    study: OcclusionStudy | None
    out: Path


def parse_methods(text: str) -> list[str]:
    """``"saliency,grad_input"`` -> a list of known method names (clear error listing them otherwise)."""
    methods = [m.strip() for m in text.split(",") if m.strip()]
    if not methods:
        check_choice("", METHODS, "attribution method")
    for m in methods:
        check_choice(m, METHODS, "attribution method")
    return methods


def parse_options(items: Sequence[str]) -> dict[str, dict]:
    """``["integrated_gradients.steps=32", "occlusion.patch=24"]`` -> ``{method: {option: value}}``.

    Values are read as YAML scalars (``32`` -> int, ``0.5`` -> float, ``l2`` -> str); names are checked
    by :func:`~invisible.attribution.method_options` with the valid ones listed on error.
    """
    import yaml

    from .._checks import ShapeError

    out: dict[str, dict] = {}
    for item in items:
        key, sep, value = item.partition("=")
        method, dot, name = key.partition(".")
        if not (sep and dot and name):
            raise ShapeError(f"--set {item!r}: expected METHOD.OPTION=VALUE, "
                             "e.g. integrated_gradients.steps=32")
        check_choice(method, METHODS, "attribution method")
        out.setdefault(method, {})[name] = yaml.safe_load(value)
    for method, opts in out.items():
        method_options(method, **opts)
    return out


def run_explain(model: PoseNet, path: str | Path, joint: str, methods: Sequence[str], out: str | Path,
                config: Mapping, size: tuple[int, int] | None = (368, 432), keep_aspect: bool = False,
                rects: Sequence[Sequence[int]] = (), options: Mapping[str, Mapping] | None = None,
                quantile: float = 0.99, edges: str = "canny", settings: str = "tf_pose",
                max_pixels: int = DEFAULT_MAX_PIXELS) -> ExplainRun:
    """Explain ``joint`` in one image file with each method and write the run folder ``out``.

    Everything that can fail on user input (file, joint, methods, options, a joint without a peak) fails
    before the folder is written.
    """
    from ..viz.attribution import EDGES, explain_figure, study_figure

    opts = {m: dict((options or {}).get(m, {})) for m in methods}
    for m in methods:
        method_options(m, **opts[m])
    check_choice(edges, EDGES, "edge detector")
    target = PeakTarget(joint, quantile=quantile)
    image = load_image(path, max_pixels)
    h0, w0 = image.shape[-2:]
    x = resize(image, (h0, w0) if size is None else fit_size(h0, w0, size, keep_aspect))[None]
    with torch.no_grad():
        maps = model(x)
    weights = target.weights(maps, tuple(x.shape[2:]))  # NoPeakError before anything is written

    run = RunFolder(out, dict(config))
    save_image(x[0], run.artifacts / "input.png")
    run.save_npy("target_weights.npy", weights[0].cpu().numpy())
    attributions = _explain_all(run, model, x, target, methods, opts, prefix="")
    explain_figure(x[0], maps, target, weights, attributions, run.figures / "explain.png", edges)
    rows = [_row("clean", m, a) for m, a in attributions.items()]
    metrics = {"image": str(path), "input_size": list(x.shape[2:]), "joint": joint,
               "target_value": float(attributions[methods[0]].target_value[0]) if methods else None,
               "people": len(decode(maps, tuple(x.shape[2:]), settings)[0]),
               "methods": {m: _summary(a) for m, a in attributions.items()}}
    study = None
    if rects:
        study = occlusion_study(model, x, joint, rects, methods, opts, quantile, settings)
        save_image(study.occluded, run.artifacts / "occluded.png")
        for m, a in study.attributions.items():
            _save_attribution(run, "occluded_", m, a)
        with torch.no_grad():
            maps_o = model(study.occluded[None])
        study_figure(study, maps_o, run.figures / "occlusion_study.png", edges)
        rows += [_row("occluded", m, a) for m, a in study.attributions.items()]
        metrics["occlusion"] = {
            "rects": [list(r) for r in study.rects], "joint_hidden": study.joint_hidden,
            "target": study.target.label(), "people_before": len(study.people_before),
            "people_after": len(study.people_after),
            "methods": {m: _summary(a) for m, a in study.attributions.items()}}
        run.log(f"occluded {study.rects}: {joint} {'hidden' if study.joint_hidden else 'still detected'}, "
                f"people {len(study.people_before)} -> {len(study.people_after)}")
    run.write_csv("metrics.csv", rows)
    run.write_json("metrics.json", metrics)
    run.log("done")
    return ExplainRun(x, target, attributions, study, run.root)


def _explain_all(run: RunFolder, model, x, target, methods, opts, prefix: str) -> dict[str, Attribution]:
    out = {}
    for m in methods:
        cached = _load_attribution(run, prefix, m) if run.resumed else None
        if cached is not None:
            run.log(f"{prefix}{m}: reused from the previous run")
            out[m] = cached
            continue
        a = explain(model, x, target, m, **opts[m])
        _save_attribution(run, prefix, m, a)
        gap = "" if a.completeness_gap is None else f", completeness gap {float(a.completeness_gap[0]):.4g}"
        run.log(f"{prefix}{m}: {a.seconds:.2f} s{gap}")
        out[m] = a
    return out


def _summary(a: Attribution) -> dict:
    return {"seconds": a.seconds, "target_value": float(a.target_value[0]),
            "baseline_value": None if a.baseline_value is None else float(a.baseline_value[0]),
            "completeness_gap": None if a.completeness_gap is None else float(a.completeness_gap[0]),
            "relative_gap": None if a.relative_gap is None else float(a.relative_gap[0]),
            "attribution_sum": float(a.attributions[0].sum()), "options": a.options}


def _row(image: str, method: str, a: Attribution) -> dict:
    s = _summary(a)
    s.pop("options")
    return {"image": image, "method": method, **s}


def _save_attribution(run: RunFolder, prefix: str, method: str, a: Attribution) -> None:
    run.save_npy(f"{prefix}{method}.npy", a.attributions[0].cpu().numpy())
    run.save_npy(f"{prefix}{method}_heat.npy", a.heat[0].cpu().numpy())
    atomic_write_text(run.artifacts / f"{prefix}{method}.json", json.dumps(_summary(a), default=str))


def _load_attribution(run: RunFolder, prefix: str, method: str) -> Attribution | None:
    files = [run.artifacts / f"{prefix}{method}{s}" for s in (".npy", "_heat.npy", ".json")]
    if not all(f.is_file() for f in files):
        return None
    meta = json.loads(files[2].read_text())
    weights = torch.from_numpy(np.load(run.artifacts / "target_weights.npy"))[None]

    def t(key):
        return None if meta[key] is None else torch.tensor([meta[key]])

    attributions, heat = (torch.from_numpy(np.load(f))[None] for f in files[:2])
    return Attribution(method, attributions, heat, method in SIGNED, t("target_value"), t("baseline_value"),
                       t("completeness_gap"), weights, meta["options"], meta["seconds"])


__all__ = ["ExplainRun", "parse_methods", "parse_options", "run_explain"]
