"""Copy a sweep's records for committing: ``python examples/export_records.py
sweep_dir=multirun/<sweep> out_dir=docs/results/<study>/<sweep>``.

Keeps ``multirun.yaml`` and, per run, ``config.yaml``, ``summary.json``, ``metrics.csv``,
``error.txt`` and ``.hydra/overrides.yaml`` (no checkpoints, no logs); ``out_dir`` must be
new. ``examples/analyze.py sweep_dir=<out_dir>`` then reproduces the sweep's report.
"""

from __future__ import annotations

import sys

from omegaconf import OmegaConf

from torchrl_varcur.analysis.collect import export_records


def main() -> None:
    args = OmegaConf.from_cli()
    if set(args) != {"sweep_dir", "out_dir"}:
        sys.exit(__doc__)
    try:
        runs = export_records(args.sweep_dir, args.out_dir)
    except (FileNotFoundError, FileExistsError) as err:
        sys.exit(f"error: {err}")
    print(f"exported {runs} runs to {args.out_dir}")


if __name__ == "__main__":
    main()
