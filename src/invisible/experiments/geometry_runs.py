"""Run folders of the garment geometry attack (:mod:`invisible.attacks.geometry`): optimise, evaluate, draw.

``attack_geometry(out, GeometryRunConfig(...))`` writes::

    RUN/config.yaml, log.txt, checkpoints/last.pt (resume)
    RUN/metrics.json    {"metrics": aggregate of invisible.metrics over the scenes, "displacement": mm stats,
                         "loss": clean/attacked suppression L2, "steps", "seconds", ...}
    RUN/metrics.csv     one row per scene
    RUN/heldout.csv     one row per held-out view or scene: the training scene from other azimuths (relative
                        to its own camera) and test-split scenes (other people, poses and cameras)
    RUN/figures/detections.png  clean | attacked render per scene with the decoded skeletons
    RUN/figures/heldout_views.png  joint ratio and clean joints per held-out azimuth;
    RUN/figures/heldout_detections.png  clean | attacked on up to 4 held-out views
    RUN/figures/garment_views.png  the displaced T-shirt coloured by displacement (plasma, mm) from 4 views
    RUN/figures/loss.png
    RUN/artifacts/delta.npy (U, 3) metres; mesh.npz (posed body of scene 0), mesh_garment.npz (displaced
                  T-shirt with saliency_displacement_mm) for ``invisible view RUN``

``metrics.json`` holds ``metrics`` (the training scenes) and ``heldout`` = ``{"views": aggregate over the
held-out azimuths, "scenes": aggregate over the test-split scenes}``. The displacements are per body vertex
in world axes, so on another pose they do not turn with the limbs (on another camera they are exact). The
held-out settings may change when a run is resumed (rerunning a finished run re-evaluates it).
"""

from __future__ import annotations

import time
from dataclasses import asdict, dataclass
from pathlib import Path

import numpy as np
import torch

from ..attacks.geometry import MM, GarmentGeometry, GarmentScenes, GeometrySettings, displacement_stats
from ..attacks.loop import LoopSettings, collate, optimise
from ..attacks.losses import PoseLoss
from ..runs import RunFolder


@dataclass
class GeometryRunConfig:
    """Settings of one geometry attack run (all recorded in ``config.yaml``)."""

    scenes: int = 1
    """Training scenes: the first train samples of the dressed-people draws."""
    image_size: tuple[int, int] = (256, 256)
    """(H, W) of the renders in pixels."""
    steps: int = 40
    """Adam steps."""
    lr: float = 0.002
    """Adam step size in metres (0.002 = 2 mm)."""
    l1: float = 0.0
    """Weight of the L1 of the displacements in millimetres (thesis: 0, 1e-5, 1e-4)."""
    max_displacement_mm: float | None = None
    """Hard per-vertex bound in mm (projection after each step); None = unbounded."""
    seed: int = 0
    """Seed of the loop (data order)."""
    dataset_seed: int = 0
    """Seed of the dressed-people draws (person, pose, camera, light)."""
    backgrounds: int = 0
    """Procedural room backgrounds in the bank (0 = plain grey 128)."""
    figure_size: tuple[int, int] = (384, 256)
    """(H, W) pixels of each render of the displaced T-shirt in ``figures/garment_views.png``."""
    heldout_azimuths: int = 12
    """Held-out views: scene 0 from this many azimuths evenly spaced around it, the training camera's own
    (offset 0) left out (12: every 30 degrees, 11 views); 0 = none. Offsets are reported in [-180, 180)."""
    heldout_offsets: tuple[float, ...] = ()
    """Further held-out azimuth offsets in degrees from the training camera (e.g. -10, 10: near views)."""
    heldout_elevation: float | None = None
    """Elevation of the held-out views in degrees (None: the training camera's)."""
    heldout_scenes: int = 2
    """Held-out scenes: the first test-split samples of the same draws (other people, poses, cameras)."""


HELDOUT_KEYS = ("heldout_azimuths", "heldout_offsets", "heldout_elevation", "heldout_scenes")
"""Config keys that only change the evaluation, so a finished run may be re-evaluated with other values."""


def parse_offsets(text: str | None) -> tuple[float, ...]:
    """``"-10,10"`` -> (-10.0, 10.0) degrees (``--heldout-offsets``); empty or None -> ()."""
    from .._checks import InvisibleError

    if not text or not text.strip():
        return ()
    try:
        return tuple(float(t) for t in text.split(","))
    except ValueError:
        raise InvisibleError(
            f"--heldout-offsets: expected comma-separated degrees like -10,10, got {text!r}"
        ) from None


def _split_indices(config, count: int, split: str = "train") -> list[int]:
    """The first ``count`` sample indices of ``split`` (``train`` or ``test``) of the dressed draws."""
    from ..data.dressed import sample_split

    out, i = [], 0
    while len(out) < count:
        if sample_split(config, i) == split:
            out.append(i)
        i += 1
    return out


def scenes_for(
    body_model, cfg: GeometryRunConfig, split: str = "train", count: int | None = None
) -> GarmentScenes:
    """The first ``count`` (default ``cfg.scenes``) scenes of ``split`` of a run config (deterministic in its
    seeds); ``split="test"`` gives the held-out scenes."""
    from ..data.dressed import DressedConfig, render_backgrounds

    dcfg = DressedConfig(
        image_size=tuple(cfg.image_size), seed=cfg.dataset_seed, backgrounds=max(1, cfg.backgrounds)
    )
    bank = render_backgrounds(dcfg, cfg.backgrounds, dcfg.seed * 2) if cfg.backgrounds else None
    n = cfg.scenes if count is None else count
    return GarmentScenes(body_model, dcfg, _split_indices(dcfg, n, split), bank)


def attack_geometry(
    out: str | Path,
    cfg: GeometryRunConfig,
    net=None,
    body_model=None,
    progress: bool = True,
    stop_after: int | None = None,
) -> dict:
    """Run (or resume) a geometry attack into the run folder ``out``; returns the metrics dict."""
    from ..bodies import load_body_model
    from ..models import load_model

    config = {"command": "attack geometry", **asdict(cfg)}
    run = RunFolder(out, config, resume_ignore=("steps", *HELDOUT_KEYS))
    net = net or load_model("mobilenet_thin")
    body_model = body_model or load_body_model()
    scenes = scenes_for(body_model, cfg)
    formation = GarmentGeometry(
        body_model,
        tuple(cfg.image_size),
        GeometrySettings(l1=cfg.l1, max_displacement_mm=cfg.max_displacement_mm),
    )
    settings = LoopSettings(
        steps=cfg.steps,
        batch_size=1,
        optimizer="adam",
        lr=cfg.lr,
        seed=cfg.seed,
        checkpoint_every=10,
        progress=progress,
    )
    run.log(f"geometry attack: {len(scenes)} scene(s), {formation.num_vertices} displaced vertices")
    result = optimise(
        net,
        formation,
        PoseLoss("suppress"),
        scenes,
        settings,
        checkpoint_dir=run.checkpoints,
        regulariser=lambda f, b: f.regulariser(b),
        log=run.log,
        stop_after=stop_after,
    )
    metrics = evaluate_geometry(run, net, body_model, formation, scenes, tuple(cfg.figure_size))
    metrics["heldout"] = evaluate_heldout(run, net, body_model, formation, scenes, cfg)
    metrics.update(
        steps=result.steps,
        seconds_this_call=result.seconds,
        final_loss=result.loss,
        resumed_from=result.resumed_from,
        displaced_vertices=formation.num_vertices,
    )
    run.save_npy("delta.npy", formation.delta.detach().cpu().numpy())
    _loss_figure(result.history, run.figures / "loss.png")
    run.write_csv("history.csv", result.history)
    run.write_json("metrics.json", metrics)
    run.log(f"done: {metrics['displacement']} joint_ratio {metrics['metrics']['joint_ratio']['mean']:.3f}")
    return metrics


@torch.no_grad()
def evaluate_geometry(
    run: RunFolder, net, body_model, formation: GarmentGeometry, scenes, figure_size=(384, 256)
) -> dict:
    """Decode every scene clean (zero displacement) and attacked; metrics, figures and viewer meshes.

    ``figure_size``: (H, W) pixels of each view of the displaced T-shirt in ``figures/garment_views.png``."""
    from ..metrics import aggregate

    formation.eval()
    t0 = time.perf_counter()
    rows, results, panels = _evaluate_samples(net, formation, [scenes[i] for i in range(len(scenes))])
    run.write_csv("metrics.csv", rows)
    _detections_figure(panels, run.figures / "detections.png")
    _garment_artifacts(run, body_model, formation, scenes, figure_size)
    return {
        "metrics": aggregate(results),
        "displacement": displacement_stats(formation.delta),
        "loss": {
            "clean": float(np.mean([r["loss_clean"] for r in rows])),
            "attacked": float(np.mean([r["loss_attacked"] for r in rows])),
        },
        "per_scene": rows,
        "evaluation_seconds": time.perf_counter() - t0,
    }


@torch.no_grad()
def _evaluate_samples(net, formation: GarmentGeometry, samples: list[dict], panels_max: int = 4):
    """Per sample: render clean (zero displacement) and attacked, decode, score against its ground truth.

    Returns (csv rows, :class:`invisible.metrics.ImageMetrics` list, up to ``panels_max`` (clean, attacked)
    drawn image pairs)."""
    from ..attacks.losses import suppression_l2
    from ..attacks.noise_attacks import detect_people
    from ..metrics import evaluate_detections
    from ..metrics.joints import as_joints
    from ..viz.skeleton import draw_people

    rows, results, panels = [], [], []
    zero = torch.zeros_like(formation.delta)
    for sample in samples:
        batch = collate([sample])
        clean = formation(batch, zero)
        attacked = formation(batch)
        loss_c, loss_a = float(suppression_l2(net(clean))[0]), float(suppression_l2(net(attacked))[0])
        pc, pa = detect_people(net, clean)[0], detect_people(net, attacked)[0]
        m = evaluate_detections(as_joints(pc), as_joints(pa), sample["joints"])
        results.append(m)
        extra = {k: sample[k] for k in ("azimuth_offset_deg", "elevation_deg") if k in sample}
        rows.append(
            {
                "scene": sample["sample"],
                **extra,
                "loss_clean": loss_c,
                "loss_attacked": loss_a,
                **{k: v for k, v in m.as_dict().items() if k != "per_joint_attacked"},
            }
        )
        if len(panels) < panels_max:
            panels.append((draw_people(clean[0], pc), draw_people(attacked[0], pa)))
    return rows, results, panels


@torch.no_grad()
def evaluate_heldout(
    run: RunFolder, net, body_model, formation: GarmentGeometry, scenes: GarmentScenes, cfg: GeometryRunConfig
) -> dict:
    """The displacements on views and scenes the attack was not trained on (see the module docstring):
    ``{"views": aggregate, "scenes": aggregate, "view_rows": n, "scene_rows": n, "seconds"}``; writes
    ``heldout.csv`` and the held-out figures."""
    from ..metrics import aggregate

    t0 = time.perf_counter()
    formation.eval()
    n = int(cfg.heldout_azimuths)
    even = [360.0 * k / n for k in range(1, n)] if n > 1 else []
    # offsets in [-180, 180) degrees, sorted, the training camera's (0) left out
    offsets = sorted({(float(o) + 180.0) % 360.0 - 180.0 for o in (*even, *cfg.heldout_offsets)} - {0.0})
    views = scenes.orbit(body_model, 0, offsets, cfg.heldout_elevation) if offsets else []
    view_rows, view_results, view_panels = _evaluate_samples(net, formation, views, panels_max=len(views))
    tests = scenes_for(body_model, cfg, "test", cfg.heldout_scenes) if cfg.heldout_scenes > 0 else []
    scene_rows, scene_results, scene_panels = _evaluate_samples(
        net, formation, [tests[i] for i in range(len(tests))], panels_max=2
    )
    rows = [{"set": "view", **r} for r in view_rows] + [{"set": "scene", **r} for r in scene_rows]
    if rows:
        run.write_csv("heldout.csv", rows)
        step = max(1, -(-len(view_panels) // 4))  # at most 4 views, spread around
        labels = [f"{r['azimuth_offset_deg']:+.0f} deg" for r in view_rows[::step]]
        labels += [f"test scene {r['scene']}" for r in scene_rows]
        _detections_figure(view_panels[::step] + scene_panels, run.figures / "heldout_detections.png", labels)
    if view_rows:
        _heldout_figure(view_rows, run.figures / "heldout_views.png")
    return {
        "views": aggregate(view_results) if view_results else {},
        "scenes": aggregate(scene_results) if scene_results else {},
        "azimuth_offsets_deg": offsets,
        "test_scenes": [r["scene"] for r in scene_rows],
        "loss": {
            "views_clean": float(np.mean([r["loss_clean"] for r in view_rows])) if view_rows else None,
            "views_attacked": float(np.mean([r["loss_attacked"] for r in view_rows])) if view_rows else None,
        },
        "seconds": time.perf_counter() - t0,
    }


def _heldout_figure(rows: list[dict], path: Path) -> None:
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    from ..viz.attribution import _save_figure

    az = [r["azimuth_offset_deg"] for r in rows]
    fig, ax = plt.subplots(figsize=(6, 3.2))
    ax.plot(az, [r["joints_clean"] for r in rows], "o-", label="joints, clean")
    ax.plot(az, [r["joints_attacked"] for r in rows], "s-", label="joints, attacked")
    ax.set_xlabel("azimuth from the training camera (degrees)")
    ax.set_ylabel("detected joints")
    ax.set_xticks(az)
    ax.legend(fontsize=8)
    ax.set_title("held-out views of the training scene", fontsize=9)
    fig.tight_layout()
    try:
        _save_figure(fig, path)
    finally:
        plt.close(fig)


def _garment_artifacts(
    run: RunFolder, body_model, formation: GarmentGeometry, scenes, figure_size=(384, 256)
) -> None:
    from ..bodies import body_colors, tshirt
    from ..render import Mesh
    from ..viewer import write_mesh
    from ..viz.mesh_views import colormap_colors, render_mesh_views, views_figure

    sample = scenes[0]
    body = sample["body"][None].to(formation.delta.dtype)
    shirt = tshirt(body_model)
    verts = shirt.vertices(body, body_model.faces, formation.offsets()[None])[0]
    mm = formation.offsets().norm(dim=1) * MM  # (G,)
    colours = body_colors(body_model, sample["person"])
    write_mesh(run, body[0], body_model.faces, vertex_colors=colours)
    write_mesh(run, verts, shirt.faces, name="garment", saliency={"displacement_mm": mm})
    grey = Mesh(body[0], body_model.faces, vertex_colors=torch.full_like(body[0], 0.8))
    vmax = max(float(mm.max()), 1e-3)
    views = render_mesh_views(
        verts, shirt.faces, colormap_colors(mm, vmax=vmax), extra_meshes=[grey], image_size=tuple(figure_size)
    )
    views_figure(
        {"displacement": views},
        run.figures / "garment_views.png",
        titles=["front", "left", "back", "right"],
        suptitle=f"T-shirt displacement, plasma 0..{vmax:.1f} mm",
    )


def _detections_figure(panels, path: Path, labels: list[str] | None = None) -> None:
    from ..viz.mesh_views import views_figure

    labels = labels or [f"scene {k}" for k in range(len(panels))]
    rows = {name: list(p) for name, p in zip(labels, panels, strict=True)}
    views_figure(rows, path, titles=["clean", "attacked"])


def _loss_figure(history, path: Path) -> None:
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    from ..viz.attribution import _save_figure

    fig, ax = plt.subplots(figsize=(5, 3.2))
    ax.plot([r["step"] for r in history], [r["data_loss"] for r in history], label="suppression L2")
    ax.plot([r["step"] for r in history], [r["loss"] for r in history], label="total", lw=0.8)
    ax.set_xlabel("step")
    ax.set_ylabel("loss")
    ax.legend()
    fig.tight_layout()
    try:
        _save_figure(fig, path)
    finally:
        plt.close(fig)


__all__ = [
    "HELDOUT_KEYS",
    "GeometryRunConfig",
    "attack_geometry",
    "evaluate_geometry",
    "evaluate_heldout",
    "parse_offsets",
    "scenes_for",
]
