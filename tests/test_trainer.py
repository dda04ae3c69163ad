"""The training app: files, determinism, kill-and-resume, divergence, config errors."""

import copy
import csv
import functools
import io
import json
import math
import pathlib
import signal
import sys
import time

import pytest
import torch
from hydra import compose, initialize_config_dir

from torchrl_varcur.objectives import VARIANTS
from torchrl_varcur.records.files import load_checkpoint
from torchrl_varcur.records.metrics import TIMING_COLUMNS, MetricsTable, read_metrics
from torchrl_varcur.trainers import ConfigError, NonFiniteError, VarianceTrainer

from . import scripts

ROOT = pathlib.Path(__file__).resolve().parents[1]
SMALL = [
    "cycles=2",
    "num_envs=4",
    "ppo.frames_per_cycle=256",
    "ppo.minibatch_size=64",
    "ppo.epochs=1",
    "eval_every=1",
    "eval_episodes=4",
    "checkpoint_every=1",
    "progress=false",
]


def make_cfg(*overrides):
    """The app's config for ``SMALL`` and ``overrides``, as Hydra composes it: composed once per
    test process for each list (0.3 s a compose), a copy each call (a test may change its own)."""
    return copy.deepcopy(_composed(tuple(overrides)))


@functools.cache
def _composed(overrides: tuple[str, ...]):
    with initialize_config_dir(config_dir=str(ROOT / "conf"), version_base="1.3"):
        return compose("config", overrides=[*SMALL, *overrides])


def comparable(rows):
    return [
        {k: v for k, v in r.items() if k not in TIMING_COLUMNS and not k.startswith("time_")}
        for r in rows
    ]


#: What differs between two attempts at the same numbers: the clock and the attempts' provenance.
ATTEMPT_KEYS = ("wall_time", "fps", "provenance")


def same_summary(a: dict, b: dict) -> None:
    """Two summaries agree on everything but :data:`ATTEMPT_KEYS`."""
    assert {k: v for k, v in a.items() if k not in ATTEMPT_KEYS} == {
        k: v for k, v in b.items() if k not in ATTEMPT_KEYS
    }


def same_numbers(a, b):
    assert a.keys() == b.keys()
    for k in a:
        x, y = a[k], b[k]
        assert (x == y) or (isinstance(x, float) and math.isnan(x) and math.isnan(y)), (k, x, y)


def kill_when_written(cmd, path, cwd) -> None:
    """Run ``cmd`` (:func:`scripts.started`: forked where it can be) and SIGKILL it as soon
    as ``path`` exists (it must not finish first)."""
    with scripts.started(cmd, cwd=cwd) as proc:
        deadline = time.time() + 120
        while not path.exists() and proc.poll() is None and time.time() < deadline:
            time.sleep(0.02)
        proc.kill()
        proc.wait()
    assert proc.returncode == -signal.SIGKILL, "the run finished before it could be killed"


def test_the_learning_curve_leaves_the_callers_matplotlib_as_it_was(tmp_path, monkeypatch):
    # A library call draws its own Figure: the caller's backend (a notebook's, say) stays,
    # and the PNG is 7 x 4 inches at 90 dpi.
    import matplotlib
    from PIL import Image

    from torchrl_varcur.records.metrics import plot_learning_curve

    monkeypatch.setitem(matplotlib.rcParams, "backend", "pdf")
    rows = [{"frames": 256 * i, "cycle_reward": -i, "eval_success": 0.5} for i in range(3)]
    plot_learning_curve(rows, tmp_path / "curve.png", "a title")
    assert matplotlib.get_backend() == "pdf"
    assert Image.open(tmp_path / "curve.png").size == (630, 360)


@pytest.mark.parametrize("variant", sorted(VARIANTS))
def test_two_cycles_of_every_variant_write_the_run_files(variant, tmp_path):
    summary = VarianceTrainer(make_cfg(f"variant={variant}"), tmp_path).fit()
    for name in (
        "config.yaml",
        "metrics.csv",
        "summary.json",
        "learning_curve.png",
        "checkpoints/last.pt",
    ):
        assert (tmp_path / name).is_file(), name
    assert any((tmp_path / "logs").rglob("*.csv"))  # TorchRL's CSVLogger
    rows = read_metrics(tmp_path / "metrics.csv")
    assert [r["cycle"] for r in rows] == [0, 1] and rows[-1]["frames"] == 512
    for key in (
        "cycle_reward",
        "loss_objective",
        "loss_critic",
        "loss_variance",
        "eval_return",
        "eval_success",
    ):
        assert math.isfinite(rows[-1][key]), key
    if VARIANTS[variant].signal is not None:
        assert math.isfinite(rows[-1]["variance_bonus_mean"])
    on_disk = json.loads((tmp_path / "summary.json").read_text())
    assert on_disk == json.loads(json.dumps(summary))
    assert on_disk["complete"] and on_disk["variant"] == variant and on_disk["seed"] == 0
    assert set(on_disk["versions"]) >= {"torch", "torchrl", "mujoco"}
    # best_iteration is the 0-based cycle of the best cycle reward, ties to the later one.
    rewards = [r["cycle_reward"] for r in rows]
    assert on_disk["best_reward"] == max(rewards)
    assert on_disk["best_iteration"] == max(i for i, r in enumerate(rewards) if r == max(rewards))


@pytest.mark.parametrize(
    "overrides", [("variant=ev", "form.placement=reward"), ("variant=evad", "form=thesis_as_run")]
)
def test_other_placements_train_through_the_selected_minibatch_keys(overrides, tmp_path):
    # The trainer indexes only loss.in_keys: the shaped reward's extrinsic copy
    # (placement=reward) and the as-run network loss's inputs must be among them.
    VarianceTrainer(make_cfg(*overrides), tmp_path).fit()

    last = read_metrics(tmp_path / "metrics.csv")[-1]
    for key in ("loss_objective", "loss_critic", "loss_variance_net", "variance_bonus_mean"):
        assert math.isfinite(last[key]), key


def test_metrics_table_writes_the_union_of_columns_like_csv_dictwriter(tmp_path):

    rows = [
        {"cycle": 0, "reward": -1.5},
        {"cycle": 1, "reward": 0.1 + 0.2},
        {"cycle": 2, "reward": -0.5, "eval_success": 0.25},  # a column appears
        {"cycle": 3, "reward": math.nan},
    ]
    table = MetricsTable(rows[:1])
    for row in rows[1:]:
        table.append(row)
    buf = io.StringIO()
    writer = csv.DictWriter(
        buf, ["cycle", "reward", "eval_success"], restval="", lineterminator="\n"
    )
    writer.writeheader()
    writer.writerows(
        {k: repr(v) if isinstance(v, float) else v for k, v in r.items()} for r in rows
    )
    assert table.to_csv() == buf.getvalue()
    table.write(tmp_path / "m.csv")
    back = read_metrics(tmp_path / "m.csv")
    assert back[1]["reward"] == 0.1 + 0.2 and math.isnan(back[0]["eval_success"])
    assert MetricsTable(back).to_csv().splitlines()[0] == "cycle,reward,eval_success"


def test_same_seed_gives_identical_metrics(tmp_path):

    runs = [
        VarianceTrainer(make_cfg("variant=evad", f"seed={s}"), tmp_path / f"r{i}")
        for i, s in enumerate((3, 3, 4))
    ]
    for t in runs:
        t.fit()
    rows = [comparable(read_metrics(tmp_path / f"r{i}" / "metrics.csv")) for i in range(3)]
    for a, b in zip(rows[0], rows[1], strict=True):
        same_numbers(a, b)
    assert rows[0] != rows[2]
    for p, q in zip(runs[0].loss.parameters(), runs[1].loss.parameters(), strict=True):
        assert torch.equal(p, q)


def test_kill_and_resume_equals_uninterrupted(tmp_path):

    overrides = ["variant=noise", "cycles=6", "ppo.frames_per_cycle=1024", "eval_every=2"]
    reference = VarianceTrainer(make_cfg(*overrides), tmp_path / "ref")
    ref_summary = reference.fit()

    run_dir = tmp_path / "killed"
    cmd = [
        sys.executable,
        str(ROOT / "examples" / "train.py"),
        *SMALL,
        *overrides,
        f"hydra.run.dir={run_dir}",
    ]
    ckpt = run_dir / "checkpoints" / "last.pt"
    kill_when_written(cmd, ckpt, cwd=tmp_path)
    killed_at = load_checkpoint(ckpt)["cycle"]
    assert 1 <= killed_at < 6 and not (run_dir / "summary.json").exists()

    resumed = VarianceTrainer(make_cfg(*overrides, "resume=true"), run_dir)
    summary = resumed.fit()
    same_summary(summary, ref_summary)
    for a, b in zip(
        comparable(read_metrics(run_dir / "metrics.csv")),
        comparable(reference.metrics.rows),
        strict=True,
    ):
        same_numbers(a, b)
    for p, q in zip(reference.loss.parameters(), resumed.loss.parameters(), strict=True):
        assert torch.equal(p, q)


def test_forced_nan_loss_stops_cleanly(tmp_path):
    trainer = VarianceTrainer(make_cfg("variant=tv", "cycles=4"), tmp_path)
    forward = trainer.loss.forward

    def poisoned(td):
        out = forward(td)
        if trainer.cycle == 2:
            out["loss_critic"] = out["loss_critic"] * float("nan")
        return out

    trainer.loss.forward = poisoned
    with pytest.raises(NonFiniteError, match=r"cycle 2: non-finite loss term 'loss_critic'"):
        trainer.fit()
    assert len(read_metrics(tmp_path / "metrics.csv")) == 2
    state = load_checkpoint(tmp_path / "checkpoints" / "last.pt")
    assert state["cycle"] == 2
    assert all(torch.isfinite(v).all() for v in state["loss"].values() if v.is_floating_point())
    summary = json.loads((tmp_path / "summary.json").read_text())  # says it stopped, and why
    assert summary["complete"] is False and summary["cycle"] == 2
    assert "cycle 2: non-finite loss term 'loss_critic'" in summary["stopped"]


def test_non_finite_observation_names_the_entry(tmp_path):
    trainer = VarianceTrainer(make_cfg("variant=original"), tmp_path)
    base = trainer.env.base_env
    observe = base._observe

    def broken():
        obs = observe()
        obs["desired_goal"] = obs["desired_goal"] * float("nan")
        return obs

    base._observe = broken
    with pytest.raises(NonFiniteError, match="cycle 0: non-finite rollout entry"):
        trainer.fit()


@pytest.mark.parametrize(
    ("override", "message"),
    [
        ("ppo.frames_per_cycle=320 num_envs=6", "divisible by num_envs"),
        ("ppo.frames_per_cycle=128", "shorter than an episode"),
        ("variant.variance_coeff=-0.1", "variant.variance_coeff must be >= 0"),
        ("ppo.critic_coeff=-1", "ppo.critic_coeff must be >= 0"),
        ("ppo.minibatch_size=4096", "must be a multiple of ppo.minibatch_size"),
        ("ppo.minibatch_size=96", "would hold 64 samples"),  # 256 = 2 x 96 + 64
        ("cycles=0", "cycles must be an integer >= 1"),
        ("ppo.lr=0", "ppo.lr must be > 0"),
        ("form.placement=reward variant=evad", "cannot divide by the advantage"),
        ("variant=original variant.division=signed", "no signal to divide"),
        ("env.num_threads=0", "env.num_threads must be an integer >= 1"),
        ("ppo.num_cells=[]", "ppo.num_cells must be a non-empty list"),
        ("+cylces=2", "unknown config key cylces"),
        ("env.delta=0.2", "key of the decoy tasks"),
        ("env=panda_reach_decoy env.goal_distance=[0.3,0.2]", "goal_distance must be"),
        ("env=panda_reach_decoy env.decoy_distance=[0.1]", "must be \\[low, high\\]"),
        ("env=panda_reach_decoy env.goal_distance=[0.5,0.6]", "inside the workspace"),
        ("env=panda_reach_decoy_sparse env.delta=0.1", "not used by PandaReachDecoy"),
        ("variant=tdv form=thesis_as_run", "never ran"),
        ("variant=rnd variant.variance_coeff=0.1", "c_int"),
    ],
)
def test_bad_configs_fail_before_any_env_is_built(override, message, tmp_path, monkeypatch):
    # (Unknown choices of typed fields fail earlier still, as Hydra composes: test_conf.py.)
    import torchrl_varcur.trainers.engines as ppo_module

    def forbidden(*args, **kwargs):
        raise AssertionError("an env was built before the config was validated")

    monkeypatch.setattr(ppo_module, "make_transformed_env", forbidden)
    with pytest.raises(ConfigError, match=message):
        VarianceTrainer(make_cfg(*override.split()), tmp_path)


def test_unknown_group_choice_lists_the_options(tmp_path):

    out = scripts.run(
        [
            sys.executable,
            str(ROOT / "examples" / "train.py"),
            "variant=curious",
            f"hydra.run.dir={tmp_path}",
        ],
        capture_output=True,
        text=True,
    )
    assert out.returncode != 0
    assert "Available options" in out.stderr and "evad" in out.stderr


def test_existing_checkpoint_is_not_overwritten(tmp_path):
    VarianceTrainer(make_cfg(), tmp_path).fit()
    with pytest.raises(ConfigError, match="resume=true"):
        VarianceTrainer(make_cfg(), tmp_path)


def test_resume_of_a_complete_run_trains_nothing_more(tmp_path):
    VarianceTrainer(make_cfg(), tmp_path).fit()
    before = (tmp_path / "metrics.csv").read_text()
    trainer = VarianceTrainer(make_cfg("resume=true"), tmp_path)
    trainer.fit()
    assert (tmp_path / "metrics.csv").read_text() == before


def test_evaluate_checkpoint_reports_intervals_and_writes_a_video(tmp_path):
    from torchrl_varcur.trainers.evaluation import evaluate_checkpoint

    VarianceTrainer(make_cfg(), tmp_path).fit()
    result = evaluate_checkpoint(
        tmp_path / "checkpoints" / "last.pt", episodes=6, video=tmp_path / "ep.gif"
    )
    low, high = result["return_ci"]
    assert low <= result["return_mean"] <= high
    s_low, s_high = result["success_ci"]
    assert 0 <= s_low <= result["success_rate"] <= s_high <= 1
    assert (tmp_path / "ep.gif").stat().st_size > 0
    # Deterministic policy, same seed: the same numbers again.
    again = evaluate_checkpoint(tmp_path / "checkpoints" / "last.pt", episodes=6)
    assert again["return_mean"] == result["return_mean"]


def test_tensorboard_logger_writes_events(tmp_path):
    pytest.importorskip("tensorboard")
    VarianceTrainer(make_cfg("logger=tensorboard"), tmp_path).fit()
    assert any((tmp_path / "logs").rglob("events.out.tfevents.*"))


def test_slurm_launcher_config_composes_with_our_defaults():
    with initialize_config_dir(config_dir=str(ROOT / "conf"), version_base="1.3"):
        cfg = compose("config", overrides=["hydra/launcher=slurm"], return_hydra_config=True)
    launcher = cfg.hydra.launcher
    assert launcher._target_.endswith("SlurmLauncher")
    assert (launcher.cpus_per_task, launcher.mem_gb, launcher.array_parallelism) == (2, 4, 64)


def test_wandb_offline_logger_stays_in_the_run_dir(tmp_path, monkeypatch):
    pytest.importorskip("wandb")
    for var in ("WANDB_CACHE_DIR", "WANDB_CONFIG_DIR", "WANDB_DATA_DIR"):
        monkeypatch.delenv(var, raising=False)
    monkeypatch.setenv("WANDB_SILENT", "true")
    monkeypatch.setenv("HOME", str(tmp_path / "home"))
    VarianceTrainer(make_cfg("logger=wandb"), tmp_path / "run").fit()
    assert any((tmp_path / "run" / "logs").rglob("*.wandb"))
    home = tmp_path / "home"
    assert not any("wandb" in str(p.relative_to(home)) for p in home.rglob("*"))


def test_the_record_says_what_the_run_computed(tmp_path):
    # as-run evad computes signed_batch_mean: the record says so, not just "signed".
    from omegaconf import OmegaConf

    VarianceTrainer(make_cfg("variant=evad", "form=thesis_as_run"), tmp_path).fit()
    record = OmegaConf.load(tmp_path / "config.yaml")
    assert record.variant.division == "signed"  # what was asked
    assert record.realised.division == "signed_batch_mean"  # what ran
    summary = json.loads((tmp_path / "summary.json").read_text())
    assert summary["realised"]["division"] == "signed_batch_mean"
    assert summary["realised"]["placement"] == "objective" and summary["form"] == "thesis_as_run"


@pytest.mark.parametrize(
    "overrides",
    [("variant=rnd",), ("variant=tdvad", "form.bonus_norm=running_std")],
    ids=["rnd", "tdvad-bonus_norm"],
)
def test_field_baselines_resume_exactly(overrides, tmp_path):
    # RND's running statistics live in the env transform, bonus_norm's in the loss's value
    # estimator: both travel in the checkpoint, so an interrupted run resumes exactly.
    cfg = make_cfg(*overrides, "cycles=4")
    reference = VarianceTrainer(cfg, tmp_path / "ref")
    reference.fit()
    cut = VarianceTrainer(cfg, tmp_path / "cut")
    estimate = cut.estimate

    def crash_at_cycle_2(rollout):
        if cut.cycle == 2:
            raise RuntimeError("interrupted")
        return estimate(rollout)

    cut.estimate = crash_at_cycle_2
    with pytest.raises(RuntimeError, match="interrupted"):
        cut.fit()
    state = load_checkpoint(tmp_path / "cut" / "checkpoints" / "last.pt")
    assert state["cycle"] == 2
    if "variant=rnd" in overrides:
        counts = [v for k, v in state["env_transform"].items() if k.endswith("_reward_rms.count")]
        assert counts and counts[0] > 1  # the statistics were updated during collection
    else:
        assert state["loss"]["_value_estimator.bonus_rms.count"] > 1
    resumed = VarianceTrainer(make_cfg(*overrides, "cycles=4", "resume=true"), tmp_path / "cut")
    resumed.fit()
    for a, b in zip(
        comparable(read_metrics(tmp_path / "cut" / "metrics.csv")),
        comparable(reference.metrics.rows),
        strict=True,
    ):
        same_numbers(a, b)
    for p, q in zip(reference.loss.parameters(), resumed.loss.parameters(), strict=True):
        assert torch.equal(p, q)
    assert math.isfinite(reference.metrics.rows[-1]["loss_variance_net"])


@pytest.mark.parametrize(
    ("env", "keys"),
    [
        ("panda_reach_decoy", ["cycle_success", "cycle_trapped", "eval_trapped"]),
        ("panda_push", ["cycle_success", "touch_rate", "cube_moved", "eval_touch_rate"]),
    ],
)
def test_task_outcomes_reach_metrics_summary_and_logger(env, keys, tmp_path):
    summary = VarianceTrainer(make_cfg(f"env={env}"), tmp_path).fit()
    last = read_metrics(tmp_path / "metrics.csv")[-1]
    for key in keys:
        assert math.isfinite(last[key]), key
        assert 0 <= last[key] <= 1 or key.endswith("cube_moved"), key
        assert any((tmp_path / "logs").rglob(f"{key}.csv")), key  # TorchRL's CSVLogger
    eval_keys = [k for k in keys if k.startswith("eval_")]
    for key in ["eval_return", "eval_success", *eval_keys]:
        assert summary[f"final_{key}"] == last[key], key
    if env == "panda_push":
        assert math.isfinite(summary["final_eval_cube_moved"])
