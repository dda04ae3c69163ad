"""The scripted half of PandaReachDecoy's calibration (spec section 11): for each ``delta``
(``delta_sparse`` on the sparse task),
the scripted policies to the goal and to the decoy, their success, trapped rate and return.

Usage: ``python examples/calibrate_decoy.py --deltas 0.05 0.1 0.2 --episodes 500``
(writes ``scripted.csv`` to ``--out``). The learning half is a Hydra sweep of ``original``
over ``env.delta`` (see ``docs/results/decoy_calibration/README.md``).
"""

from __future__ import annotations

import argparse
import pathlib

import pandas as pd

from torchrl_varcur.envs.scripted import scripted_outcomes
from torchrl_varcur.records.files import atomic_write_text


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__)
    parser.add_argument("--task", default="PandaReachDecoyDense")
    parser.add_argument("--deltas", type=float, nargs="+", default=[0.05, 0.1, 0.2])
    parser.add_argument("--episodes", type=int, default=500)
    parser.add_argument("--seed", type=int, default=0)
    parser.add_argument("--out", default="docs/results/decoy_calibration")
    args = parser.parse_args()
    rows = []
    for delta in args.deltas:
        for target in ("goal", "decoy"):
            outcome = scripted_outcomes(args.task, args.episodes, args.seed, target, delta=delta)
            rows.append({"task": args.task, "delta": delta, "policy": target, **outcome})
    table = pd.DataFrame(rows)
    out = pathlib.Path(args.out)
    out.mkdir(parents=True, exist_ok=True)
    atomic_write_text(out / "scripted.csv", table.to_csv(index=False))
    print(table.to_string(index=False))


if __name__ == "__main__":
    main()
