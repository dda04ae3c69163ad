"""Cost of the variance estimators over a 12 x 512 rollout, as a multiple of one GAE call.

GAE and every estimator run on the same rollout in the same process, each timed as the
median of repeated calls (64-64 tanh networks for the value and the variance, on CPU).
RND's intrinsic reward is computed by its env transform during collection, not here.
Usage: ``python examples/benchmark_variance.py [--repeats 30] [--obs-dim 9]``.
"""

from __future__ import annotations

import argparse
import statistics
import time

import torch
from tensordict import TensorDict
from torchrl.modules import MLP, ValueOperator
from torchrl.objectives.value import GAE

from torchrl_varcur.variance import (
    AbsoluteRewardBonus,
    PooledVarianceEstimator,
    TDVarianceEstimator,
    TrueVarianceEstimator,
    UniformNoiseBonus,
    make_variance_network,
)


def make_rollout(workers: int, horizon: int, obs_dim: int) -> TensorDict:
    g = torch.Generator().manual_seed(0)
    obs = torch.randn(workers, horizon + 1, obs_dim, generator=g)
    done = torch.zeros(workers, horizon, 1, dtype=torch.bool)
    done[:, 49::50] = True  # 50-step episodes, cut by the horizon
    return TensorDict(
        {
            "observation": obs[:, :-1],
            "next": {
                "observation": obs[:, 1:],
                "reward": -torch.rand(workers, horizon, 1, generator=g),
                "done": done,
                "terminated": torch.zeros_like(done),
            },
        },
        [workers, horizon],
        names=[None, "time"],
    )


def median_time(fn, td, repeats: int) -> float:
    fn(td.clone())
    times = []
    for _ in range(repeats):
        data = td.clone()
        start = time.perf_counter()
        fn(data)
        times.append(time.perf_counter() - start)
    return statistics.median(times)


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__)
    parser.add_argument("--repeats", type=int, default=30)
    parser.add_argument("--obs-dim", type=int, default=9)
    parser.add_argument("--workers", type=int, default=12)
    parser.add_argument("--horizon", type=int, default=512)
    args = parser.parse_args()
    torch.set_num_threads(1)
    td = make_rollout(args.workers, args.horizon, args.obs_dim)
    critic = ValueOperator(
        MLP(args.obs_dim, 1, num_cells=[64, 64], activation_class=torch.nn.Tanh), ["observation"]
    )
    net = make_variance_network(["observation"], args.obs_dim)
    j_net = make_variance_network(["observation"], args.obs_dim, out_keys=["return_variance"])
    gae = GAE(gamma=0.99, lmbda=0.95, value_network=critic)
    td["td_error"] = torch.randn(args.workers, args.horizon, 1)  # as the value estimator writes
    candidates = {
        "AbsoluteRewardBonus": AbsoluteRewardBonus(),
        "UniformNoiseBonus": UniformNoiseBonus(seed=0),
        "TrueVarianceEstimator (eq. 9)": TrueVarianceEstimator(),
        "TrueVarianceEstimator (as-run)": TrueVarianceEstimator(trace_decay=0.99 * 0.95),
        "PooledVarianceEstimator (eq. 10-11)": PooledVarianceEstimator(net),
        "TDVarianceEstimator (J and its target)": TDVarianceEstimator(j_net),
    }
    with torch.no_grad():
        base = median_time(gae, td, args.repeats)
        print(f"{args.workers} x {args.horizon} rollout, obs dim {args.obs_dim}, one thread")
        print(f"  {'GAE (baseline)':<38s} {base * 1e3:8.3f} ms  {1:5.2f} x GAE")
        for label, module in candidates.items():
            t = median_time(module, td, args.repeats)
            print(f"  {label:<38s} {t * 1e3:8.3f} ms  {t / base:5.2f} x GAE")


if __name__ == "__main__":
    main()
