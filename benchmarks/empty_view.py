"""What an encoder reads in the empty corridor: its proximity grid's error by row, on the line
and above it.

The empty corridor is where a policy should fly the operator's line exactly
(`policy_check.py`'s tracking guard); a policy that climbs there reacts to something its encoder
sees and the scene does not hold. This renders the corridor at x = `--x` m, hovering on the line
and `--heights` above it, and prints for each encoder the mean of predicted minus true proximity
(1 - d / 20 m) per grid row, top to bottom. Positive: the row is seen nearer than it is.

    python benchmarks/empty_view.py data/models/cpu/policy.zip [ENCODER.pt ...] [--x 20]

An encoder is a policy zip (its actor's frozen encoder) or an encoder file (.pt).
"""

from __future__ import annotations

import argparse

import numpy as np

from mavca import dynamics, paper
from mavca.envs import TeleopEnv
from mavca.perception import DEPTH_MAX, predict_grids
from mavca.policy import DepthEncoder, load_encoder
from mavca.pretrain import depth_targets
from mavca.worlds.scenarios import make_world


def row_errors(
    encoders: dict[str, DepthEncoder], x: float, heights: list[float]
) -> list[tuple[float, np.ndarray, dict[str, np.ndarray]]]:
    """Per height above the line: the true grid's row means and each encoder's row-mean error."""
    first = next(iter(encoders.values()))
    env = TeleopEnv(v_d=2.0, image_size=first.image_hw, with_depth=True, world=make_world("empty"))
    env.reset(seed=0)
    out = []
    for z in heights:
        env.state = dynamics.hover(np.array([x, 0.0, z]))
        obs = env._observation()
        true = depth_targets(obs["depth"][None], first.grid, DEPTH_MAX)[0]
        errors = {
            name: (predict_grids(encoder, obs["image"][None])[0] - true).mean(axis=1)
            for name, encoder in encoders.items()
        }
        out.append((z, true.mean(axis=1), errors))
    env.close()
    return out


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("encoders", nargs="+", help="policy zips or encoder files")
    parser.add_argument("--x", type=float, default=20.0, help="[m] along the corridor")
    parser.add_argument(
        "--heights", type=float, nargs="+", default=[0.0, 0.75, 1.5], help="[m] above the line"
    )
    args = parser.parse_args()
    if not 0.0 <= args.x < paper.X_MAX_CORRIDOR:
        raise ValueError(f"--x must be in [0, {paper.X_MAX_CORRIDOR}) m, got {args.x}")
    encoders = {spec: load_encoder(spec) for spec in args.encoders}
    width = max(len(name) for name in encoders)
    for z, true, errors in row_errors(encoders, args.x, args.heights):
        print(
            f"{z:+.2f} m above the line, true proximity by row: "
            + " ".join(f"{v:.2f}" for v in true)
        )
        for name, error in errors.items():
            print(f"  {name:>{width}}  predicted - true: " + " ".join(f"{v:+.2f}" for v in error))


if __name__ == "__main__":
    main()
