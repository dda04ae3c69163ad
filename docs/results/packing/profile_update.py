"""Where a pack's update goes, operator by operator (issue 21): one part of a split pack
(``seeds=K``, one torch thread), its vmapped ``ClipPPOVarianceLoss`` forward and backward
with the parameter stack, and Adam, on one real rollout; against one seed's loss without vmap,
on one minibatch and on as many samples as the K seeds' minibatches (the kernels' share).

Usage: ``python docs/results/packing/profile_update.py <variant> <ppo> <K>``. Prints the ms
per minibatch of each piece (medians of 100 calls) and torch.profiler's operators by self
CPU time over 50 minibatches.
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

from torchrl_varcur.modules.stacked import stack_parameters
from torchrl_varcur.trainers import VarianceTrainer, register_configs

CONF = pathlib.Path(__file__).resolve().parents[3] / "conf"


def ms(call, n=100) -> float:
    call()
    times = []
    for _ in range(n):
        start = time.perf_counter()
        call()
        times.append(time.perf_counter() - start)
    return 1e3 * statistics.median(times)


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

        def vmapped():
            params = stack_parameters(engine._losses, engine.names)
            terms = engine._loss_step(params, batch)
            sum(terms.get(n) for n in terms.keys() if n.startswith("loss_")).sum().backward()

        def single():
            terms = engine._one_seed_loss(batch[0])
            sum(terms.get(n) for n in terms.keys() if n.startswith("loss_")).backward()

        wide = data[0, : k * cfg.ppo.minibatch_size]  # one seed, as many samples as K seeds

        def single_wide():
            terms = engine._one_seed_loss(wide)
            sum(terms.get(n) for n in terms.keys() if n.startswith("loss_")).backward()

        pieces = {
            f"one seed's loss, forward + backward (no vmap, B={cfg.ppo.minibatch_size})": single,
            f"one seed's loss on {k} x {cfg.ppo.minibatch_size} samples (no vmap)": single_wide,
            f"{k} seeds: parameter stack + vmapped loss, forward + backward": vmapped,
            f"{k} seeds: parameter stack alone": lambda: stack_parameters(
                engine._losses, engine.names
            ),
            f"{k} seeds: Adam step (fused, {k} x {len(engine.names)} tensors)": engine.optim.step,
        }
        print(f"variant={variant} ppo={ppo} seeds={k}: ms per minibatch (median of 100)")
        for name, call in pieces.items():
            print(f"  {ms(call):7.2f}  {name}")
        with profile() as prof:
            for _ in range(50):
                vmapped()
                engine.optim.step()
        print(prof.key_averages().table(sort_by="self_cpu_time_total", row_limit=20))


if __name__ == "__main__":
    main(sys.argv[1], sys.argv[2], int(sys.argv[3]))
