"""The thesis code's own choices, offered where they are its behaviour (ppo=angorapy, thesis_as_run)."""

import math

import pytest
import torch
from tensordict import TensorDict
from torchrl.envs import ExplorationType, set_exploration_type
from torchrl.modules import MLP, ValueOperator
from torchrl.objectives.value import GAE

from tests.test_trainer import make_cfg
from torchrl_varcur.modules import make_actor
from torchrl_varcur.objectives import WithVarianceSignal
from torchrl_varcur.records.metrics import read_metrics
from torchrl_varcur.trainers import VarianceTrainer
from torchrl_varcur.trainers.env_factory import POLICY_INPUT
from torchrl_varcur.variance import PooledVarianceEstimator, make_variance_network


def test_per_worker_advantage_z_scoring_against_a_row_by_row_reference():
    critic = ValueOperator(MLP(3, 1, num_cells=[8]), in_keys=["observation"])
    g = torch.Generator().manual_seed(0)
    done = torch.rand(4, 30, 1, generator=g) < 0.1
    td = TensorDict(
        {
            "observation": torch.randn(4, 30, 3, generator=g),
            "next": {
                "observation": torch.randn(4, 30, 3, generator=g),
                "reward": torch.randn(4, 30, 1, generator=g) * torch.arange(1, 5)[:, None, None],
                "done": done,
                "terminated": done,
            },
        },
        [4, 30],
    )
    gae = GAE(gamma=0.99, lmbda=0.95, value_network=critic, average_gae=False)
    raw = gae(td.clone())["advantage"]
    out = WithVarianceSignal(
        GAE(gamma=0.99, lmbda=0.95, value_network=critic, average_gae=False),
        standardize_exclude_dims=(0,),
    )(td.clone())["advantage"]
    for worker in range(4):
        row = raw[worker]
        torch.testing.assert_close(out[worker], (row - row.mean()) / row.std())
    with pytest.raises(ValueError, match="average_gae=False"):
        WithVarianceSignal(
            GAE(gamma=0.99, lmbda=0.95, value_network=critic, average_gae=True),
            standardize_exclude_dims=(0,),
        )


@pytest.mark.parametrize("gain", [0.01, 1.0])
def test_policy_head_gain(gain):
    from torchrl.data import Bounded

    actor = make_actor(["x"], 10, Bounded(-1.0, 1.0, (3,)), out_gain=gain)
    last = [m for m in actor.modules() if isinstance(m, torch.nn.Linear)][-1]
    # Orthogonal rows scaled by the gain: W W^T = gain^2 I.
    torch.testing.assert_close(
        last.weight @ last.weight.T, gain**2 * torch.eye(6), atol=1e-5, rtol=0
    )


def test_evaluation_acts_with_the_mode_when_asked(tmp_path):
    trainer = VarianceTrainer(make_cfg("ppo.eval_action=mode"), tmp_path)
    td = trainer.evaluation_rollout(trainer.eval_env)
    with torch.no_grad(), set_exploration_type(ExplorationType.RANDOM):
        params = trainer.actor.get_dist_params(td.select(POLICY_INPUT).clone())
    dist = trainer.actor.build_dist_from_params(params)
    torch.testing.assert_close(td["action"], dist.mode)
    assert not torch.allclose(td["action"], dist.mean, atol=1e-4)


def test_clipped_half_squared_error_network_loss_by_hand():
    net = make_variance_network(["observation"], 3)
    estimator = PooledVarianceEstimator(net, network_loss="clipped_half_mse")
    g = torch.Generator().manual_seed(0)
    td = TensorDict(
        {
            "observation": torch.randn(6, 3, generator=g),
            "variance_target": torch.rand(6, 1, generator=g) * 3,
            "count_target": 1 + torch.rand(6, 1, generator=g) * 20,
            "var_pred_rollout": torch.rand(6, 1, generator=g),
            "count_pred_rollout": 1 + torch.rand(6, 1, generator=g) * 20,
        },
        [6],
    )
    var, count = estimator.predict(td)
    expected = 0
    for pred, old, target in (
        (var, td["var_pred_rollout"], td["variance_target"]),
        (count, td["count_pred_rollout"], td["count_target"]),
    ):
        clipped = old + torch.clamp(pred - old, -0.2, 0.2)
        expected = expected + 0.5 * torch.maximum((pred - target) ** 2, (clipped - target) ** 2)
    torch.testing.assert_close(estimator.network_loss(td), expected)
    assert "var_pred_rollout" in estimator.out_keys


def test_the_angorapy_preset_runs_with_the_thesis_code_s_choices(tmp_path):
    # Small sizes, the preset's machinery: per-step normalisation with raw resets,
    # per-worker advantages, gain-1 Beta head, mode evaluation.
    trainer = VarianceTrainer(make_cfg("ppo=angorapy", "cycles=2", "num_envs=4"), tmp_path)
    ppo = trainer.cfg.ppo
    assert ppo.obs_norm_every_step and ppo.obs_norm_raw_reset and ppo.eval_action == "mode"
    assert trainer.loss.value_estimator.standardize_exclude_dims == (0,)
    summary = trainer.fit()
    assert math.isfinite(summary["best_reward"])
    assert len(read_metrics(tmp_path / "metrics.csv")) == 2
