"""Demo of the Panda suite: scripted controllers on the batched TorchRL env.

Usage: ``python examples/demo_env.py [--num-envs 32] [--seed 0]``. Prints the success rate
of a proportional reacher and of a scripted pusher, and the simulated steps per second.
"""

from __future__ import annotations

import argparse
import time

from torchrl_varcur.envs import EPISODE_STEPS, make_env
from torchrl_varcur.envs.scripted import scripted_policy


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__)
    parser.add_argument("--num-envs", type=int, default=32)
    parser.add_argument("--seed", type=int, default=0)
    args = parser.parse_args()
    for name in ("PandaReachDense", "PandaPushDense"):
        env = make_env(name, num_envs=args.num_envs, seed=args.seed)
        policy = scripted_policy(name, args.num_envs)
        start = time.perf_counter()
        td = env.rollout(EPISODE_STEPS, policy=policy, break_when_any_done=False)
        elapsed = time.perf_counter() - start
        success = td["next", "success"][:, -1].float().mean().item()
        frames = td.numel()
        print(
            f"{name}: scripted success {success:.2f} over {args.num_envs} episodes, {frames / elapsed:.0f} steps/s"
        )


if __name__ == "__main__":
    main()
