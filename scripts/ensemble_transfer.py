"""Experiment: does adding a black-box BlazePose term (NES) to a white-box noise attack improve transfer?

Runs one single-image suppression attack (IGSM, signed steps) on the white-box network, with
``--weight 0`` (white-box only) or with ``weight * BlazePose score`` added through
:class:`invisible.attacks.blackbox.BlackBoxTerm`, stores the clean and attacked image in the run folder and
writes the transfer report (``RUN/transfer/blazepose/``). Prints the seconds per step and both estimators'
joints before and after. Needs the ``[transfer]`` extra.

    .venv/bin/python scripts/ensemble_transfer.py IMAGE --eps 4 --steps 100 --weight 0 --out runs/wb-eps4
    .venv/bin/python scripts/ensemble_transfer.py IMAGE --eps 4 --steps 100 --weight 50 --out runs/ens-eps4
"""

from __future__ import annotations

import argparse
import sys
import time
from pathlib import Path

ROOT = Path(__file__).resolve().parents[1]
sys.path.insert(0, str(ROOT / "src"))

import torch  # noqa: E402

from invisible.attacks import AdditiveNoise, Budget, LoopSettings, PoseLoss, optimise  # noqa: E402
from invisible.attacks.blackbox import BlackBoxTerm, NESSettings  # noqa: E402
from invisible.data.datasets import TensorImages  # noqa: E402
from invisible.data.images import load_image, resize  # noqa: E402
from invisible.estimators import BlazePoseEstimator, BlazePoseSettings, OpenPoseEstimator  # noqa: E402
from invisible.experiments.eval_images import save_eval_images  # noqa: E402
from invisible.experiments.transfer import estimator_config, run_transfer  # noqa: E402
from invisible.models import load_model  # noqa: E402
from invisible.runs import RunFolder  # noqa: E402


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("image", type=Path)
    ap.add_argument("--size", default="368x432", help="HEIGHTxWIDTH")
    ap.add_argument("--eps", type=float, default=4.0, help="L_inf budget, 0..255 units")
    ap.add_argument("--steps", type=int, default=100)
    ap.add_argument("--step-size", type=float, default=1.0)
    ap.add_argument("--weight", type=float, default=0.0, help="factor on the BlazePose score (0 = white box)")
    ap.add_argument("--samples", type=int, default=8, help="NES antithetic pairs per step")
    ap.add_argument("--sigma", type=float, default=4.0, help="NES probe std, 0..255 units")
    ap.add_argument("--out", type=Path, required=True)
    args = ap.parse_args()
    h, w = (int(v) for v in args.size.split("x"))
    images = resize(load_image(args.image), (h, w))[None].round()
    model = load_model("mobilenet_thin")
    black = BlazePoseEstimator()
    config = {"command": "scripts/ensemble_transfer.py", "image": str(args.image), "size": [h, w],
              "eps": args.eps, "steps": args.steps, "step_size": args.step_size, "weight": args.weight,
              "nes": {"samples": args.samples, "sigma": args.sigma}, "loss": "suppress"}
    run = RunFolder(args.out, config)
    formation = AdditiveNoise((h, w), budget=Budget("linf", args.eps), clean=images)
    term = None
    if args.weight > 0:
        probe = BlazePoseEstimator(BlazePoseSettings(visibility_threshold=0.0))
        term = BlackBoxTerm(probe, args.weight, NESSettings(samples=args.samples, sigma=args.sigma))
    settings = LoopSettings(steps=args.steps, batch_size=1, optimizer="sign", lr=args.step_size,
                            progress=False)
    t0 = time.perf_counter()
    result = optimise(model, formation, PoseLoss("suppress"), TensorImages(images), settings,
                      checkpoint_dir=run.checkpoints, regulariser=term, log=run.log)
    seconds = time.perf_counter() - t0
    with torch.no_grad():
        attacked = formation({"image": images})
    save_eval_images(run, images, attacked)
    white = OpenPoseEstimator(model)
    summary = run_transfer(run.root, black, white, {"command": "evaluate transfer",
                                                    "estimator": estimator_config(black)})
    row = summary["per_image"][0]
    per_step = seconds / max(result.steps - result.resumed_from, 1)
    run.write_json("metrics.json", {"seconds_per_step": per_step, "loss": result.loss,
                                    "black_box_score": term.last if term else None, "transfer": row})
    print(f"eps {args.eps:g} weight {args.weight:g}: {per_step:.2f} s/step; "
          f"white box {row['white_box.joints_clean']} -> {row['white_box.joints_attacked']} joints, "
          f"BlazePose {row['black_box.joints_clean']} -> {row['black_box.joints_attacked']} joints")


if __name__ == "__main__":
    main()
