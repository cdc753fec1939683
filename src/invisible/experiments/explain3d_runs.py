"""Run folders of 3D attribution: vertex saliency maps (``explain3d vertices``) and body-parameter attribution
(``explain3d body-params``), :mod:`invisible.attribution.vertex_saliency` and :mod:`.body_params`.

``explain_vertices(out, Explain3DConfig(...))`` writes::

    RUN/metrics.json   views used / skipped, target values, the bones whose vertices carry the most saliency
    RUN/artifacts/saliency_{vertices,colors}_{mean_grad,mean_mag}.npy   (V,) per body vertex
    RUN/artifacts/gradients_vertices.npy, gradients_colors.npy         (K, V, 3) float32 per view
    RUN/artifacts/mesh.npz (saliency_* fields), cameras.json (one view per camera, target value, image)
    RUN/figures/vertex_index_{vertices,colors}.png   magnitude per vertex index (thesis fig. 5.15)
    RUN/figures/views_{vertices,colors}.png          the body coloured with plasma, 4 views, both methods
    RUN/figures/views/az###_el##.png                 each view's render

``explain_body_params(out, BodyParamsConfig(...))`` writes ``bones.csv`` (ranked), ``phenotype.csv``,
``figures/pose_parameters.png`` (per parameter, grouped by bone; fig. 5.20), ``figures/phenotype.png``,
``artifacts/{saliency,grad_input,theta}.npy`` (104, 3) and ``metrics.json``. With ``body="smpl"`` the
parameters are SMPL's 24 joints x axis-angle (arrays (24, 3), rows named by SMPL's joints); the shape is held
fixed, so there is no ``phenotype.csv`` or ``figures/phenotype.png``.
"""

from __future__ import annotations

import time
from dataclasses import asdict, dataclass
from pathlib import Path

import numpy as np
import torch

from ..attribution.targets import PeakTarget
from ..attribution.vertex_saliency import NoDetectedViewError
from ..runs import RunFolder


@dataclass
class Scene3DConfig:
    """What both 3D attributions explain and where from (fields shared by the two run configs)."""

    joint: str = "RWrist"
    """OpenPose part whose masked peak is the target."""
    pose: str = "a_pose"
    """Library pose (:func:`invisible.bodies.pose_names`)."""
    person: int = 0
    """Index into :func:`invisible.bodies.sample_people` (10 people, ``people_seed``)."""
    people_seed: int = 0
    image_size: tuple[int, int] = (256, 256)
    """(H, W) of each view in pixels."""
    distance_m: float = 3.0
    """Camera distance from the body's centre, metres."""
    quantile: float = 0.99
    """Target mask quantile (PeakTarget)."""
    skip: str = "decoded"
    """When a view is skipped: ``decoded`` (no decoded person has the joint), ``peak`` or ``never``."""


@dataclass
class Explain3DConfig(Scene3DConfig):
    """Settings of a vertex saliency run (recorded in ``config.yaml``)."""

    views: int = 36
    """Cameras: 36 = elevations 0/10/20 x azimuth every 30 degrees (see ``view_grid``)."""
    average: str = "both"
    """``both``, ``mean_grad`` (eq. 5.4) or ``mean_mag`` (eq. 5.5): which averages get figures."""
    figure_size: tuple[int, int] = (384, 256)
    """(H, W) pixels of each mesh render in the saliency figures."""


def _scene(cfg, body_model):
    from ..attribution.vertex_saliency import dressed_scene
    from ..bodies import library_poses, sample_people

    person = sample_people(10, cfg.people_seed)[cfg.person]
    angles, _ = library_poses([cfg.pose])
    return person, dressed_scene(
        body_model, person, angles, image_size=tuple(cfg.image_size), distance_m=cfg.distance_m
    )


def _view_name(az: float, el: float) -> str:
    return f"az{round(az):03d}_el{round(el):02d}"


def bone_shares(body_model, values: torch.Tensor, top: int = 10) -> list[dict]:
    """Bones whose vertices (by dominant skinning bone) carry most of the (V,) values, with their share."""
    v = values.detach().double().cpu()
    dom = body_model.dominant_bone.cpu()
    per = torch.zeros(len(body_model.bone_labels), dtype=torch.float64).index_add(0, dom, v)
    total = float(per.sum()) or 1.0
    order = torch.argsort(per, descending=True)[:top].tolist()
    return [{"bone": body_model.bone_labels[i], "share": float(per[i]) / total} for i in order]


def explain_vertices(
    out: str | Path, cfg: Explain3DConfig, net=None, body_model=None, progress: bool = True
) -> dict:
    """Vertex saliency of ``cfg.joint`` over ``cfg.views`` cameras into the run folder ``out``."""
    from .._checks import check_choice
    from ..attribution.vertex_saliency import AVERAGES, SKIP_RULES, view_gradients, view_grid
    from ..bodies import load_body_model
    from ..models import load_model
    from ..viewer import write_cameras, write_mesh

    check_choice(cfg.average, ("both", *AVERAGES), "average")
    check_choice(cfg.skip, SKIP_RULES, "skip rule")
    target = PeakTarget(cfg.joint, quantile=cfg.quantile)  # validates the joint before any work
    run = RunFolder(out, {"command": "explain3d vertices", **asdict(cfg)})
    net = net or load_model("mobilenet_thin")
    body_model = body_model or load_body_model()
    person, scene = _scene(cfg, body_model)
    views = view_grid(cfg.views)
    images: list[torch.Tensor] = []

    def render_fn(inputs, camera):
        img = scene.render(inputs, camera)
        images.append(img.detach()[0])
        return img

    t0 = time.perf_counter()
    tick = _ticker(run, progress)
    result = view_gradients(
        net, render_fn, scene.inputs(), scene.cameras(views), target, views, skip=cfg.skip, progress=tick
    )
    seconds = time.perf_counter() - t0
    run.log(f"{int(result.used.sum())}/{len(views)} views used in {seconds:.1f} s")
    if not bool(result.used.any()):
        raise NoDetectedViewError(
            f"{cfg.joint} is detected in none of the {len(views)} views, so there is no saliency to "
            "average; render larger (--size), bring the camera closer (--distance), use more --views or "
            "pick another joint"
        )
    averages = (
        {name: result.average(name) for name in ("vertices", "colors")} if bool(result.used.any()) else {}
    )
    for name, avg in averages.items():
        for method, values in avg.items():
            run.save_npy(f"saliency_{name}_{method}.npy", values.cpu().numpy())
        run.save_npy(f"gradients_{name}.npy", result.gradients[name].float().cpu().numpy())
    view_rows = []
    for k, (az, el) in enumerate(views):
        rel = f"figures/views/{_view_name(az, el)}.png"
        _save_png(images[k], run.root / rel)
        view_rows.append(
            {
                "name": _view_name(az, el),
                "azimuth_deg": az,
                "elevation_deg": el,
                "distance": cfg.distance_m,
                "image": rel,
                "metrics": {"used": float(result.used[k]), "target": float(result.values[k])},
            }
        )
    write_cameras(
        run, view_rows, target=[float(x) for x in scene.centre], fov_deg=scene.fov_deg, metric="target"
    )
    fields = {f"{name}_{m}": v for name, avg in averages.items() for m, v in avg.items()}
    write_mesh(run, scene.vertices, body_model.faces, saliency=fields or None, vertex_colors=scene.colors)
    methods = list(AVERAGES) if cfg.average == "both" else [cfg.average]
    for name, avg in averages.items():
        _index_plot(
            {m: avg[m] for m in methods},
            run.figures / f"vertex_index_{name}.png",
            f"{cfg.joint}: |d target / d {name}| per vertex ({int(result.used.sum())} views)",
        )
        _views_figure(
            scene,
            tuple(cfg.figure_size),
            {m: avg[m] for m in methods},
            run.figures / f"views_{name}.png",
            f"{cfg.joint} saliency of vertex {name} (plasma, per-row 99th percentile)",
        )
    metrics = {
        "joint": cfg.joint,
        "views": len(views),
        "views_used": int(result.used.sum()),
        "skipped": [_view_name(*views[k]) for k in range(len(views)) if not bool(result.used[k])],
        "target_mean": float(np.nanmean(result.values.numpy())) if bool(result.used.any()) else float("nan"),
        "seconds": seconds,
        "top_bones": {
            f"{name}_{m}": bone_shares(body_model, v)
            for name, avg in averages.items()
            for m, v in avg.items()
        },
        "ratio_mean_grad_to_mean_mag": {
            name: float(avg["mean_grad"].sum() / avg["mean_mag"].sum().clamp_min(1e-30))
            for name, avg in averages.items()
        },
    }
    run.write_json("metrics.json", metrics)
    return metrics


def _ticker(run: RunFolder, progress: bool):
    bar = None
    if progress:
        from tqdm.auto import tqdm

        bar = tqdm(desc="views", unit="view", leave=False)

    def tick(done: int, total: int) -> None:
        if bar is not None:
            bar.total = total
            bar.update(1)
        if done == total or done % 6 == 0:
            run.log(f"view {done}/{total}")

    return tick


def _save_png(image: torch.Tensor, path: Path) -> None:
    import io

    from PIL import Image

    from ..runs import atomic_write_bytes

    buf = io.BytesIO()
    Image.fromarray(image.clamp(0, 255).round().byte().permute(1, 2, 0).cpu().numpy()).save(buf, format="PNG")
    atomic_write_bytes(path, buf.getvalue())


def _index_plot(series: dict[str, torch.Tensor], path: Path, title: str) -> None:
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    from ..viz.attribution import _save_figure

    labels = {"mean_grad": "|mean gradient| (eq. 5.4)", "mean_mag": "mean |gradient| (eq. 5.5)"}
    fig, axes = plt.subplots(len(series), 1, figsize=(8, 2.4 * len(series)), squeeze=False, sharex=True)
    for ax, (name, v) in zip(axes[:, 0], series.items(), strict=True):
        ax.plot(v.detach().cpu().numpy(), lw=0.5)
        ax.set_ylabel(labels.get(name, name), fontsize=8)
    axes[-1, 0].set_xlabel("vertex index")
    axes[0, 0].set_title(title, fontsize=9)
    fig.tight_layout()
    try:
        _save_figure(fig, path)
    finally:
        plt.close(fig)


def _views_figure(scene, size, series: dict[str, torch.Tensor], path: Path, title: str) -> None:
    from ..viz.mesh_views import colormap_colors, render_mesh_views, views_figure

    rows = {
        name: render_mesh_views(scene.vertices, scene.body_model.faces, colormap_colors(v), image_size=size)
        for name, v in series.items()
    }
    views_figure(rows, path, titles=["front", "left", "back", "right"], suptitle=title)


# --- body parameters --------------------------------------------------------------------------------------


@dataclass
class BodyParamsConfig(Scene3DConfig):
    """Settings of a body-parameter attribution run (recorded in ``config.yaml``); ``pose`` is ignored with
    ``protocol_bone``. With ``body="smpl"``, ``pose`` is one of :data:`invisible.bodies.smpl.SMPL_POSES`."""

    body: str = "anny"
    """Body model: ``anny`` (104 bones, 6 phenotype sliders) or ``smpl`` (24 joints; needs ``smpl_model``)."""
    smpl_model: str | None = None
    """Path of an SMPL model file (``.pkl``, smplx's format) for ``body="smpl"``."""
    smpl_pose: str | None = None
    """Optional ``.npy`` of SMPL's 72 pose parameters (radians) to use instead of ``pose``."""
    protocol_bone: str | None = None
    """The thesis's protocol: all axis-angles ~N(0, 1e-3^2) rad, this bone's (anny bone or SMPL joint)
    component set to 0.2."""
    protocol_component: str = "x"
    protocol_value: float = 0.2
    views: int = 4
    """Cameras: ``views`` azimuths evenly spaced at elevation 10 degrees."""
    seed: int = 0
    """Seed of the protocol's jitter."""


BODIES = ("anny", "smpl")
"""Body models of ``explain3d body-params``."""


def explain_body_params(out: str | Path, cfg: BodyParamsConfig, net=None, body_model=None) -> dict:
    """Body-parameter attribution of ``cfg.joint`` into the run folder ``out`` (see the module docstring).

    ``body_model``: an anny model, or for ``body="smpl"`` a loaded :class:`invisible.bodies.smpl.SmplBody`
    (default: read from ``cfg.smpl_model``)."""
    from .._checks import check_choice
    from ..bodies import sample_people
    from ..models import load_model

    check_choice(cfg.body, BODIES, "body")
    target = PeakTarget(cfg.joint, quantile=cfg.quantile)  # validates the joint before any work
    if cfg.body == "smpl":
        body_model, theta = _smpl_setup(cfg, body_model)  # the model file is read before the run folder
    elif cfg.protocol_bone is None:
        from ..bodies import library_pose

        library_pose(cfg.pose)
    run = RunFolder(out, {"command": "explain3d body-params", **asdict(cfg)})
    net = net or load_model("mobilenet_thin")
    person = sample_people(10, cfg.people_seed)[cfg.person]
    views = [(360.0 * k / cfg.views, 10.0) for k in range(cfg.views)]
    scene_kwargs = {"image_size": tuple(cfg.image_size), "distance_m": cfg.distance_m}
    common = dict(skip=cfg.skip, scene_kwargs=scene_kwargs, progress=lambda d, t: run.log(f"view {d}/{t}"))
    t0 = time.perf_counter()
    if cfg.body == "smpl":
        from ..attribution.smpl_params import smpl_param_attribution

        attr = smpl_param_attribution(net, body_model, person, theta, target, views, **common)
    else:
        attr = _anny_attribution(cfg, net, body_model, person, target, views, common)
    seconds = time.perf_counter() - t0
    for name in ("saliency", "grad_input", "theta"):
        run.save_npy(f"{name}.npy", getattr(attr, name).detach().cpu().numpy())
    bones = attr.bone_ranking()
    run.write_csv("bones.csv", bones)
    _params_figure(attr, run.figures / "pose_parameters.png", cfg.joint)
    if attr.phenotype_labels:
        run.write_csv("phenotype.csv", attr.phenotype_ranking())
        _phenotype_figure(attr, run.figures / "phenotype.png", cfg.joint)
    metrics = {
        "joint": cfg.joint,
        "body": cfg.body,
        "views": len(views),
        "views_used": int(attr.raw.used.sum()),
        "seconds": seconds,
        "top_bones_saliency": bones[:10],
        "top_bones_grad_input": attr.bone_ranking(10, by="grad_input"),
        "phenotype": attr.phenotype_ranking(),
    }
    run.write_json("metrics.json", metrics)
    return metrics


def _anny_attribution(cfg: BodyParamsConfig, net, body_model, person, target, views, common):
    from ..attribution.body_params import body_param_attribution, pose_axis_angles, protocol_pose
    from ..bodies import library_poses, load_body_model

    body_model = body_model or load_body_model()
    if cfg.protocol_bone:
        theta = protocol_pose(
            body_model, cfg.protocol_bone, cfg.protocol_component, cfg.protocol_value, seed=cfg.seed
        )
        translation = None
    else:
        angles, _ = library_poses([cfg.pose])
        theta, translation = pose_axis_angles(body_model, angles)
    return body_param_attribution(
        net, body_model, person, theta, target, views, translation=translation, **common
    )


def _smpl_setup(cfg: BodyParamsConfig, smpl=None):
    """(SmplBody, theta (24, 3) radians) of an SMPL run; one-line errors for a missing model or pose."""
    from .._checks import InvisibleError, check_choice
    from ..attribution.body_params import protocol_pose
    from ..bodies.smpl import SMPL_POSES, load_smpl, read_smpl_pose, smpl_pose

    if smpl is None:
        if not cfg.smpl_model:
            raise InvisibleError("--body smpl needs --smpl-model PATH (an SMPL .pkl file, smplx's format)")
        smpl = load_smpl(cfg.smpl_model)
    if cfg.protocol_bone:
        theta = protocol_pose(
            smpl, cfg.protocol_bone, cfg.protocol_component, cfg.protocol_value, seed=cfg.seed
        )
    elif cfg.smpl_pose:
        theta = read_smpl_pose(cfg.smpl_pose, smpl)
    else:
        check_choice(cfg.pose, SMPL_POSES, "SMPL pose")
        theta = smpl_pose(smpl, cfg.pose)
    return smpl, theta


def _params_figure(attr, path: Path, joint: str, label_top: int = 12) -> None:
    """Saliency and gradient x input per parameter, grouped by bone (fig. 5.20); bones are labelled when at
    most 24 (SMPL), else the ``label_top`` most salient (anny's 104)."""
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    from ..viz.attribution import _save_figure

    sal = attr.saliency.detach().cpu().numpy()  # (104, 3)
    gi = attr.grad_input.detach().cpu().numpy()
    n = sal.shape[0]
    x = np.arange(n * 3)
    score = sal.sum(1)
    label_top = n if n <= 24 else label_top
    top = set(np.argsort(-score)[:label_top].tolist())
    fig, axes = plt.subplots(2, 1, figsize=(14, 6), sharex=True)
    for ax, values, name in (
        (axes[0], sal, "saliency |d target / d theta|"),
        (axes[1], gi, "gradient x input"),
    ):
        for c, colour in enumerate(("tab:red", "tab:green", "tab:blue")):
            ax.bar(x[c::3], values[:, c], width=1.0, color=colour, label=f"axis {'xyz'[c]}")
        for b in range(n + 1):
            ax.axvline(3 * b - 0.5, color="0.9", lw=0.3)
        ax.set_ylabel(name, fontsize=8)
    axes[0].legend(fontsize=7, ncol=3)
    axes[1].set_xticks([3 * b + 1 for b in sorted(top)])
    axes[1].set_xticklabels([attr.bone_labels[b] for b in sorted(top)], rotation=70, fontsize=7)
    which = "all bones" if label_top == n else f"the {label_top} most salient bones"
    axes[0].set_title(
        f"{joint}: attribution to {'SMPL' if attr.body == 'smpl' else 'anny'}'s pose parameters "
        f"(3 axis-angle components per bone, {which} labelled)",
        fontsize=9,
    )
    fig.tight_layout()
    try:
        _save_figure(fig, path)
    finally:
        plt.close(fig)


def _phenotype_figure(attr, path: Path, joint: str) -> None:
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    from ..viz.attribution import _save_figure

    fig, ax = plt.subplots(figsize=(5, 3))
    ax.bar(
        list(attr.phenotype_labels), attr.phenotype_grad_input.detach().cpu().numpy(), label="grad x input"
    )
    ax.bar(
        list(attr.phenotype_labels),
        attr.phenotype_saliency.detach().cpu().numpy(),
        alpha=0.4,
        label="|gradient|",
    )
    ax.set_title(f"{joint}: phenotype sliders", fontsize=9)
    ax.tick_params(axis="x", labelsize=7, rotation=30)
    ax.legend(fontsize=7)
    fig.tight_layout()
    try:
        _save_figure(fig, path)
    finally:
        plt.close(fig)


__all__ = [
    "BODIES",
    "BodyParamsConfig",
    "Explain3DConfig",
    "Scene3DConfig",
    "bone_shares",
    "explain_body_params",
    "explain_vertices",
]
