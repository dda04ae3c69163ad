"""Where a pack's update goes, operator by operator (issue 21): one part of a split pack
(``seeds=K``, one torch thread), its loss forward and backward on the stacked parameters,
batched (``PackedVarianceLoss``, the pack's default) and vmapped (TorchRL's
``ClipPPOVarianceLoss`` under ``torch.vmap``), and Adam, on one real rollout; against one
seed's loss without vmap, on one minibatch and on as many samples as the K seeds'
minibatches (the kernels' share); then whole updates (``epochs`` passes) on both paths.

Usage: ``python docs/results/packing/profile_update.py <variant> <ppo> <K>``. Prints the ms
per minibatch of each piece (medians of 100 calls, the two paths' calls interleaved),
torch.profiler's operators by self CPU time over 50 batched minibatches, and the seconds of
whole updates on both paths, alternating.
"""

from __future__ import annotations

import pathlib
import statistics
import sys
import tempfile
import time

import torch
from hydra import compose, initialize_config_dir
from torch.profiler import profile

from torchrl_varcur.modules.stacked import vmap_over_seeds
from torchrl_varcur.trainers import VarianceTrainer, register_configs

CONF = pathlib.Path(__file__).resolve().parents[3] / "conf"


def interleaved(calls, n=100) -> list[float]:
    """Each call's median ms over ``n`` rounds, the calls taking turns within a round (so
    that the machine's drift falls on all of them alike)."""
    for call in calls:
        call()
    times = [[] for _ in calls]
    for _ in range(n):
        for call, own in zip(calls, times, strict=True):
            start = time.perf_counter()
            call()
            own.append(time.perf_counter() - start)
    return [1e3 * statistics.median(own) for own in times]


def main(variant: str, ppo: str, k: int) -> None:
    torch.set_num_threads(1)
    register_configs()
    overrides = [f"variant={variant}", f"ppo={ppo}", f"seeds={k}", "cycles=1", "logger=none"]
    overrides += ["progress=false", "eval_every=1", "checkpoint_every=1", "eval_episodes=2"]
    with initialize_config_dir(str(CONF), version_base=None):
        cfg = compose("config", overrides=overrides)
    with tempfile.TemporaryDirectory() as run_dir:
        trainer = VarianceTrainer(cfg, run_dir)
        engine = trainer.engine
        captured = {}
        optimise = engine.optimise

        def capture(rollout):
            captured["rollout"] = rollout.clone()
            return optimise(rollout)

        engine.optimise = capture
        trainer.fit()  # one cycle: a real rollout, estimated
        loss0 = engine.runs[0].loss
        data = captured["rollout"].reshape(k, -1).select(*loss0.in_keys, strict=False)
        batch = data[:, : cfg.ppo.minibatch_size]

        batched_step = engine._loss_step
        loss0.reduction = "none"  # the vmapped loss's form (the batched one reads no reduction)
        loss0.analytic_entropy_unchecked = True
        vmapped_step = vmap_over_seeds(loss0, engine._one_seed_loss, randomness="error")

        def backward(terms):
            sum(terms.get(n) for n in terms.keys() if n.startswith("loss_")).sum().backward()

        def batched():
            backward(batched_step(engine._stack(), batch))

        def vmapped():
            backward(vmapped_step(engine._stack(), batch))

        def single():
            backward(engine._one_seed_loss(batch[0]))

        wide = data[0, : k * cfg.ppo.minibatch_size]  # one seed, as many samples as K seeds

        def single_wide():
            backward(engine._one_seed_loss(wide))

        adam_tensors = len(engine.optim.param_groups[0]["params"])
        pieces = {
            f"one seed's loss, forward + backward (no vmap, B={cfg.ppo.minibatch_size})": single,
            f"one seed's loss on {k} x {cfg.ppo.minibatch_size} samples (no vmap)": single_wide,
            f"{k} seeds: stacked parameters + batched loss, forward + backward": batched,
            f"{k} seeds: stacked parameters + vmapped loss, forward + backward": vmapped,
            f"{k} seeds: stacked parameters alone (views of the leaves, taken once)": engine._stack,
            f"{k} seeds: Adam step (fused, {adam_tensors} tensors)": engine.optim.step,
        }
        print(f"variant={variant} ppo={ppo} seeds={k}: ms per minibatch (median of 100)")
        for name, value in zip(pieces, interleaved(list(pieces.values())), strict=True):
            print(f"  {value:7.2f}  {name}")
        with profile() as prof:
            for _ in range(50):
                batched()
                engine.optim.step()
        print(prof.key_averages().table(sort_by="self_cpu_time_total", row_limit=20))
        rollout = captured["rollout"]
        print(f"whole updates ({cfg.ppo.epochs} epochs of {data.shape[1]} samples per seed), s:")
        for _ in range(3):
            for path, step in (("batched", batched_step), ("vmapped", vmapped_step)):
                engine._loss_step = step
                start = time.perf_counter()
                engine.optimise(rollout.clone())
                print(f"  {path:8s} {time.perf_counter() - start:6.2f}")


if __name__ == "__main__":
    main(sys.argv[1], sys.argv[2], int(sys.argv[3]))
