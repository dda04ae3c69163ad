"""Evaluation of a trained checkpoint: return and success with confidence intervals, and a video."""

from __future__ import annotations

import pathlib

import numpy as np
from statsmodels.stats.proportion import proportion_confint
from statsmodels.stats.weightstats import DescrStatsW

from torchrl_varcur.trainers.env_factory import EPISODE_REWARD
from torchrl_varcur.trainers.trainer import VarianceTrainer

VIDEO_FORMATS = (".gif", ".mp4")


def evaluate_checkpoint(
    checkpoint, episodes: int = 100, seed: int = 12345, video=None, alpha: float = 0.05
) -> dict:
    """Runs the deterministic policy of ``checkpoint`` for ``episodes`` fresh episodes.

    Returns the mean raw return with a t confidence interval and the success rate (on the
    decoy tasks also the trapped rate) with a Wilson interval (all at level ``1 - alpha``,
    statsmodels). With ``video`` (``.gif``
    or ``.mp4``), the first episode is rendered headless from the ``overview`` camera.
    """
    if episodes < 1:
        raise ValueError(f"episodes must be >= 1, got {episodes}")
    if video is not None and pathlib.Path(video).suffix not in VIDEO_FORMATS:
        raise ValueError(f"video must end in {' or '.join(VIDEO_FORMATS)}, got {video}")
    trainer = VarianceTrainer.from_checkpoint(checkpoint)
    env = trainer.make_eval_env(episodes, seed)
    frames = []
    callback = None
    if video is not None:
        physics = env.base_env.physics[0]

        def callback(*_):
            frames.append(physics.render(height=360, width=480, camera_id="overview"))

    td = trainer.evaluation_rollout(env, callback=callback)
    returns = td.get(("next", EPISODE_REWARD))[:, -1, 0].double().numpy()
    success = td.get(("next", "success"))[:, -1, 0].numpy()
    stats = DescrStatsW(returns)
    low, high = stats.tconfint_mean(alpha=alpha) if episodes > 1 else (np.nan, np.nan)
    rates = {"success": success}
    if ("next", "trapped") in td.keys(True):
        rates["trapped"] = td.get(("next", "trapped"))[:, -1, 0].numpy()
    result = {
        "checkpoint": str(checkpoint),
        "env": trainer.cfg.env.label(),
        "variant": trainer.spec.variant,
        "form": trainer.spec.form,
        "seed": seed,
        "run_seed": trainer.cfg.seed,
        "episodes": episodes,
        "return_mean": float(stats.mean),
        "return_ci": [float(low), float(high)],
        "confidence": 1 - alpha,
    }
    for name, flags in rates.items():
        low, high = proportion_confint(int(flags.sum()), episodes, alpha=alpha, method="wilson")
        result[f"{name}_rate"] = float(flags.mean())
        result[f"{name}_ci"] = [float(low), float(high)]
    if video is not None:
        result["video"] = str(write_video(frames, video))
    return result


def write_video(frames: list[np.ndarray], path, fps: int = 25) -> pathlib.Path:
    """GIF through Pillow (always available with matplotlib), MP4 through imageio-ffmpeg."""
    path = pathlib.Path(path)
    path.parent.mkdir(parents=True, exist_ok=True)
    if path.suffix == ".gif":
        from PIL import Image

        images = [Image.fromarray(f) for f in frames]
        images[0].save(
            path, save_all=True, append_images=images[1:], duration=int(1000 / fps), loop=0
        )
    elif path.suffix == ".mp4":
        import imageio.v3 as iio  # pip install imageio imageio-ffmpeg

        iio.imwrite(path, np.stack(frames), fps=fps)
    else:
        raise ValueError(f"video must end in .gif or .mp4, got {path}")
    return path
