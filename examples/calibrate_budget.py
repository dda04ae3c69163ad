"""The budget half of a task's calibration (spec section 13): how long ``original`` must train
before its outcome stops changing.

    python examples/train.py -m variant=original env=panda_reach_decoy seed=50 seeds=10 \\
        cycles=480 eval_every=30 progress=false env.num_threads=2 hydra.sweep.dir=<sweep>
    python examples/calibrate_budget.py sweep_dir=<sweep> out_dir=<dir> [lengths=[60,120,240,480]]

Reads each run's evaluations at the given lengths (one long run per seed gives all of
them), classifies each run there (solved / trapped / neither) and writes ``classes.csv``
(run x length), ``budget.csv`` (per length B: the classes, how many runs changed class or
escaped the trap by 2B, and whether B is stable) and the sweep's own report
(``examples/analyze.py``), then prints the budget: the shortest stable length.
"""

from __future__ import annotations

import pathlib
import sys

from omegaconf import OmegaConf

from torchrl_varcur.analysis import analyze
from torchrl_varcur.analysis.collect import collect_runs
from torchrl_varcur.analysis.study import outcome_classes, stable_budget
from torchrl_varcur.records.files import atomic_write_text


def main() -> None:
    args = OmegaConf.from_cli()
    if not {"sweep_dir", "out_dir"} <= set(args) or set(args) - {"sweep_dir", "out_dir", "lengths"}:
        sys.exit(__doc__)
    lengths = [int(x) for x in args.get("lengths", [60, 120, 240, 480])]
    out = pathlib.Path(args.out_dir)
    try:
        runs, curves = collect_runs(args.sweep_dir)
    except FileNotFoundError as err:
        sys.exit(f"error: {err}")
    done = runs[runs.status == "complete"]
    classes = outcome_classes(curves[curves.run_dir.isin(set(done.run_dir))], lengths)
    table = stable_budget(classes)
    out.mkdir(parents=True, exist_ok=True)
    wide = classes.pivot(index="seed", columns="cycles", values="class").reset_index()
    atomic_write_text(out / "classes.csv", wide.to_csv(index=False))
    atomic_write_text(out / "budget.csv", table.to_csv(index=False))
    analyze(args.sweep_dir, out)
    print(wide.to_string(index=False))
    print(table.to_string(index=False))
    stable = table[table.stable]
    print(f"budget: {int(stable.budget.min())} cycles" if len(stable) else "no stable budget")


if __name__ == "__main__":
    main()
