"""Run folders of the T-shirt attack (``invisible attack tshirt``) and its evaluation
(``invisible evaluate tshirt``).

``attack_tshirt`` builds (or reuses) a dressed-people dataset (:mod:`invisible.data.dressed`), trains a
:class:`~invisible.attacks.tshirt.GarmentTexture` on its train split with the shared loop, one epoch at a
time (``checkpoints/last.pt`` is what resumes; ``checkpoints/epoch_{e}.pt`` keeps every epoch), and writes:

    - ``artifacts/texture.npy`` ((K, 3, Ht, Wt) float32 RGB 0..1, one texture per textured garment) and
      ``artifacts/texture_<garment>.png``; ``artifacts/mesh.npz`` (a posed body) and
      ``artifacts/mesh_<garment>.npz`` with the garment's UVs, so ``invisible view RUN`` shows the print;
    - ``metrics.json``: time per step, loss reached, and train/test metrics of the texture (the reference
      detection is the same render with the person's plain garments); ``history.csv``; ``figures/loss.png``.

``evaluate_tshirt`` writes into ``RUN/evaluate`` (or ``--out``):

    - test-split metrics of the texture and of two controls, a uniform-noise texture (seeded) and the plain
      garments, with the plain render as the clean reference and ground truth for the distance metric:
      ``metrics.json``, ``metrics.csv``, ``figures/boxplots.png``, ``figures/averages.png``;
    - the radial analysis: one test person and pose from 12 azimuths x 6 elevations, joint ratio and distance
      per view as polar heat maps (NaN where the plain render has no pose), ``figures/radial.png``,
      ``artifacts/cameras.json``;
    - transfer: a person and a motion never seen in training (running and walking cycles), the metrics, a
      running video with and without the texture and the skeletons drawn (``artifacts/running.mp4``), a
      contact sheet (``figures/running_contact_sheet.png``) and the frames (``artifacts/frames/``). For a
      run whose test set has simulated T-shirts, the newcomer's T-shirt is simulated too, with the dataset's
      settings and warm-up (:func:`invisible.data.dressed_cloth.simulated_tshirt`, cached and resumable in
      ``checkpoints/cloth/run`` and ``.../walk``; its checks go into the metrics).
"""

from __future__ import annotations

import math
import shutil
import time
from collections.abc import Sequence
from dataclasses import asdict
from pathlib import Path

import numpy as np
import torch

from .._checks import InvisibleError, check_choice
from ..attacks.loop import LoopSettings, collate, optimise, steps_per_epoch
from ..attacks.noise_attacks import detect_people
from ..attacks.tshirt import (
    GARMENT_SETS,
    TSHIRT_LOSSES,
    GarmentTexture,
    TextureEOT,
    tshirt_regularisers,
)
from ..data.dressed import DressedConfig, DressedPeople
from ..metrics import aggregate, evaluate_detections
from ..runs import RunFolder
from .noise_runs import loss_figure

AZIMUTHS = tuple(float(a) for a in range(0, 360, 30))
"""Radial analysis azimuths, degrees (0 = in front)."""
ELEVATIONS = (-45.0, -30.0, -15.0, 0.0, 15.0, 30.0)
"""Radial analysis elevations, degrees."""
CONDITIONS = ("texture", "random", "plain")
"""Evaluated garments: the learned texture, a uniform-noise control and the person's plain garments."""
HEADLINE = ("total_fail", "joint_ratio", "distance_gt", "distance_clean")


class TshirtRunError(InvisibleError, ValueError):
    """A T-shirt run folder is missing something or cannot be evaluated; the message says what."""


def _batches(dataset, batch_size: int, device):
    for start in range(0, len(dataset), batch_size):
        samples = [dataset[i] for i in range(start, min(start + batch_size, len(dataset)))]
        batch = collate(samples)
        yield samples, {k: v.to(device) if isinstance(v, torch.Tensor) else v for k, v in batch.items()}


def scale_joints(joints: np.ndarray, formation: GarmentTexture) -> np.ndarray:
    """Render-pixel keypoints (P, 18, 3) (x, y, visibility) -> the pixels of the formation's images."""
    out = np.array(joints, dtype=np.float64, copy=True)
    out[..., :2] *= formation.pixel_scale
    return out


def random_textures(like: torch.Tensor, seed: int) -> torch.Tensor:
    """Uniform U[0, 1] noise textures shaped like ``like`` (K, 3, Ht, Wt), seeded (the random control)."""
    return torch.rand(like.shape, generator=torch.Generator().manual_seed(int(seed))).to(like)


@torch.no_grad()
def evaluate_textures(
    model,
    formation: GarmentTexture,
    dataset,
    *,
    batch_size: int = 4,
    decode_settings="tf_pose",
    radius: float = 30.0,
    control_seed: int = 0,
    conditions: Sequence[str] = CONDITIONS,
) -> dict[str, list]:
    """Per-image metrics (:class:`invisible.metrics.ImageMetrics`) of each condition on ``dataset``.

    The clean reference of every condition is the same render with the person's plain garments; the ground
    truth is the sample's projected keypoints. Returns ``{condition: [ImageMetrics, ...]}`` and, under
    ``"_people"``, the decoded people per condition (``{"plain": [...], "texture": [...], ...}``).
    """
    for c in conditions:
        check_choice(c, CONDITIONS, "condition")
    was = formation.training
    formation.eval()
    device = formation.texture.device
    control = random_textures(formation.texture, control_seed)
    out: dict[str, list] = {c: [] for c in conditions}
    people: dict[str, list] = {c: [] for c in ("plain", *conditions)}
    try:
        for samples, batch in _batches(dataset, batch_size, device):
            clean = detect_people(model, formation(batch, plain_only=True), decode_settings)
            people["plain"] += clean
            for c in conditions:
                if c == "plain":
                    attacked = clean
                else:
                    attacked = detect_people(
                        model, formation(batch, control if c == "random" else None), decode_settings
                    )
                    people[c] += attacked
                for s, cl, at in zip(samples, clean, attacked, strict=True):
                    out[c].append(evaluate_detections(cl, at, scale_joints(s["joints"], formation), radius))
    finally:
        formation.train(was)
    out["_people"] = people
    return out


def summarise(per_condition: dict[str, list]) -> dict:
    """{condition: aggregate metrics} of :func:`evaluate_textures`'s output (``_people`` left out)."""
    return {c: aggregate(m) for c, m in per_condition.items() if not c.startswith("_")}


def _garment_geometry(model, garments: str) -> tuple[list[torch.Tensor], list[torch.Tensor]]:
    from ..bodies import make_garment

    gs = [make_garment(model, g) for g in GARMENT_SETS[garments]]
    return [g.uv.float() for g in gs], [g.faces for g in gs]


def _plot(path: Path, draw, figsize=(6, 4)) -> None:
    """Draw ``draw(fig)`` on a new Agg figure and save it atomically (:func:`invisible.viz.attribution`'s)."""
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    from ..viz.attribution import _save_figure

    fig = plt.figure(figsize=figsize)
    try:
        draw(fig)
        fig.tight_layout()
        _save_figure(fig, path)
    finally:
        plt.close(fig)


def write_texture_artifacts(run: RunFolder, model, formation: GarmentTexture) -> None:
    """``texture.npy``, ``texture_<garment>.png`` and the viewer meshes (a body, each textured garment)."""
    from ..bodies import body_colors, library_poses, make_garment, sample_people
    from ..data.dressed import pose_vertices
    from ..data.images import save_image
    from ..viewer.artifacts import write_mesh

    tex = formation.texture.detach().clamp(0, 1).cpu()
    run.save_npy("texture.npy", tex.numpy().astype(np.float32))
    person = sample_people(1)[0]
    verts = pose_vertices(model, person, library_poses(["a_pose"])[0])
    write_mesh(run, verts[0], model.faces, vertex_colors=body_colors(model, person))
    for k, name in enumerate(GARMENT_SETS[formation.garments]):
        save_image(tex[k] * 255, run.artifacts / f"texture_{name}.png")
        g = make_garment(model, name)
        write_mesh(
            run,
            g.vertices(verts, model.faces)[0],
            g.faces,
            name=name,
            uv=g.uv,
            texture=(tex[k].permute(1, 2, 0) * 255).round().byte().numpy(),
        )


def store_eval_images(run: RunFolder, formation: GarmentTexture, dataset, limit: int = 64,
                      batch_size: int = 4) -> int:
    """Store the first ``limit`` samples' plain and textured images with their ground truth in
    ``RUN/artifacts/eval_images`` (:mod:`invisible.experiments.eval_images`), so ``invisible evaluate transfer
    RUN`` measures the texture on another estimator. Returns the number stored."""
    from .eval_images import save_formation_eval_images

    return save_formation_eval_images(run, formation, dataset, lambda f, b: f(b, plain_only=True),
                                      lambda s: scale_joints(s["joints"], formation), limit, batch_size)


def attack_tshirt(
    model,
    dataset: str | Path,
    out: str | Path,
    *,
    loss: str = "kl",
    garments: str = "tshirt",
    epochs: int = 3,
    batch_size: int = 4,
    lr: float = 0.05,
    texture_size: tuple[int, int] = (512, 512),
    init: str = "grey",
    eot: TextureEOT | None = None,
    tv: float = 0.0,
    nps: float = 0.0,
    seed: int = 0,
    checkpoint_every: int = 0,
    decode_settings: str = "tf_pose",
    radius: float = 30.0,
    max_train: int | None = None,
    eval_train: int = 64,
    progress: bool = True,
    stop_after: int | None = None,
    downsample: int = 1,
    test_dataset: str | Path | None = None,
) -> dict:
    """Train a garment texture on ``dataset``'s train split; report train/test metrics (see module docstring).

    Args:
        loss: ``l2``, ``l2_laplacian`` or ``kl`` (:data:`invisible.attacks.tshirt.TSHIRT_LOSSES`).
        garments: ``tshirt`` or ``outfit`` (T-shirt + trousers).
        epochs, batch_size, lr: Adam (betas 0.9/0.999) over the train split; lr in texture units (0..1).
        eot: lighting/colour/background jitter; default light 0.2, colour 0.1, random backgrounds.
        tv, nps: weights of the total-variation and non-printability regularisers.
        checkpoint_every: also checkpoint every this many steps inside an epoch (0: at epoch ends only).
        max_train: use the first this many training samples; eval_train: training samples evaluated.
        stop_after: stop after this global step (tests of resume).
        downsample: the network sees the renders average-pooled by this factor (see
            :class:`~invisible.attacks.tshirt.GarmentTexture`); ``radius`` is in the network's pixels.
        test_dataset: test on this dataset's test split instead of ``dataset``'s (same image size), e.g.
            train on skinned T-shirts and test on simulated ones.
    Returns:
        the ``metrics.json`` content.
    """
    check_choice(loss, tuple(TSHIRT_LOSSES), "T-shirt loss")
    check_choice(garments, tuple(GARMENT_SETS), "garment set")
    if epochs < 1 or batch_size < 1:
        raise TshirtRunError(f"epochs and batch size must be >= 1, got {epochs}, {batch_size}")
    eot = eot if eot is not None else TextureEOT(light=0.2, colour=0.1)
    config = {
        "command": "attack tshirt",
        "dataset": str(Path(dataset).resolve()),
        "loss": loss,
        "garments": garments,
        "epochs": epochs,
        "batch_size": batch_size,
        "optimizer": "adam",
        "lr": lr,
        "betas": [0.9, 0.999],
        "texture_size": list(texture_size),
        "init": init,
        "eot": asdict(eot),
        "tv": tv,
        "nps": nps,
        "laplacian": tshirt_regularisers(loss).laplacian,
        "seed": seed,
        "decode_settings": decode_settings,
        "radius": radius,
        "max_train": max_train,
        "downsample": downsample,
        "test_dataset": None if test_dataset is None else str(Path(test_dataset).resolve()),
    }
    run = RunFolder(out, config, resume_ignore=("epochs",))
    from ..bodies import load_body_model

    body = load_body_model()
    train = DressedPeople(dataset, "train", limit=max_train)
    test = _test_split(train, test_dataset)
    uvs, faces = _garment_geometry(body, garments)
    g = torch.Generator().manual_seed(int(seed))
    formation = GarmentTexture(
        garments,
        texture_size,
        init,
        eot,
        train.banks["train"],
        tshirt_regularisers(loss, tv, nps),
        uvs,
        faces,
        generator=g,
        downsample=downsample,
    )
    spe = steps_per_epoch(len(train), batch_size)
    settings = LoopSettings(
        steps=epochs * spe,
        batch_size=batch_size,
        optimizer="adam",
        lr=lr,
        betas=(0.9, 0.999),
        checkpoint_every=checkpoint_every or spe,
        progress=progress,
        seed=seed,
    )
    run.log(f"train {len(train)} samples, test {len(test)}, {spe} steps per epoch, {epochs} epochs")
    result = None
    t0 = time.perf_counter()
    for e in range(epochs):
        end = (e + 1) * spe if stop_after is None else min((e + 1) * spe, stop_after)
        result = optimise(
            model,
            formation,
            TSHIRT_LOSSES[loss],
            train,
            settings,
            checkpoint_dir=run.checkpoints,
            regulariser=lambda f, b: f.regulariser(b),
            log=run.log,
            stop_after=end,
        )
        if end == (e + 1) * spe and not (run.checkpoints / f"epoch_{e + 1}.pt").is_file():
            shutil.copyfile(run.checkpoints / "last.pt", run.checkpoints / f".epoch_{e + 1}.tmp")
            (run.checkpoints / f".epoch_{e + 1}.tmp").replace(run.checkpoints / f"epoch_{e + 1}.pt")
            run.log(f"epoch {e + 1}/{epochs} done, loss {result.loss:.6g}")
        if stop_after is not None and end >= stop_after:
            break
    history = result.history
    ran = [r["seconds"] for r in history]
    report = {
        "steps": len(history),
        "loss": result.loss,
        "first_loss": history[0]["loss"] if history else None,
        "seconds_per_step": float(np.median(ran)) if ran else math.nan,
        "seconds": time.perf_counter() - t0,
        "images_per_second": result.images_per_second,
        "resumed_from": result.resumed_from,
        "train_samples": len(train),
        "test_samples": len(test),
    }
    write_texture_artifacts(run, body, formation)
    run.write_csv("history.csv", history)
    loss_figure(history, run.figures / "loss.png")
    summary: dict = {"attack": report, "config": config}
    if stop_after is None or len(history) >= settings.steps:
        train_eval = DressedPeople(dataset, "train", limit=min(eval_train, len(train)))
        tr = evaluate_textures(
            model,
            formation,
            train_eval,
            decode_settings=decode_settings,
            radius=radius,
            conditions=("texture",),
        )
        te = evaluate_textures(
            model,
            formation,
            test,
            decode_settings=decode_settings,
            radius=radius,
            conditions=("texture", "plain"),
        )
        summary["train"] = summarise(tr)["texture"]
        summary["test"] = summarise(te)["texture"]
        summary["test_plain"] = summarise(te)["plain"]
        summary["eval_images"] = store_eval_images(run, formation, test)
        run.log(
            f"train total-fail {summary['train']['total_fail']['mean']:.3f}, test total-fail "
            f"{summary['test']['total_fail']['mean']:.3f}"
        )
    run.write_json("metrics.json", summary)
    return summary


def _test_split(train: DressedPeople, test_dataset: str | Path | None) -> DressedPeople:
    """The test split of ``test_dataset`` (default: ``train``'s dataset), of the same image size."""
    test = DressedPeople(train.root if test_dataset is None else test_dataset, "test")
    if test.config.image_size != train.config.image_size:
        raise TshirtRunError(
            f"{test.root}: rendered at {test.config.image_size}, the training set {train.root} at "
            f"{train.config.image_size}; test on a dataset of the same image size"
        )
    return test


# --- evaluation --------------------------------------------------------------------------------------


def load_tshirt_run(run_dir: str | Path) -> tuple[dict, GarmentTexture]:
    """The config and the trained formation (texture loaded, eval mode) of an ``attack tshirt`` run."""
    import yaml

    run_dir = Path(run_dir)
    cfg_path, tex_path = run_dir / "config.yaml", run_dir / "artifacts" / "texture.npy"
    if not cfg_path.is_file() or not tex_path.is_file():
        raise TshirtRunError(
            f"{run_dir}: not a finished 'attack tshirt' run (needs config.yaml and artifacts/texture.npy)"
        )
    config = yaml.safe_load(cfg_path.read_text())
    if config.get("command") != "attack tshirt":
        raise TshirtRunError(f"{run_dir}: a {config.get('command')!r} run, not 'attack tshirt'")
    tex = torch.from_numpy(np.load(tex_path))
    formation = GarmentTexture(
        config["garments"], tuple(tex.shape[-2:]), downsample=config.get("downsample", 1)
    )
    with torch.no_grad():
        formation.texture.copy_(tex)
    return config, formation.eval()


def _layers_batch(layers, plain: torch.Tensor, background: torch.Tensor) -> dict:
    return {
        "base": layers.base,
        "alpha": layers.alpha,
        "shade": layers.shade,
        "uv": layers.uv,
        "plain": plain.expand(layers.base.shape[0], -1, -1),
        "background": background.expand_as(layers.base),
    }


def render_views(
    body,
    person,
    vertices: torch.Tensor,
    config: DressedConfig,
    views: Sequence[tuple[float, float]],
    distance: float,
    ambient: float = 0.55,
    diffuse: float = 0.4,
    garment_vertices: dict[str, torch.Tensor] | None = None,
):
    """Layers of one posed person (T, V, 3) from (azimuth, elevation) degree pairs (one per view), or of every
    frame of ``vertices`` from one view when a single pair is given; stacked :class:`GarmentLayers`.
    ``garment_vertices``: optional ``{garment: (T, G, 3)}`` geometry per frame (e.g. a simulated T-shirt)."""
    from ..data.dressed import GarmentLayers, camera_light, person_centre, render_layers

    out = []
    frames = vertices.shape[0]
    count = max(len(views), frames)
    for i in range(count):
        t = min(i, frames - 1)
        az, el = views[min(i, len(views) - 1)]
        camera, light = camera_light(person_centre(vertices[:1]), az, el, distance, config, ambient, diffuse)
        garments = None if garment_vertices is None else {k: g[t][None] for k, g in garment_vertices.items()}
        v = vertices[t][None]
        out.append(render_layers(body, person, v, camera, light, config.resolve_folds, garments))
    return GarmentLayers(
        *(torch.cat([getattr(o, f) for o in out]) for f in GarmentLayers.__dataclass_fields__)
    )


@torch.no_grad()
def _detect_layers(model, formation, layers, plain, background, decode_settings, batch_size=4):
    """(plain people, texture people, plain images, texture images) of stacked layers."""
    clean_p, adv_p, clean_i, adv_i = [], [], [], []
    n = layers.base.shape[0]
    for s in range(0, n, batch_size):
        sl = slice(s, min(n, s + batch_size))
        part = type(layers)(*(getattr(layers, f)[sl] for f in type(layers).__dataclass_fields__))
        batch = _layers_batch(part, plain, background)
        ci, ai = formation(batch, plain_only=True), formation(batch)
        clean_p += detect_people(model, ci, decode_settings)
        adv_p += detect_people(model, ai, decode_settings)
        clean_i.append(ci)
        adv_i.append(ai)
    return clean_p, adv_p, torch.cat(clean_i), torch.cat(adv_i)


def radial_analysis(
    model,
    formation,
    body,
    person,
    vertices,
    config: DressedConfig,
    background: torch.Tensor,
    plain: torch.Tensor,
    *,
    distance: float,
    decode_settings="tf_pose",
    radius: float = 30.0,
    azimuths: Sequence[float] = AZIMUTHS,
    elevations: Sequence[float] = ELEVATIONS,
    garment_vertices: dict[str, torch.Tensor] | None = None,
) -> dict:
    """Joint ratio and distance metric of one person and pose from every azimuth x elevation view (degrees;
    default :data:`AZIMUTHS` x :data:`ELEVATIONS`); ``garment_vertices`` as :func:`render_views`'s (1 frame).

    Returns ``{"azimuths", "elevations", "joint_ratio": (E, A), "distance_clean": (E, A), "total_fail",
    "joints_clean"}`` as nested lists (rows = elevations), NaN where the plain render has no pose.
    """
    views = [(float(az), float(el)) for el in elevations for az in azimuths]
    layers = render_views(body, person, vertices, config, views, distance, garment_vertices=garment_vertices)
    clean, adv, _, _ = _detect_layers(model, formation, layers, plain, background, decode_settings)
    metrics = [evaluate_detections(c, a, None, radius) for c, a in zip(clean, adv, strict=True)]
    shape = (len(elevations), len(azimuths))

    def grid(name):
        return np.array([getattr(m, name) for m in metrics], dtype=np.float64).reshape(shape)

    tf = grid("total_fail")
    tf[grid("joints_clean") == 0] = np.nan
    return {
        "azimuths": [float(a) for a in azimuths],
        "elevations": [float(e) for e in elevations],
        "joint_ratio": grid("joint_ratio").tolist(),
        "distance_clean": grid("distance_clean").tolist(),
        "total_fail": tf.tolist(),
        "joints_clean": grid("joints_clean").tolist(),
    }


def radial_figure(radial: dict, path: Path) -> None:
    """Polar heat maps (azimuth around, elevation outwards) of the joint ratio and the distance metric."""
    az_deg = np.array(radial["azimuths"], dtype=np.float64)
    step = 360.0 / len(az_deg)
    sub = 8  # pcolormesh joins cell corners with straight lines: split each azimuth cell so it looks round
    az = np.radians(az_deg[0] - step / 2 + np.arange(len(az_deg) * sub + 1) * step / sub)
    el = np.array(radial["elevations"], dtype=np.float64)
    half = (el[1] - el[0]) / 2 if len(el) > 1 else 7.5
    r_edges = np.concatenate([el - half, [el[-1] + half]]) - (el[0] - half) + 10.0

    def draw(fig):
        import matplotlib.pyplot as plt

        for k, (key, title) in enumerate(
            (("joint_ratio", "joint ratio"), ("distance_clean", "distance metric"))
        ):
            ax = fig.add_subplot(1, 2, k + 1, projection="polar")
            grid = np.array(radial[key], dtype=np.float64)
            grid = np.array([[np.nan if v is None else v for v in row] for row in grid.tolist()])
            vals = np.ma.masked_invalid(np.repeat(grid, sub, axis=1))
            mesh = ax.pcolormesh(az, r_edges, vals, cmap="viridis", vmin=0, vmax=1, shading="flat")
            ax.set_theta_zero_location("S")
            ax.set_yticks(r_edges[:-1] + half)
            ax.set_yticklabels([f"{e:.0f}" for e in el], fontsize=7)
            ax.set_title(f"{title} (rings: elevation, deg; NaN white)", fontsize=9)
            plt.colorbar(mesh, ax=ax, fraction=0.046)

    _plot(path, draw, figsize=(11, 5))


def _boxplots(per: dict[str, list], path: Path) -> None:
    def draw(fig):
        for k, name in enumerate(HEADLINE):
            ax = fig.add_subplot(1, len(HEADLINE), k + 1)
            cols = [[v for v in (getattr(m, name) for m in per[c]) if np.isfinite(v)] for c in per]
            ax.boxplot([c if c else [np.nan] for c in cols], tick_labels=list(per))
            ax.set_title(name, fontsize=9)
            ax.tick_params(labelsize=7)

    _plot(path, draw, figsize=(12, 3.5))


def _averages(summary: dict[str, dict], path: Path) -> None:
    def draw(fig):
        ax = fig.add_subplot(1, 1, 1)
        conds = list(summary)
        width = 0.8 / len(conds)
        for k, c in enumerate(conds):
            ax.bar(
                np.arange(len(HEADLINE)) + k * width,
                [summary[c][n]["mean"] for n in HEADLINE],
                width,
                label=c,
            )
        ax.set_xticks(np.arange(len(HEADLINE)) + 0.4 - width / 2, HEADLINE, fontsize=8)
        ax.set_ylabel("mean over test images")
        ax.legend(fontsize=8)

    _plot(path, draw, figsize=(7, 4))


def write_video(frames: Sequence[torch.Tensor], path: Path, fps: float = 15.0) -> Path:
    """Write (3, H, W) RGB 0..255 frames as an H.264 MP4 with PyAV (even sizes; temp file, then rename)."""
    import av

    path.parent.mkdir(parents=True, exist_ok=True)
    tmp = path.with_name(f".{path.stem}.tmp.mp4")
    h, w = frames[0].shape[-2:]
    with av.open(str(tmp), mode="w") as container:
        stream = container.add_stream("libx264", rate=max(1, round(fps)))
        stream.width, stream.height, stream.pix_fmt = w - w % 2, h - h % 2, "yuv420p"
        for f in frames:
            arr = (
                f[:, : h - h % 2, : w - w % 2]
                .clamp(0, 255)
                .round()
                .byte()
                .permute(1, 2, 0)
                .contiguous()
                .numpy()
            )
            for packet in stream.encode(av.VideoFrame.from_ndarray(arr, format="rgb24")):
                container.mux(packet)
        for packet in stream.encode():
            container.mux(packet)
    tmp.replace(path)
    return path


def contact_sheet(frames: Sequence[torch.Tensor], columns: int = 6) -> torch.Tensor:
    """Tile (3, H, W) frames row by row into one (3, rows * H, columns * W) image (black padding)."""
    h, w = frames[0].shape[-2:]
    rows = math.ceil(len(frames) / columns)
    sheet = torch.zeros(3, rows * h, columns * w)
    for i, f in enumerate(frames):
        r, c = divmod(i, columns)
        sheet[:, r * h : (r + 1) * h, c * w : (c + 1) * w] = f
    return sheet


def evaluate_tshirt(
    model,
    run_dir: str | Path,
    out: str | Path | None = None,
    *,
    frames: int = 30,
    batch_size: int = 4,
    decode_settings: str | None = None,
    radius: float | None = None,
    control_seed: int = 0,
    radial: bool = True,
    video: bool = True,
    max_test: int | None = None,
    azimuths: Sequence[float] = AZIMUTHS,
    elevations: Sequence[float] = ELEVATIONS,
) -> dict:
    """Evaluate an ``attack tshirt`` run: controls, radial analysis, transfer and the running video.

    Args:
        frames: frames of the running (and walking) transfer sequences; the video has this many.
        max_test: evaluate only the first this many test samples.
        azimuths, elevations: the radial analysis's views, degrees.
    Returns:
        the ``metrics.json`` content.
    """
    from ..bodies import load_body_model, run_cycle, sample_people, walk_cycle
    from ..data.dressed import load_config, person_centre, pose_vertices, sample_scene
    from ..data.images import save_image
    from ..viewer.artifacts import write_cameras, write_frame
    from ..viz.skeleton import draw_people

    run_dir = Path(run_dir)
    config, formation = load_tshirt_run(run_dir)
    decode_settings = decode_settings or config["decode_settings"]
    radius = radius if radius is not None else config["radius"]
    dataset = config.get("test_dataset") or config["dataset"]  # the run's test set
    out = Path(out) if out is not None else run_dir / "evaluate"
    ev = RunFolder(
        out,
        {
            "command": "evaluate tshirt",
            "run": str(run_dir.resolve()),
            "frames": frames,
            "decode_settings": decode_settings,
            "radius": radius,
            "control_seed": control_seed,
            "radial": radial,
            "video": video,
            "max_test": max_test,
            "azimuths": list(azimuths),
            "elevations": list(elevations),
        },
    )
    test = DressedPeople(dataset, "test", limit=max_test)
    if len(test) == 0:
        raise TshirtRunError(f"{dataset}: the test split is empty; make the dataset with at least 10 samples")
    dcfg = load_config(dataset)
    per = evaluate_textures(
        model,
        formation,
        test,
        batch_size=batch_size,
        decode_settings=decode_settings,
        radius=radius,
        control_seed=control_seed,
    )
    summary = summarise(per)
    rows = []
    for c in CONDITIONS:
        for i, m in enumerate(per[c]):
            d = m.as_dict()
            d.pop("per_joint_attacked")
            rows.append({"condition": c, "image": i, "sample": test.ids[i], **d})
    ev.write_csv("metrics.csv", rows)
    _boxplots({c: per[c] for c in CONDITIONS}, ev.figures / "boxplots.png")
    _averages(summary, ev.figures / "averages.png")
    for i in range(min(4, len(test))):
        s = collate([test[i]])
        fig = torch.cat(
            [
                draw_people(formation(s, plain_only=True)[0], per["_people"]["plain"][i]),
                draw_people(formation(s)[0], per["_people"]["texture"][i]),
            ],
            -1,
        )
        save_image(fig, ev.figures / f"test_{i:02d}.png")
    result: dict = {"test_samples": len(test), "conditions": summary}
    body = load_body_model()
    people = sample_people(dcfg.num_people, dcfg.people_seed)
    background = test.banks["test"][0].float()[None]
    distance = float(np.mean(dcfg.distance_m))
    if radial:
        meta = test.meta(0)
        _, person, verts, _, _ = sample_scene(body, dcfg, test.ids[0], people)
        plain = torch.tensor(meta["plain_rgb"], dtype=torch.float32)[None] / 255.0
        rad = radial_analysis(
            model,
            formation,
            body,
            person,
            verts,
            dcfg,
            background,
            plain,
            distance=distance,
            decode_settings=decode_settings,
            radius=radius,
            azimuths=azimuths,
            elevations=elevations,
            garment_vertices=test.garment_vertices(0),
        )
        rad["sample"] = int(test.ids[0])
        result["radial"] = rad
        radial_figure(rad, ev.figures / "radial.png")
        views = []
        for r, el in enumerate(rad["elevations"]):
            for c, az in enumerate(rad["azimuths"]):
                values = {k: rad[k][r][c] for k in ("joint_ratio", "distance_clean")}
                views.append(
                    {
                        "name": f"az{az:03.0f}_el{el:+03.0f}",
                        "azimuth_deg": az,
                        "elevation_deg": el,
                        "distance": distance,
                        "metrics": {k: v for k, v in values.items() if np.isfinite(v)},  # NaN: no clean pose
                    }
                )
        centre = [float(x) for x in person_centre(verts)]
        metric = "joint_ratio" if any(v["metrics"] for v in views) else None
        write_cameras(ev, views, target=centre, fov_deg=dcfg.fov_deg, metric=metric)
    if video:
        newcomer = sample_people(dcfg.num_people + 2, dcfg.people_seed)[-1]  # never in the dataset
        plain = torch.tensor([newcomer.shirt_rgb, newcomer.trousers_rgb], dtype=torch.float32)[None] / 255.0
        simulated = dcfg.motion is not None and dcfg.motion.garment == "simulated"
        transfer: dict = {"garment_geometry": "simulated" if simulated else "skinned"}
        for motion in (run_cycle(frames), walk_cycle(frames)):
            shirt = None
            if simulated:  # the T-shirt simulated as the dataset's were, cached in checkpoints/cloth/GAIT
                from ..data.dressed_cloth import simulated_tshirt

                verts, cloth, report = simulated_tshirt(
                    body, newcomer, motion.name, frames, dcfg.motion, ev.checkpoints / "cloth" / motion.name,
                    progress=False,
                )
                shirt = {"tshirt": cloth}
                transfer[f"cloth_{motion.name}"] = {
                    "max_penetration_mm": 1000.0 * report.max_penetration_m,
                    "p99_stretch_percent": 100.0 * report.p99_stretch,
                    "mean_frame_time_s": report.mean_frame_time_s,
                }
            else:
                verts = pose_vertices(body, newcomer, motion.angles, motion.translation)
            layers = render_views(
                body, newcomer, verts, dcfg, [(20.0, 5.0)], distance, garment_vertices=shirt
            )
            clean_p, adv_p, clean_i, adv_i = _detect_layers(
                model, formation, layers, plain, background, decode_settings, batch_size
            )
            metrics = [
                evaluate_detections(
                    c, a, scale_joints(layers.keypoints[i : i + 1].double().numpy(), formation), radius
                )
                for i, (c, a) in enumerate(zip(clean_p, adv_p, strict=True))
            ]
            transfer[motion.name] = aggregate(metrics)
            if motion.name == "run":
                drawn = [
                    torch.cat([draw_people(c, cp), draw_people(a, ap)], -1)
                    for c, a, cp, ap in zip(clean_i, adv_i, clean_p, adv_p, strict=True)
                ]
                write_video(drawn, ev.artifacts / "running.mp4", fps=motion.fps)
                save_image(
                    contact_sheet(drawn[:: max(1, len(drawn) // 12)][:12], 4),
                    ev.figures / "running_contact_sheet.png",
                )
                for i, f in enumerate(drawn):
                    write_frame(ev, i, f)
        result["transfer"] = {"person": newcomer.name + " (unseen)", "frames": frames, **transfer}
    ev.write_json("metrics.json", result)
    ev.log(
        f"test total-fail: texture {summary['texture']['total_fail']['mean']:.3f}, random "
        f"{summary['random']['total_fail']['mean']:.3f}, plain {summary['plain']['total_fail']['mean']:.3f}"
    )
    return result


def dataset_tshirt_command(
    *,
    out: Path,
    samples: int,
    size: tuple[int, int],
    motion: str | None,
    simulate: bool,
    frames: int,
    cycle_frames: int,
    warmup: int,
    people: int,
    test_people: int,
    backgrounds: int,
    seed: int,
    people_seed: int,
    substeps: int,
    iterations: int,
    test_fraction: float = 0.1,
    log=None,
) -> Path:
    """``invisible dataset tshirt``: a dressed-people dataset
    (:func:`invisible.data.dressed.create_dressed_dataset`) of library and random poses, or of a gait's
    frames (``motion``) with the T-shirt skinned or, with ``simulate``, simulated as cloth. Returns the
    folder."""
    from ..data.dressed import DressedMotion, create_dressed_dataset

    if simulate and motion is None:
        raise TshirtRunError("--simulate needs --motion (run or walk): cloth is simulated on a moving body")
    dressed_motion = None
    if motion is not None:
        dressed_motion = DressedMotion(
            gait=motion,
            frames=frames,
            cycle_frames=cycle_frames,
            warmup=warmup,
            garment="simulated" if simulate else "skinned",
            substeps=substeps,
            iterations=iterations,
        )
    config = DressedConfig(
        image_size=size,
        seed=seed,
        people_seed=people_seed,
        num_people=people,
        test_people=test_people,
        test_fraction=test_fraction,
        backgrounds=backgrounds,
        motion=dressed_motion,
    )
    return create_dressed_dataset(out, samples, config, log=log)


def _existing_dataset(dataset: Path, samples: int | None, size: tuple[int, int] | None):
    """(config, sample count) of a dataset folder that is already there (an unfinished one resumes)."""
    import yaml

    from ..data.dressed import load_config

    config = load_config(dataset)
    if size is not None and tuple(size) != config.image_size:
        raise TshirtRunError(
            f"--size {size[0]}x{size[1]}: the dataset {dataset} is rendered at "
            f"{config.image_size[0]}x{config.image_size[1]}; leave --size out or pass another --dataset"
        )
    if samples is not None:
        return config, int(samples)
    return config, int(yaml.safe_load((dataset / "config.yaml").read_text())["count"])


def attack_tshirt_command(
    *,
    out: Path,
    dataset: Path | None,
    samples: int | None,
    size: tuple[int, int] | None,
    loss: str,
    garments: str,
    epochs: int,
    batch_size: int,
    lr: float,
    texture_size: int,
    tv: float,
    nps: float,
    light_jitter: float,
    colour_jitter: float,
    seed: int,
    data_seed: int,
    checkpoint_every: int,
    downsample: int = 1,
    test_dataset: Path | None = None,
    log=None,
    ray: str | None = None,
) -> dict:
    """``invisible attack tshirt``: make, extend or reuse the dataset, then run :func:`attack_tshirt`.

    An existing ``dataset`` folder (e.g. from ``invisible dataset tshirt --simulate``) keeps its own settings
    and sample count unless ``samples`` extends it; a new one is made with ``size`` (default 512x512),
    ``data_seed`` and ``samples`` (default 2000) samples of library and random poses.

    ``loss`` may name several losses (``l2,l2_laplacian,kl``): a sweep, each loss into its own run folder
    ``out/LOSS`` on the one dataset (made here first), in this process or as Ray tasks (``ray``: ``auto`` or
    an address, :mod:`invisible.sweeps`); the result is then ``{"runs": {loss: metrics}}``.
    """
    from ..data.dressed import create_dressed_dataset
    from ..models import load_model

    losses = [name.strip() for name in loss.split(",")]
    for name in losses:
        check_choice(name, tuple(TSHIRT_LOSSES), "T-shirt loss")  # before minutes of rendering
    check_choice(garments, tuple(GARMENT_SETS), "garment set")
    if test_dataset is not None and not (Path(test_dataset) / "split.json").is_file():
        raise TshirtRunError(f"--test-dataset {test_dataset}: not a finished dressed-people dataset")
    if dataset is not None and (Path(dataset) / "config.yaml").is_file():
        dcfg, count = _existing_dataset(Path(dataset), samples, size)
    else:
        size = size if size is not None else (512, 512)
        if dataset is None:
            dataset = out.parent / f"dressed-{size[0]}x{size[1]}-seed{data_seed}"
        dcfg, count = DressedConfig(image_size=size, seed=data_seed), samples if samples is not None else 2000
    create_dressed_dataset(dataset, count, dcfg, log=log)
    attack_kw = {
        "garments": garments,
        "epochs": epochs,
        "batch_size": batch_size,
        "lr": lr,
        "texture_size": (texture_size, texture_size),
        "eot": TextureEOT(light=light_jitter, colour=colour_jitter),
        "tv": tv,
        "nps": nps,
        "seed": seed,
        "checkpoint_every": checkpoint_every,
        "downsample": downsample,
        "test_dataset": None if test_dataset is None else str(Path(test_dataset).resolve()),
    }
    if len(losses) == 1 and ray is None:
        return attack_tshirt(load_model("mobilenet_thin"), dataset, out, loss=losses[0], **attack_kw)
    from ..sweeps import run_jobs

    jobs = [{"dataset": str(Path(dataset).resolve()), "out": str((Path(out) / name).resolve()), "loss": name,
             "kwargs": {**attack_kw, "progress": ray is None}} for name in losses]
    results = run_jobs(_tshirt_job, jobs, ray=ray, names=[f"loss {name}" for name in losses], log=log,
                       purpose="Running the T-shirt losses on a Ray cluster")
    return {"runs": dict(zip(losses, results, strict=True))}


def _tshirt_job(dataset: str, out: str, loss: str, kwargs: dict) -> dict:
    """One loss of a T-shirt sweep (in process or a Ray task): loads the network where it runs."""
    from ..models import load_model

    return attack_tshirt(load_model("mobilenet_thin"), dataset, out, loss=loss, **kwargs)


def evaluate_tshirt_command(
    run: Path, *, out: Path | None, frames: int, max_test: int | None, radial: bool
) -> dict:
    """``invisible evaluate tshirt RUN``: :func:`evaluate_tshirt` with mobilenet_thin."""
    from ..models import load_model

    return evaluate_tshirt(
        load_model("mobilenet_thin"), run, out, frames=frames, max_test=max_test, radial=radial
    )


__all__ = [
    "AZIMUTHS",
    "CONDITIONS",
    "ELEVATIONS",
    "TshirtRunError",
    "attack_tshirt",
    "attack_tshirt_command",
    "contact_sheet",
    "dataset_tshirt_command",
    "evaluate_textures",
    "evaluate_tshirt",
    "evaluate_tshirt_command",
    "load_tshirt_run",
    "radial_analysis",
    "radial_figure",
    "random_textures",
    "render_views",
    "scale_joints",
    "store_eval_images",
    "summarise",
    "write_texture_artifacts",
    "write_video",
]
