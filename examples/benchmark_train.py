"""End-to-end PPO training frames/s: our trainer against a stock TorchRL pipeline, in one invocation.

The stock pipeline is written the way TorchRL's PPO example (``sota-implementations/ppo``)
is: the dm_control env through ``DMControlWrapper``, one per worker in a ``SerialEnv`` (or
``ParallelEnv``), the same transforms, a ``Collector``, ``GAE``, a replay buffer for the
minibatches and ``ClipPPOLoss``, with the same networks and PPO hyperparameters as ours.

Usage: ``python examples/benchmark_train.py [--ppo angorapy] [--cycles 3] [--parallel]``.
Prints frames/s of both (whole runs: ours with its set-up; the stock pipeline's clock starts
once its envs, networks and collector are built), their ratio, and where our cycles' time
goes (env: physics, Panda env, TorchRL transforms; policy inference; estimators; update).

``--variants original,ev,tdv,rnd [--repeats 3]`` instead prices each signal: our trainer
on each variant in turn (interleaved, ``--repeats`` rounds), the median seconds per cycle
of each and its ratio to the first variant's.

``--seeds 1,4,8,16 [--repeats 3]`` measures packs (spec section 12): seed-frames/s of
``seeds=K`` for each K (K = 1 is the single run; interleaved rounds, medians) against the
single run and the stock pipeline, the peak memory of the process, and where a pack's cycle
goes, and MuJoCo alone on the largest pack's copies (``mj_step``, the same substeps and
threads, no IK or TorchRL) once per round, after the round's fits: the floor, and the share of
it the pack reaches, each round against its own floor (the host's speed drifts). Each round's
line gives a fit's seed-frames/s, seconds per cycle and ratio to that round's single run.
``--processes 2`` adds each pack split over 2 processes (``processes=2``, one physics thread
each: ``--part-threads``), in the same rounds.
"""

from __future__ import annotations

import argparse
import pathlib
import resource
import statistics
import tempfile
import time
import warnings

import torch
from hydra import compose, initialize_config_dir
from torchrl.collectors import Collector
from torchrl.data import LazyTensorStorage, ReplayBuffer, SamplerWithoutReplacement
from torchrl.envs import (
    CatTensors,
    ClipTransform,
    Compose,
    DMControlWrapper,
    DoubleToFloat,
    EnvCreator,
    ParallelEnv,
    RewardSum,
    SerialEnv,
    StepCounter,
    TransformedEnv,
    VecNorm,
)
from torchrl.objectives import ClipPPOLoss
from torchrl.objectives.value import GAE

from torchrl_varcur.envs import copy_seeds, load, pack_physics_floor
from torchrl_varcur.modules import make_actor, make_critic
from torchrl_varcur.records.metrics import read_metrics
from torchrl_varcur.trainers import VarianceTrainer, register_configs
from torchrl_varcur.trainers.processes import run_parts
from torchrl_varcur.trainers.profiling import StageTimer, time_trainer_stages

CONF = pathlib.Path(__file__).resolve().parents[1] / "conf"
# The stock pipeline uses VecNorm as TorchRL's PPO example does; its deprecation notice for
# VecNormV2 (which returned NaN on this env, see torchrl_varcur/envs/transforms.py) is noise here.
warnings.filterwarnings("ignore", message=".*VecNorm", category=FutureWarning)


def app_config(overrides: list[str]):
    """The training app's config (``conf/``) with these overrides, as ``train.py`` composes it."""
    with initialize_config_dir(config_dir=str(CONF), version_base="1.3"):
        return compose("config", overrides=overrides)


def ours(cfg) -> tuple[float, dict, float]:
    """Frames/s of a whole ``fit`` (seed-frames/s of a pack: every seed's frames), its set-up
    (the trainer's envs and networks) included, seconds per cycle in each stage, and mean
    seconds per cycle."""
    with tempfile.TemporaryDirectory() as run_dir, StageTimer() as timer:
        start = time.perf_counter()
        trainer = VarianceTrainer(cfg, run_dir)
        time_trainer_stages(trainer, timer)
        trainer.fit()
        elapsed = time.perf_counter() - start
        rows = trainer.runs[0].metrics.rows
        frames = sum(r.frames for r in trainer.runs)
    collect = sum(r["time_collect"] for r in rows)
    rest = collect - timer.totals["env step (all)"] - timer.totals["policy inference"]
    stages = {}
    for name, seconds in timer.totals.items():  # in the order they were wrapped
        stages[name] = seconds / len(rows)
        if name == "policy inference":
            stages["collector and env wrapping (rest of collect)"] = rest / len(rows)
    per_cycle = sum(r["time_collect"] + r["time_estimate"] + r["time_update"] for r in rows)
    return frames / elapsed, stages, per_cycle / len(rows)


def ours_in_processes(cfg) -> tuple[float, float]:
    """Seed-frames/s of a whole ``fit`` of a pack split over processes (``cfg.processes``),
    set-up included as in :func:`ours` (the parts build their envs in their processes), and
    its seconds per cycle: the slowest part's (the parts run at once)."""
    with tempfile.TemporaryDirectory() as run_dir:
        start = time.perf_counter()
        trainer = VarianceTrainer(cfg, run_dir)
        trainer.fit()
        elapsed = time.perf_counter() - start
        rows = {seed: read_metrics(path / "metrics.csv") for seed, path in trainer.run_dirs.items()}
    frames = sum(r[-1]["frames"] for r in rows.values())
    per_part = [
        sum(r["time_collect"] + r["time_estimate"] + r["time_update"] for r in rows[part[0]])
        / len(rows[part[0]])
        for part in trainer.parts
    ]
    return frames / elapsed, max(per_part)


def pack_costs(
    overrides: list[str],
    seeds: list[int],
    parallel: bool,
    threads: int,
    repeats: int,
    processes: int = 1,
    part_threads: int = 1,
) -> None:
    """Seed-frames/s of ``seeds=K`` for each K against the single run (K = 1) and the stock
    pipeline, in this one process (``repeats`` interleaved rounds after an untimed warm-up
    fit, medians); the process's
    peak memory after each K of the first round (K ascending: an upper bound for that K);
    where the largest pack's cycle goes. With ``processes`` P > 1, each K >= 2P also split
    over P processes (``env.num_threads=part_threads`` each), in the same rounds. ``seeds``
    ascend from 1 (the single run). After each round's fits, MuJoCo alone on the largest
    pack's copies (its floor), and each round's share of its own floor (medians over rounds)."""
    split = [k for k in seeds if processes > 1 and k >= 2 * processes]
    if split:  # the parts' server, started once per job, is started here before timing
        start = time.perf_counter()
        run_parts(abs, [(0,)])
        print(
            f"  the parts' forkserver started in {time.perf_counter() - start:.1f} s (once per job)"
        )
    # An untimed one-cycle single run first: the process's first fit pays imports and first
    # calls (matplotlib, torch's kernels), which would otherwise fall on round 0's single run.
    warm = app_config([*overrides, "seeds=1", "cycles=1", "eval_every=1"])
    start = time.perf_counter()
    ours(warm)
    print(f"  an untimed one-cycle single run first (warm-up): {time.perf_counter() - start:.1f} s")
    fps, cycle, peak, stages = {k: [] for k in seeds}, {k: [] for k in seeds}, {}, {}
    split_fps, split_cycle = {k: [] for k in split}, {k: [] for k in split}
    floors, k_max = [], max(seeds)
    for round_ in range(repeats):
        for k in seeds:
            extra = [f"env.num_threads={threads}"] if k > 1 else []
            cfg = app_config([*overrides, f"seeds={k}", *extra])
            k_fps, stages[k], per_cycle = ours(cfg)
            fps[k].append(k_fps)
            cycle[k].append(per_cycle)
            peak.setdefault(k, resource.getrusage(resource.RUSAGE_SELF).ru_maxrss / 2**20)
            round_single = None if k == seeds[0] else fps[seeds[0]][-1]  # (k ascends from 1)
            print(round_line(round_, f"seeds={k:<3d}", k_fps, per_cycle, round_single), flush=True)
            if k in split:
                more = [f"seeds={k}", f"processes={processes}", f"env.num_threads={part_threads}"]
                split_cfg = app_config([*overrides, *more])
                k_fps, per_cycle = ours_in_processes(split_cfg)
                split_fps[k].append(k_fps)
                split_cycle[k].append(per_cycle)
                name = f"seeds={k:<3d} in {processes} processes"
                print(round_line(round_, name, k_fps, per_cycle, round_single), flush=True)
        # The floor in every round, right after the largest pack's fits: a host whose speed
        # drifts between rounds gives each round's share against its own floor.
        if k_max > 1:  # (a single run alone has no pack's copies on pack threads to price)
            floors.append(physics_floor(cfg, k_max, threads))
            print(f"  round {round_}: MuJoCo alone {floors[-1]:8.0f} frames/s", flush=True)
    stock_fps = statistics.median(stock(cfg, parallel)[0] for _ in range(repeats))
    single = statistics.median(fps[seeds[0]])
    frames = cfg.ppo.frames_per_cycle
    print(
        f"{' '.join(overrides)}: {cfg.num_envs} envs x {frames} frames per seed and cycle; "
        f"packs step their physics on {threads} threads; medians of {repeats} rounds"
    )
    print(
        f"  stock TorchRL ({'ParallelEnv' if parallel else 'SerialEnv'}): {stock_fps:8.0f} frames/s"
    )
    print(
        "  seeds  seed-frames/s  x single  x stock  s/cycle  min per 500 cycles per seed  peak GiB"
    )
    rows = [(k, fps[k], cycle[k], f"{peak[k]:8.2f}") for k in seeds]
    where = f"(in {processes} processes of {part_threads} physics thread(s) each; the slowest"
    rows += [(k, split_fps[k], split_cycle[k], f"{where} part's s/cycle)") for k in split]
    for k, k_rounds, cycle_rounds, last in rows:
        k_fps, per_cycle = statistics.median(k_rounds), statistics.median(cycle_rounds)
        minutes = 500 * per_cycle / k / 60
        print(
            f"  {k:5d}  {k_fps:13.0f}  {k_fps / single:8.2f}  {k_fps / stock_fps:7.2f}  "
            f"{per_cycle:7.3f}  {minutes:27.2f}  {last}"
        )
    k, frames_k = k_max, k_max * frames
    packs = [(f"seeds={k}", fps[k], cycle[k])] if k > 1 else []  # (no floor: no pack)
    if k in split:  # the same copies on the same cores: P processes of part_threads each
        packs.append((f"seeds={k} in {processes} processes", split_fps[k], split_cycle[k]))
    if packs:
        print(
            f"  MuJoCo alone (mj_step x {cfg.num_envs * k} copies, same substeps and {threads} "
            f"threads, no IK or TorchRL), once per round: {statistics.median(floors):8.0f} "
            f"frames/s (median; rounds {min(floors):.0f}-{max(floors):.0f})"
        )
        print("  each round's share of its own floor, median over rounds:")
    for name, k_fps, k_cycle in packs:
        per_cycle, whole = floor_shares(frames_k, k_cycle, k_fps, floors)
        print(
            f"  {name} reaches {per_cycle:.2f} of it per training cycle, {whole:.2f} over "
            "whole fits"
        )
    per_cycle = cycle[k][-1]
    print(
        f"  seconds per cycle of seeds={k}, last round ({per_cycle:.3f}; physics summed over threads):"
    )
    for name, seconds in stages[k].items():
        print(f"    {name:<48s} {seconds:6.3f}  ({seconds / per_cycle:4.0%})")


def round_line(round_: int, name: str, fps: float, per_cycle: float, single: float | None) -> str:
    """One fit's line: its seed-frames/s, seconds per cycle and, for a pack, its ratio to
    ``single``, the same round's single run (None: this is the single run)."""
    line = f"  round {round_}: {name} {fps:8.0f} seed-frames/s {per_cycle:8.3f} s/cycle"
    if single is not None:
        line += f" {fps / single:6.2f} x this round's single run"
    return line


def floor_shares(
    pack_frames: int, cycles: list[float], fps: list[float], floors: list[float]
) -> tuple[float, float]:
    """A pack's share of MuJoCo alone, each round against that round's floor: the medians over
    rounds of ``pack_frames / seconds per cycle / floor`` (training cycles; ``pack_frames``
    is all the pack's seeds' frames per cycle) and of ``seed-frames/s / floor`` (whole fits)."""
    if not len(cycles) == len(fps) == len(floors) > 0:
        raise ValueError(f"one value per round, got {len(cycles)}, {len(fps)}, {len(floors)}")
    per_cycle = [pack_frames / c / f for c, f in zip(cycles, floors, strict=True)]
    whole = [x / f for x, f in zip(fps, floors, strict=True)]
    return statistics.median(per_cycle), statistics.median(whole)


def physics_floor(cfg, seeds: int, threads: int) -> float:
    """Frames/s of a pack's copies stepped by MuJoCo alone, one cycle's steps
    (:func:`~torchrl_varcur.envs.pack_physics_floor`)."""
    steps = cfg.ppo.frames_per_cycle // cfg.num_envs
    return pack_physics_floor(
        cfg.env.name.value, num_envs=cfg.num_envs, seeds=seeds, num_threads=threads, steps=steps
    )


def variant_costs(overrides: list[str], variants: list[str], repeats: int) -> None:
    """Median seconds per cycle of each variant over interleaved rounds, and its ratio to the
    first's (the same process: the ratio, not the absolute time, is the measurement)."""
    times = {v: [] for v in variants}
    for _ in range(repeats):
        for variant in variants:
            cfg = app_config([*overrides, f"variant={variant}"])
            times[variant].append(ours(cfg)[2])
    base = statistics.median(times[variants[0]])
    print(f"{' '.join(overrides)}: seconds per cycle, median of {repeats} interleaved rounds")
    for variant, seconds in times.items():
        median = statistics.median(seconds)
        print(f"  {variant:<18s} {median:7.3f} s  {median / base:5.2f} x {variants[0]}")


def stock(cfg, parallel: bool) -> tuple[float, float, float]:
    """Frames/s of the stock pipeline, and its mean seconds per cycle collecting and updating."""
    ppo, n = cfg.ppo, cfg.num_envs
    seeds = copy_seeds(cfg.seed, n)

    def make(seed):
        return lambda: DMControlWrapper(load(cfg.env.name, random=seed))

    makers = [EnvCreator(make(s)) for s in seeds] if parallel else [make(s) for s in seeds]
    base = ParallelEnv(n, makers) if parallel else SerialEnv(n, makers)
    env = TransformedEnv(
        base,
        Compose(
            DoubleToFloat(),
            StepCounter(),
            RewardSum(),
            CatTensors(["observation", "desired_goal"], "policy_input", del_keys=False),
            # TorchRL's running normaliser, configured as its PPO example configures it.
            VecNorm(in_keys=["policy_input"], decay=0.99999, eps=1e-2),
            ClipTransform(in_keys=["policy_input"], low=-10, high=10),
        ),
    )
    in_features = env.observation_spec["policy_input"].shape[-1]
    actor = make_actor(
        ["policy_input"], in_features, env.action_spec, policy=ppo.policy, num_cells=ppo.num_cells
    )
    critic = make_critic(["policy_input"], in_features, num_cells=ppo.num_cells)
    loss = ClipPPOLoss(
        actor,
        critic,
        clip_epsilon=ppo.clip_epsilon,
        entropy_bonus=False,
        critic_coeff=0.5 * ppo.critic_coeff,
        loss_critic_type="l2",
        clip_value=ppo.clip_value,
    )
    gae = GAE(gamma=ppo.gamma, lmbda=ppo.lmbda, value_network=critic, average_gae=True)
    optim = torch.optim.Adam(loss.parameters(), lr=ppo.lr, eps=ppo.adam_eps)
    collector = Collector(
        env,
        actor,
        frames_per_batch=ppo.frames_per_cycle,
        total_frames=ppo.frames_per_cycle * cfg.cycles,
        reset_at_each_iter=ppo.reset_per_cycle,
        auto_register_policy_transforms=False,
    )
    buffer = ReplayBuffer(
        storage=LazyTensorStorage(ppo.frames_per_cycle),
        sampler=SamplerWithoutReplacement(),
        batch_size=ppo.minibatch_size,
    )
    start = time.perf_counter()
    frames, collect, update = 0, 0.0, 0.0
    tick = time.perf_counter()
    for data in collector:
        collect += time.perf_counter() - tick
        tick = time.perf_counter()
        frames += data.numel()
        with torch.no_grad():
            gae(data)
        buffer.extend(data.reshape(-1))
        for _ in range(ppo.epochs):
            for batch in buffer:
                out = loss(batch)
                total = out["loss_objective"] + out["loss_critic"]
                optim.zero_grad()
                total.backward()
                optim.step()
        update += time.perf_counter() - tick
        tick = time.perf_counter()
    elapsed = time.perf_counter() - start
    collector.shutdown()  # closes the env too
    return frames / elapsed, collect / cfg.cycles, update / cfg.cycles


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__)
    parser.add_argument("--ppo", default="angorapy", choices=["angorapy", "fast"])
    parser.add_argument("--env", default="panda_reach")
    parser.add_argument("--cycles", type=int, default=3)
    parser.add_argument(
        "--parallel",
        action="store_true",
        help="stock pipeline on ParallelEnv (2 workers' processes)",
    )
    parser.add_argument("--variants", help="comma-separated: price each variant's signal")
    parser.add_argument("--repeats", type=int, default=3)
    parser.add_argument(
        "--seeds",
        help="comma-separated pack sizes ascending from 1 (the single run), e.g. 1,4,8,16",
    )
    parser.add_argument(
        "--pack-threads",
        type=int,
        default=2,
        help="env.num_threads of a pack (K x N copies per step pay for a second thread; the "
        "single run keeps its default, 1, its fastest at 12 copies)",
    )
    parser.add_argument(
        "--processes",
        type=int,
        default=1,
        help="with --seeds: also each pack of K >= 2P seeds split over P processes",
    )
    parser.add_argument(
        "--part-threads",
        type=int,
        default=1,
        help="env.num_threads of each part of a split pack (P x this = the cores)",
    )
    args = parser.parse_args()
    if args.repeats < 1:
        parser.error(f"--repeats: at least 1 round, got {args.repeats}")
    register_configs()  # the schema and the variant / form tables, for compose()
    torch.set_num_threads(1)
    overrides = [
        f"ppo={args.ppo}",
        f"env={args.env}",
        f"cycles={args.cycles}",
        "progress=false",
        "logger=none",
    ]
    overrides += [f"eval_every={args.cycles}", f"checkpoint_every={args.cycles}"]
    if args.seeds:
        try:
            sizes = [int(k) for k in args.seeds.split(",")]
        except ValueError:
            sizes = []
        if not sizes or sizes[0] != 1 or sizes != sorted(set(sizes)):
            parser.error(f"--seeds: ascending pack sizes from 1 (the single run), got {args.seeds}")
        pack_costs(
            overrides,
            sizes,
            args.parallel,
            args.pack_threads,
            args.repeats,
            args.processes,
            args.part_threads,
        )
        return
    if args.variants:
        variant_costs(overrides, args.variants.split(","), args.repeats)
        return
    cfg = app_config(overrides)
    ours_fps, stages, ours_cycle = ours(cfg)
    stock_fps, stock_collect, stock_update = stock(cfg, args.parallel)
    frames = cfg.ppo.frames_per_cycle
    print(
        f"ppo={args.ppo} env={args.env}: {cfg.num_envs} envs, {frames} frames per cycle, {args.cycles} cycles"
    )
    print(f"  ours (VarianceTrainer, batched)             {ours_fps:8.0f} frames/s")
    label = "ParallelEnv" if args.parallel else "SerialEnv"
    print(f"  stock TorchRL (DMControlWrapper + {label:<11s}) {stock_fps:8.0f} frames/s")
    print(f"  ratio ours / stock: {ours_fps / stock_fps:.1f} x")
    print(f"  seconds per cycle, ours {ours_cycle:.3f}:")
    for name, seconds in stages.items():
        print(f"    {name:<48s} {seconds:6.3f}  ({seconds / ours_cycle:4.0%})")
    print(f"  seconds per cycle, stock: collect {stock_collect:.3f}, update {stock_update:.3f}")
    if args.ppo == "angorapy":
        minutes = 500 * ours_cycle / 60
        print(
            f"  thesis-length run (500 cycles x {frames} frames) at this per-cycle time: {minutes:.1f} min"
            " (evaluations, checkpoints and set-up not included)"
        )


if __name__ == "__main__":
    main()
