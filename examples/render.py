"""Render a scripted Panda episode headless to PNG (and optionally MP4).

Usage: ``MUJOCO_GL=egl python examples/render.py --task PandaPushDense --out render_out``;
on the decoy tasks ``--target decoy`` drives to the decoy (red) instead of the goal (green).
"""

from __future__ import annotations

import argparse
import os

os.environ.setdefault("MUJOCO_GL", "egl")

import matplotlib.pyplot as plt  # noqa: E402
import numpy as np  # noqa: E402
import torch  # noqa: E402
from tensordict import TensorDict  # noqa: E402

from torchrl_varcur.envs import TASKS, load  # noqa: E402
from torchrl_varcur.envs.scripted import TARGETS, scripted_policy  # noqa: E402


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__)
    parser.add_argument("--task", default="PandaPushDense", choices=sorted(TASKS))
    parser.add_argument("--seed", type=int, default=0)
    parser.add_argument("--out", default="render_out")
    parser.add_argument("--target", default="goal", choices=TARGETS)
    parser.add_argument(
        "--mp4", action="store_true", help="also write an MP4 (needs imageio-ffmpeg)"
    )
    args = parser.parse_args()
    os.makedirs(args.out, exist_ok=True)
    env = load(args.task, random=args.seed)
    policy = scripted_policy(args.task, 1, args.target)
    step = env.reset()
    frames = []
    while True:
        frames.append(env.physics.render(height=360, width=480, camera_id="overview"))
        if step.last():
            break
        td = TensorDict({k: torch.as_tensor(v)[None] for k, v in step.observation.items()}, [1])
        step = env.step(policy(td)["action"][0].numpy())
    picks = [0, len(frames) // 4, len(frames) // 2, len(frames) - 1]
    fig, axes = plt.subplots(1, len(picks), figsize=(4 * len(picks), 3.2))
    for ax, i in zip(axes, picks, strict=True):
        ax.imshow(frames[i])
        ax.set_title(f"step {i}")
        ax.axis("off")
    outcome = ", ".join(
        f"{flag}={bool(step.observation[flag][0])}"
        for flag in ("success", "trapped")
        if flag in step.observation
    )
    fig.suptitle(f"{args.task}, seed {args.seed}, scripted to the {args.target}: {outcome}")
    suffix = "" if args.target == "goal" else f"_{args.target}"
    png = os.path.join(args.out, f"{args.task}{suffix}.png")
    fig.savefig(png, dpi=80, bbox_inches="tight")
    print(f"wrote {png}")
    if args.mp4:
        import imageio.v3 as iio

        mp4 = os.path.join(args.out, f"{args.task}.mp4")
        iio.imwrite(mp4, np.stack(frames), fps=25)
        print(f"wrote {mp4}")


if __name__ == "__main__":
    main()
