"""How well each depth-encoder head predicts the proximity grid from the RGB frame.

The frames are the cpu warm start's demonstrations (`imitation.collect_parallel`, seed 0:
30 k perturbed expert steps); each variant is fitted by `pretrain.fit_depth_encoder` on them
(the last 10 % of the frames, the last corridors flown, validate) and reported as validation R^2
of the 9 x 16 grid, with its fit time.

    python benchmarks/encoder_heads.py [--frames 30000] [--epochs 20] [--only "grid (cpu profile)"]
        [--image-size 72 128]

The "+ flip" variants augment the training minibatches (`pretrain.augment`: "flip", "jitter"):
more frames raised R^2, and these make more of the same frames.
`--image-size` renders the demonstrations at another resolution (same FoV; the expert does not
see the frames, so the same seed flies the same states).
"""

from __future__ import annotations

import argparse
import time

import torch as th

from mavca import profiles
from mavca.imitation import collect_demonstrations
from mavca.pretrain import fit_depth_encoder

LINEAR = {"head": "linear", "channels": [32, 64, 64], "kernels": [5, 3, 3], "strides": [2, 2, 2]}
VARIANTS = {
    "linear, 64-d embedding (before)": {**LINEAR, "embed_dim": 64},
    "linear, 144-d embedding": {**LINEAR, "embed_dim": 144},
    "grid (cpu profile)": {},
    # one more stride-2 conv keeps the 9 x 16 feature map for a 72 x 128 frame (--image-size)
    "grid, strides 2-2-2-1": {"strides": [2, 2, 2, 1]},
    "grid + flip": {"augment": ["flip"]},
    "grid + flip + colour jitter": {"augment": ["flip", "jitter"]},
}


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--frames", type=int, default=30_000)
    parser.add_argument("--epochs", type=int, default=20)
    parser.add_argument("--only", choices=sorted(VARIANTS), nargs="+", default=sorted(VARIANTS))
    parser.add_argument("--image-size", type=int, nargs=2, default=None, metavar=("H", "W"))
    args = parser.parse_args()
    base = profiles.load_profile("cpu")
    if args.image_size:
        base = profiles.with_changes(base, env={"image_size": args.image_size})
    t0 = time.time()
    demos = collect_demonstrations(base, args.frames, base.warm_start.workers, base.seed)
    print(f"{len(demos['image'])} frames in {time.time() - t0:.0f} s", flush=True)
    th.set_num_threads(2)
    for name in args.only:
        changes = VARIANTS[name]
        prof = profiles.with_changes(base, pretrain={**changes, "epochs": args.epochs})
        t0 = time.time()
        _, report = fit_depth_encoder(demos["image"], demos["target"], prof)
        curve = [
            round(1 - h["val_mse"] / report["val_mse"] * (1 - report["val_r2"]), 3)
            for h in report["history"]
        ]
        print(
            f"{name}: val R^2 {report['val_r2']:.3f} (per epoch {curve}), "
            f"train MSE {report['train_mse']:.4f}, {time.time() - t0:.0f} s",
            flush=True,
        )


if __name__ == "__main__":
    main()
