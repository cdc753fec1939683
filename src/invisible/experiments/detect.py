"""``invisible detect``: run a pose network on image files and write drawings, people and maps."""

from __future__ import annotations

from collections.abc import Sequence
from dataclasses import dataclass
from pathlib import Path

import numpy as np
import torch

from ..data.images import DEFAULT_MAX_PIXELS, fit_size, load_image, resize, save_image
from ..models import PoseNet
from ..pose.decode import decode
from ..pose.people import Person, coco_keypoint_results
from ..runs import RunFolder
from ..viz.skeleton import draw_people


@dataclass(frozen=True)
class Detection:
    """People found in one image file; joints in that file's own pixels."""

    path: Path
    people: list[Person]
    input_size: tuple[int, int]  # (H, W) the network saw


def scale_people(people: Sequence[Person], sx: float, sy: float) -> list[Person]:
    """People with joint x multiplied by ``sx`` and y by ``sy`` (e.g. network input -> original pixels)."""
    out = []
    for p in people:
        j = p.joints.clone()
        j[:, 0] *= sx
        j[:, 1] *= sy
        out.append(Person(j, p.score, p.part_count))
    return out


def detect_image(model: PoseNet, image: torch.Tensor, size: tuple[int, int] | None = (368, 432),
                 keep_aspect: bool = False, settings: str = "tf_pose"):
    """Detect people in one (3, H, W) float RGB 0..255 image.

    Args:
        size: (H, W) the image is resized to before the network (``None``: its own size);
            with ``keep_aspect`` the largest size inside it with the image's aspect ratio.
    Returns:
        (people in the image's own pixels, PoseMaps of the resized input, (H, W) of that input).
    """
    h0, w0 = image.shape[-2:]
    target = (h0, w0) if size is None else fit_size(h0, w0, size, keep_aspect)
    x = resize(image, target)[None]
    with torch.no_grad():
        maps = model(x)
    people = decode(maps, target, settings)[0]
    return scale_people(people, w0 / target[1], h0 / target[0]), maps, target


def run_detect(model: PoseNet, paths: Sequence[Path], out: Path, size: tuple[int, int] | None,
               keep_aspect: bool, save_maps: bool, settings: str, config: dict,
               max_pixels: int = DEFAULT_MAX_PIXELS) -> list[Detection]:
    """Detect people in each file and write the run folder ``out``:
    ``figures/<stem>.png`` (skeletons drawn), ``artifacts/people.json`` (COCO keypoint results, image_id =
    position in ``images``), ``artifacts/<stem>_maps.npz`` (heatmaps, pafs; with ``save_maps``),
    ``metrics.json`` / ``metrics.csv`` (people and joints per image), ``config.yaml``, ``log.txt``.
    Images are all read first, so a bad file fails before anything is written."""
    images = [load_image(p, max_pixels) for p in paths]
    run = RunFolder(out, config)
    results, rows = [], []
    stems = _unique_stems(paths)
    for path, stem, image in zip(paths, stems, images, strict=True):
        people, maps, target = detect_image(model, image, size, keep_aspect, settings)
        results.append(Detection(Path(path), people, target))
        save_image(draw_people(image, people), run.figures / f"{stem}.png")
        if save_maps:
            _save_maps(run.artifacts / f"{stem}_maps.npz", maps)
        joints = [int(p.part_count) for p in people]
        rows.append({"image": str(path), "people": len(people), "joints": sum(joints),
                     "input_h": target[0], "input_w": target[1]})
        run.log(f"{path}: {len(people)} people, joints per person {joints}")
    coco = coco_keypoint_results([d.people for d in results], list(range(len(results))))
    run.write_json("artifacts/people.json", {"images": [str(p) for p in paths], "annotations": coco})
    run.write_csv("metrics.csv", rows)
    run.write_json("metrics.json", {"images": len(rows), "people": sum(r["people"] for r in rows),
                                    "joints": sum(r["joints"] for r in rows), "per_image": rows})
    return results


def _unique_stems(paths: Sequence[Path]) -> list[str]:
    seen: dict[str, int] = {}
    out = []
    for p in paths:
        stem = Path(p).stem
        n = seen.get(stem, 0)
        seen[stem] = n + 1
        out.append(stem if n == 0 else f"{stem}_{n}")
    return out


def _save_maps(path: Path, maps) -> None:
    tmp = path.with_name(path.stem + ".tmp.npz")
    np.savez_compressed(tmp, heatmaps=maps.heatmaps[0].numpy(), pafs=maps.pafs[0].numpy(), stride=maps.stride)
    tmp.replace(path)
