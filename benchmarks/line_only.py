"""Flying the line with no avoidance: the tracking cascade of eq. 9 (first case), 10, 11 only.

    .venv/bin/python benchmarks/line_only.py [--speed 2.0] [--scenarios TL1 TL2 TL3 TL4]

The floor every policy has to clear: APF-CATF with delta_2 ~ 0, i.e. it never avoids. Same
noisy trials (seeds 0-9) as the evaluation.
"""

from __future__ import annotations

import argparse

import numpy as np

from mavca import evaluation
from mavca.baseline import APFCATF


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--speed", type=float, default=2.0)
    parser.add_argument("--scenarios", nargs="+", default=["TL1", "TL2", "TL3", "TL4"])
    parser.add_argument("--trials", type=int, default=10)
    args = parser.parse_args()
    controller = APFCATF(delta_1=1e-9, delta_2=2e-9)
    rates = []
    for scenario in args.scenarios:
        env = evaluation.make_env("apf", scenario, args.speed, (36, 64))
        rows = [evaluation.fly_trial(env, controller, seed)[0] for seed in range(args.trials)]
        env.close()
        sr = np.mean([r["success"] for r in rows])
        x = np.mean([r["x_final"] for r in rows])
        rates.append(sr)
        print(f"{scenario}: SR {sr:.1f}, mean x at the end {x:.0f} m")
    print(f"mean SR {np.mean(rates):.2f} at v_d = {args.speed} m/s")


if __name__ == "__main__":
    main()
