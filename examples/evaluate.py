"""Evaluate a trained policy: ``python examples/evaluate.py checkpoint=RUN/checkpoints/last.pt``.

Options (key=value): ``episodes=100``, ``seed=12345``, ``video=episode.gif`` (or ``.mp4``,
needs imageio-ffmpeg), ``out=result.json``; any other option is refused (the env, variant
and PPO settings are the checkpoint's). Prints return and success with 95% intervals and
records the run's env, variant and form with them.
"""

from __future__ import annotations

import json
import os
import sys

os.environ.setdefault("MUJOCO_GL", "egl")

from omegaconf import OmegaConf  # noqa: E402

from torchrl_varcur.records.files import (  # noqa: E402
    CheckpointError,
    RunDirError,
    atomic_write_json,
    check_writable,
)
from torchrl_varcur.trainers.evaluation import evaluate_checkpoint  # noqa: E402

OPTIONS = ("checkpoint", "episodes", "seed", "video", "out")


def main() -> None:
    args = OmegaConf.from_cli()
    unknown = sorted(set(args) - set(OPTIONS))
    if unknown:
        sys.exit(
            f"error: unknown option(s) {unknown} (the env, variant and PPO settings are the "
            f"checkpoint's own); options: {list(OPTIONS)}"
        )
    if "checkpoint" not in args:
        sys.exit(__doc__)
    try:  # the outputs are checked before the rollout, not after it
        for key in ("out", "video"):
            if args.get(key) is not None:
                check_writable(args[key])
    except RunDirError as err:
        sys.exit(f"error: {err}")
    try:
        result = evaluate_checkpoint(
            args.checkpoint,
            episodes=int(args.get("episodes", 100)),
            seed=int(args.get("seed", 12345)),
            video=args.get("video"),
        )
    except (CheckpointError, ValueError) as err:
        sys.exit(f"error: {err}")
    print(
        f"{result['episodes']} episodes: return {result['return_mean']:.3f} "
        f"[{result['return_ci'][0]:.3f}, {result['return_ci'][1]:.3f}], success {result['success_rate']:.3f} "
        f"[{result['success_ci'][0]:.3f}, {result['success_ci'][1]:.3f}] (95% CI)"
    )
    if "video" in result:
        print(f"video: {result['video']}")
    if "out" in args:
        try:
            atomic_write_json(args.out, result)
        except RunDirError as err:
            sys.exit(f"error: {err}")
    else:
        print(json.dumps(result, indent=2))


if __name__ == "__main__":
    main()
