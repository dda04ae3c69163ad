"""The Panda suite: specs, parity between the dm_control and batched envs, task semantics."""

import pickle

import numpy as np
import pytest
import torch
from dm_control import mjcf
from torchrl.envs import DMControlWrapper
from torchrl.envs.utils import check_env_specs

from torchrl_varcur.envs import EPISODE_STEPS, TASKS, PandaBatchEnv, copy_seeds, load, make_env
from torchrl_varcur.envs.panda_model import JOINT_RANGES
from torchrl_varcur.envs.scripted import scripted_policy
from torchrl_varcur.envs.suite import N_SUB_STEPS
from torchrl_varcur.envs.tasks import (
    DECOY_DELTA,
    DECOY_WORKSPACE,
    START_TCP,
    PandaReachDecoy,
)

NAMES = sorted(TASKS)
DECOYS = ["PandaReachDecoyDense", "PandaReachDecoy"]


def flags(name):
    return {"Push": {"success", "touching"}, "Decoy": {"success", "trapped"}}.get(
        next((k for k in ("Push", "Decoy") if k in name), None), {"success"}
    )


@pytest.mark.parametrize("name", NAMES)
def test_dm_control_env_passes_torchrl_specs(name):
    env = DMControlWrapper(load(name, random=0))
    check_env_specs(env, seed=0)
    assert set(env.observation_spec.keys()) == {
        "observation",
        "achieved_goal",
        "desired_goal",
        *flags(name),
    }


@pytest.mark.parametrize("name", NAMES)
def test_batched_env_passes_torchrl_specs(name):
    env = make_env(name, num_envs=3, seed=0)
    check_env_specs(env, seed=0)
    obs_dim = 18 if "Push" in name else 9 if "Decoy" in name else 6
    assert env.observation_spec["observation"].shape == (3, obs_dim)
    assert {"success", "trapped", "touching"} & set(env.observation_spec.keys()) == flags(name)


def _random_actions(steps, n, seed=0):
    # Wider than [-1, 1] on purpose: both envs must clip alike.
    return np.random.default_rng(seed).uniform(-1.3, 1.3, size=(steps, n, 3))


@pytest.mark.parametrize("name", ["PandaReachDense", "PandaPushDense", "PandaPush", *DECOYS])
def test_batched_env_matches_dm_control_env(name):
    n, seed = 3, 11
    batched = make_env(name, num_envs=n, seed=seed)
    singles = [load(name, random=s) for s in copy_seeds(seed, n)]
    td = batched.reset()
    first = [env.reset().observation for env in singles]
    for key in ("observation", "desired_goal"):
        np.testing.assert_allclose(td[key].numpy(), np.stack([o[key] for o in first]), atol=1e-6)
    for action in _random_actions(EPISODE_STEPS, n):
        td["action"] = torch.as_tensor(action, dtype=torch.float32)
        td = batched.step(td)["next"]
        # The batched env casts actions to float32; feed the dm_control env the same numbers.
        steps = [env.step(a.astype(np.float32)) for env, a in zip(singles, action, strict=True)]
        np.testing.assert_allclose(
            td["observation"].numpy(),
            np.stack([s.observation["observation"] for s in steps]),
            atol=1e-5,
        )
        np.testing.assert_allclose(td["reward"].numpy()[:, 0], [s.reward for s in steps], atol=1e-6)
        for flag in flags(name):
            np.testing.assert_array_equal(
                td[flag].numpy()[:, 0], [s.observation[flag][0] for s in steps]
            )
    assert all(s.last() for s in steps)


@pytest.mark.parametrize("name", [n for n in NAMES if n not in DECOYS])
def test_reward_is_minus_distance_from_mujoco_state(name):
    env = make_env(name, num_envs=4, seed=3)
    td = env.rollout(10, policy=lambda td: td.set("action", env.action_spec.rand()))
    physics = env.physics
    goal = np.stack([p.data.mocap_pos[0] for p in physics])
    if "Push" in name:
        achieved = np.stack([p.named.data.xpos["cube"] for p in physics])
    else:
        achieved = np.stack([p.named.data.site_xpos["panda/tcp"] for p in physics])
    distance = np.sqrt(((achieved - goal) ** 2).sum(axis=1))
    reward = td["next", "reward"][:, -1, 0].numpy()
    expected = -distance if name.endswith("Dense") else -(distance > 0.05).astype(float)
    np.testing.assert_allclose(reward, expected, atol=1e-6)
    np.testing.assert_array_equal(td["next", "success"][:, -1, 0].numpy(), distance < 0.05)


def test_scripted_reach_succeeds():
    n = 100
    env = make_env("PandaReachDense", num_envs=n, seed=0)
    policy = scripted_policy("PandaReachDense", n)
    td = env.rollout(EPISODE_STEPS, policy=policy, break_when_any_done=False)
    success = td["next", "success"][:, -1, 0].float().mean().item()
    assert success > 0.95, success
    # A goal range worth reaching: the episodes start far from their goals.
    assert (-td["next", "reward"][:, 0, 0] > 0.05).float().mean() > 0.5


def test_scripted_pusher_moves_cube_toward_goal():
    n = 20
    env = make_env("PandaPushDense", num_envs=n, seed=1)
    policy = scripted_policy("PandaPushDense", n)
    td = env.rollout(EPISODE_STEPS, policy=policy, break_when_any_done=False)
    start = torch.linalg.norm(td["achieved_goal"][:, 0] - td["desired_goal"][:, 0], dim=-1)
    end = torch.linalg.norm(td["next", "achieved_goal"][:, -1] - td["desired_goal"][:, 0], dim=-1)
    assert (end < start).float().mean() >= 0.9
    assert (start - end).mean() > 0.05


def test_cube_moves_only_by_contact():
    env = make_env("PandaPushDense", num_envs=4, seed=2)
    td = env.rollout(EPISODE_STEPS, policy=lambda td: td.set("action", torch.zeros(4, 3)))
    cube = td["next", "observation"][..., 6:9]
    # The hand stays 18 cm above the table: the cube must not have moved at all.
    torch.testing.assert_close(cube, cube[:, :1].expand_as(cube), atol=1e-4, rtol=0)


def test_arm_moves_through_its_joints():
    env = make_env("PandaReachDense", num_envs=8, seed=4)
    tcp = []
    qpos = []
    td = env.reset()
    for action in _random_actions(EPISODE_STEPS, 8, seed=4):
        td["action"] = torch.as_tensor(action, dtype=torch.float32)
        td = env.step(td)["next"]
        tcp.append(td["observation"][:, :3].numpy())
        qpos.append(np.stack([p.data.qpos[:7].copy() for p in env.physics]))
    tcp, qpos = np.stack(tcp), np.stack(qpos)
    # No teleporting: at most ~5 cm commanded per 40 ms step, plus servo overshoot.
    assert np.linalg.norm(np.diff(tcp, axis=0), axis=-1).max() < 0.08
    assert (qpos >= JOINT_RANGES[:, 0] - 1e-3).all() and (qpos <= JOINT_RANGES[:, 1] + 1e-3).all()
    assert np.abs(np.diff(qpos, axis=0)).max() > 0.01


def test_episodes_truncate_at_exactly_50_steps():
    env = make_env("PandaReachDense", num_envs=2, seed=0)
    td = env.rollout(2 * EPISODE_STEPS, break_when_any_done=False)
    done = td["next", "done"][..., 0]
    assert done[:, EPISODE_STEPS - 1].all() and done[:, 2 * EPISODE_STEPS - 1].all()
    assert done.sum().item() == 4
    assert not td["next", "terminated"].any()
    torch.testing.assert_close(td["next", "truncated"], td["next", "done"])
    wrapped = DMControlWrapper(load("PandaReachDense", random=0))
    td = wrapped.rollout(3 * EPISODE_STEPS)
    assert td.shape[-1] == EPISODE_STEPS and td["next", "truncated"][-1].item()
    assert not td["next", "terminated"].any()


def test_same_seed_same_trajectory():
    def run(seed):
        env = make_env("PandaPushDense", num_envs=3, seed=seed)
        torch.manual_seed(0)
        return env.rollout(20, policy=lambda td: td.set("action", env.action_spec.rand()))

    a, b, c = run(5), run(5), run(6)
    torch.testing.assert_close(a, b, rtol=0, atol=0)
    assert not torch.equal(a["desired_goal"], c["desired_goal"])


def test_set_seed_is_per_copy():
    env = make_env("PandaReachDense", num_envs=3, seed=0)
    goals = env.reset()["desired_goal"]
    assert len({tuple(g.tolist()) for g in goals}) == 3


def test_out_of_range_actions_are_clipped():
    env_a = make_env("PandaReachDense", num_envs=2, seed=0)
    env_b = make_env("PandaReachDense", num_envs=2, seed=0)
    td_a, td_b = env_a.reset(), env_b.reset()
    td_a["action"] = torch.tensor([[5.0, -7.0, 1.0], [0.5, 3.0, -2.0]])
    td_b["action"] = td_a["action"].clamp(-1, 1)
    torch.testing.assert_close(env_a.step(td_a)["next"], env_b.step(td_b)["next"], rtol=0, atol=0)


def test_bad_input_raises():
    with pytest.raises(ValueError, match="unknown Panda task"):
        make_env("PandaSlide")
    with pytest.raises(ValueError, match="num_envs"):
        make_env("PandaReach", num_envs=0)
    with pytest.raises(ValueError, match="reward_type"):
        make_env("PandaReach", reward_type="shaped")
    env = make_env("PandaReachDense", num_envs=2, seed=0)
    td = env.reset()
    td["action"] = torch.tensor([[0.0, 0.0, float("nan")], [0.0, 0.0, 0.0]])
    with pytest.raises(ValueError, match="NaN"):
        env.step(td)
    with pytest.raises(ValueError, match="shape"):
        env._step(td.set("action", torch.zeros(2, 4)))
    dm_env = load("PandaReachDense", random=0)
    dm_env.reset()
    with pytest.raises(ValueError, match="shape"):
        dm_env.step(np.zeros(4))


@pytest.mark.parametrize("num_threads,num_envs", [(2, 4), (3, 4), (2, 7), (5, 3)])
def test_threaded_stepping_matches_serial(num_threads, num_envs):
    # each thread computes its chunk's IK targets and steps its physics: bit for bit the
    # serial env, also with uneven chunks and more threads than copies
    serial = make_env("PandaPushDense", num_envs=num_envs, seed=9)
    threaded = make_env("PandaPushDense", num_envs=num_envs, seed=9, num_threads=num_threads)

    torch.manual_seed(1)
    a = serial.rollout(15, policy=lambda td: td.set("action", serial.action_spec.rand()))
    torch.manual_seed(1)
    b = threaded.rollout(15, policy=lambda td: td.set("action", threaded.action_spec.rand()))
    threaded.close()
    torch.testing.assert_close(a, b, rtol=0, atol=0)


def test_batched_env_runs_inside_torchrl_parallel_env():
    from torchrl.envs import EnvCreator, ParallelEnv

    env = ParallelEnv(2, EnvCreator(lambda: make_env("PandaReachDense", num_envs=3, seed=0)))
    try:
        check_env_specs(env, seed=0)
        td = env.rollout(EPISODE_STEPS, break_when_any_done=False)
        assert td.shape == (2, 3, EPISODE_STEPS)
        assert td["next", "truncated"][..., -1, 0].all()
        # Workers are seeded apart: their goals differ.
        assert not torch.equal(td["desired_goal"][0, :, 0], td["desired_goal"][1, :, 0])
    finally:
        env.close()


@pytest.mark.parametrize(
    ("with_cube", "with_decoy"), [(False, False), (True, False), (False, True)]
)
def test_named_sensor_layout_is_mujocos(with_cube, with_decoy):
    import mujoco

    from torchrl_varcur.envs.panda_model import build_scene, sensor_layout

    physics = mjcf.Physics.from_mjcf_model(build_scene(with_cube, with_decoy))
    model, layout = physics.model.ptr, sensor_layout(with_cube, with_decoy)
    assert model.nsensordata == layout.size
    for name in layout.names:
        i = mujoco.mj_name2id(model, mujoco.mjtObj.mjOBJ_SENSOR, name)
        start = model.sensor_adr[i]
        assert layout[name] == slice(start, start + model.sensor_dim[i]), name


# ---- PandaReachDecoy (spec section 11) ----------------------------------------------------
@pytest.mark.parametrize("name", DECOYS)
def test_decoy_reward_and_flags_from_mujoco_state(name):
    env = make_env(name, num_envs=6, seed=3)
    # Half the copies head for the decoy, half for the goal: every branch of the reward.
    to_decoy, to_goal = scripted_policy(name, 6, "decoy"), scripted_policy(name, 6)

    def policy(td):
        a, b = to_decoy(td.clone())["action"], to_goal(td.clone())["action"]
        return td.set("action", torch.cat([a[:3], b[3:]]))

    td = env.rollout(EPISODE_STEPS, policy=policy, break_when_any_done=False)
    assert td["next", "trapped"][:3, -1].all() and td["next", "success"][3:, -1].all()
    x = td["next", "achieved_goal"].numpy()
    for t in (0, 10, EPISODE_STEPS - 1):
        physics = env.physics
        if t == EPISODE_STEPS - 1:  # the final state is still in the physics
            tcp = np.stack([p.named.data.site_xpos["panda/tcp"] for p in physics])
            np.testing.assert_allclose(x[:, t], tcp, atol=1e-6)
        goal = np.stack([p.data.mocap_pos[0] for p in physics])
        decoy = np.stack([p.data.mocap_pos[1] for p in physics])
        to_g = np.linalg.norm(x[:, t] - goal, axis=1)
        to_d = np.linalg.norm(x[:, t] - decoy, axis=1)
        if name.endswith("Dense"):
            expected = -np.minimum(to_g, to_d + DECOY_DELTA)
        else:
            expected = np.where(to_g < 0.05, 0.0, np.where(to_d < 0.05, -0.5, -1.0))
        np.testing.assert_allclose(td["next", "reward"][:, t, 0].numpy(), expected, atol=1e-6)
        np.testing.assert_array_equal(td["next", "success"][:, t, 0].numpy(), to_g < 0.05)
        np.testing.assert_array_equal(td["next", "trapped"][:, t, 0].numpy(), to_d < 0.05)
        np.testing.assert_allclose(td["next", "observation"][:, t, 6:9].numpy(), decoy, atol=1e-6)


def test_decoy_and_goal_are_drawn_as_the_spec_says():
    env = make_env("PandaReachDecoyDense", num_envs=1, seed=0)
    np.testing.assert_allclose(env.reset()["achieved_goal"][0].numpy(), START_TCP, atol=1e-6)
    task = PandaReachDecoy()
    random = np.random.RandomState(0)
    low, high = (np.asarray(b) for b in DECOY_WORKSPACE)
    start = np.asarray(START_TCP)
    angles = []
    for _ in range(500):
        goal, decoy = task.sample_targets(random)
        assert 0.08 <= np.linalg.norm(decoy - start) <= 0.12
        assert 0.22 <= np.linalg.norm(goal - start) <= 0.28
        for p in (goal, decoy):
            assert (p >= low).all() and (p <= high).all()
        u, w = decoy - start, goal - start
        angles.append(np.degrees(np.arccos(u @ w / np.linalg.norm(u) / np.linalg.norm(w))))
    assert min(angles) >= 135.0 - 1e-9 and max(angles) > 170
    # From the start the decoy is worth more than the goal: the reward is deceptive.
    obs = {
        "achieved_goal": start[None],
        "desired_goal": goal[None],
        "observation": np.concatenate([start, np.zeros(3), decoy])[None],
    }
    assert task.reward_of(obs)[0] == pytest.approx(-(np.linalg.norm(decoy - start) + DECOY_DELTA))


def _draw_targets_as_first_written(task, random):
    # sample_targets as first committed (np.cross, every draw's goal computed): the faster
    # draw must give the same goals and decoys, bit for bit, and leave the stream as this does.
    start = np.asarray(START_TCP)
    low, high = (np.asarray(b) for b in DECOY_WORKSPACE)
    cos_max = np.cos(np.radians(180.0 - task.min_angle))
    while True:
        u = random.normal(size=3)
        u /= np.linalg.norm(u)
        decoy = start + random.uniform(*task.decoy_distance) * u
        cos = random.uniform(cos_max, 1.0)
        phi = random.uniform(0.0, 2 * np.pi)
        e1 = np.cross(u, [1.0, 0.0, 0.0] if abs(u[0]) < 0.9 else [0.0, 1.0, 0.0])
        e1 /= np.linalg.norm(e1)
        e2 = np.cross(u, e1)
        sin = np.sqrt(max(0.0, 1.0 - cos * cos))
        w = -cos * u + sin * (np.cos(phi) * e1 + np.sin(phi) * e2)
        goal = start + random.uniform(*task.goal_distance) * w
        if all(((p >= low) & (p <= high)).all() for p in (goal, decoy)):
            return goal, decoy


@pytest.mark.parametrize("num_threads", [1, 2])
def test_physics_floor_steps_every_copy_by_the_control_period(num_threads):
    import time

    env = PandaBatchEnv("PandaReachDense", num_envs=3, pack=[0, 1], num_threads=num_threads)
    env.reset()
    before = np.array([p.data.time for p in env.physics])
    start = time.perf_counter()
    fps = env.physics_floor(steps=4)
    outside = time.perf_counter() - start
    after = np.array([p.data.time for p in env.physics])
    # 4 control periods of 20 substeps, every copy of every row
    np.testing.assert_allclose(
        after - before, 4 * N_SUB_STEPS * env.physics[0].model.opt.timestep, rtol=1e-9
    )
    assert fps >= 4 * 6 / outside  # frames of all 6 copies, timed inside this call
    env.close()


def test_pack_physics_floor_measures_a_fresh_pack_and_closes_it(monkeypatch):
    from torchrl_varcur.envs import pack_physics_floor

    seen = []

    def floor(env, steps):
        seen.append((env.task_name, tuple(env.batch_size), env.pack, env._num_threads, steps))
        return 123.0

    monkeypatch.setattr(PandaBatchEnv, "physics_floor", floor)
    reset = PandaBatchEnv.reset
    monkeypatch.setattr(
        PandaBatchEnv,
        "reset",
        lambda env, *a, **kw: (seen.append("reset"), reset(env, *a, **kw))[1],
    )
    closed, close = [], PandaBatchEnv.close
    monkeypatch.setattr(
        PandaBatchEnv, "close", lambda env, **kw: (closed.append(env.pack), close(env, **kw))[1]
    )
    fps = pack_physics_floor("PandaPushDense", num_envs=2, seeds=3, num_threads=2, steps=5)
    assert fps == 123.0 and closed == [[0, 1, 2]]
    assert seen == ["reset", ("PandaPushDense", (3, 2), [0, 1, 2], 2, 5)]

    def fails(env, steps):
        raise KeyboardInterrupt

    monkeypatch.setattr(PandaBatchEnv, "physics_floor", fails)
    with pytest.raises(KeyboardInterrupt):  # closed all the same
        pack_physics_floor("PandaReachDense", num_envs=1, seeds=2, num_threads=1, steps=1)
    assert closed == [[0, 1, 2], [0, 1]]


def _step_alike(envs, steps, num_envs):
    # step every env with the same actions from its own reset; their outputs must be equal
    tds = [env.reset() for env in envs]
    for action in _random_actions(steps, num_envs):
        action = torch.as_tensor(action, dtype=torch.float32)
        tds = [
            env.step(td.set("action", action))["next"] for env, td in zip(envs, tds, strict=True)
        ]
        for td in tds[1:]:
            torch.testing.assert_close(td, tds[0], rtol=0, atol=0)


@pytest.mark.parametrize("num_threads", [1, 2])
def test_a_copied_or_pickled_env_steps_as_the_original(num_threads):
    import copy
    import pickle

    # copies take views of their own physics (numpy views would be copied into arrays tied
    # to no MjData) and a pool of their own; 60 steps cross an episode's end (decoy draws)
    env = make_env("PandaReachDecoyDense", num_envs=3, seed=4, num_threads=num_threads)
    copies = [copy.deepcopy(env), pickle.loads(pickle.dumps(env))]
    _step_alike([env, *copies], 60, 3)
    for e in (env, *copies):
        e.close()


def test_an_env_steps_whole_after_close():
    env = make_env("PandaPushDense", num_envs=4, seed=2, num_threads=2)
    env.close()  # its pool is gone: the copies step serially, all of them
    _step_alike([env, make_env("PandaPushDense", num_envs=4, seed=2)], 5, 4)


class _CountingRandom:
    # a RandomState that counts its tries (one normal draw per try)
    def __init__(self, random):
        self.random, self.tries = random, 0

    def normal(self, *args, **kwargs):
        self.tries += 1
        return self.random.normal(*args, **kwargs)

    def uniform(self, *args, **kwargs):
        return self.random.uniform(*args, **kwargs)


@pytest.mark.parametrize(
    ("options", "draws"),
    [
        ({"min_angle": 135.0}, 3000),
        ({"min_angle": 90.0}, 3000),
        ({"min_angle": 180.0}, 3000),
        # decoys often outside the workspace: the branch that skips the goal's arithmetic, in
        # about 14 rejected tries per draw (6,891 in these 500 draws)
        ({"decoy_distance": (0.2, 0.3)}, 500),
    ],
)
def test_decoy_draw_equals_its_first_version_bit_for_bit(options, draws):
    task = PandaReachDecoy(**options)
    ours, reference = np.random.RandomState(7), np.random.RandomState(7)
    counting = _CountingRandom(ours)
    rejected = 0
    for _ in range(draws):
        tries = counting.tries
        goal, decoy = task.sample_targets(counting)
        goal_ref, decoy_ref = _draw_targets_as_first_written(task, reference)
        assert goal.tobytes() == goal_ref.tobytes() and decoy.tobytes() == decoy_ref.tobytes()
        rejected += counting.tries - tries - 1
    state, state_ref = ours.get_state(), reference.get_state()  # the streams end alike
    assert (state[1] == state_ref[1]).all() and state[2:] == state_ref[2:]
    if "decoy_distance" in options:
        assert rejected > 5000  # tries rejected, most for their decoy at this distance


def test_scripted_goal_policy_succeeds_and_earns_more_than_the_decoy_policy():
    from torchrl_varcur.envs.scripted import scripted_outcomes

    goal = scripted_outcomes("PandaReachDecoyDense", 100, target="goal")
    decoy = scripted_outcomes("PandaReachDecoyDense", 100, target="decoy")
    assert goal["success"] >= 0.95 and goal["trapped"] == 0.0
    assert decoy["trapped"] >= 0.95 and decoy["success"] == 0.0
    assert goal["return"] > decoy["return"] + 1.0, (goal, decoy)
    # delta reaches the task: a costlier decoy lowers the decoy policy's return by 50 x the
    # difference (once the arm sits at the decoy, every step costs delta).
    costly = scripted_outcomes("PandaReachDecoyDense", 100, target="decoy", delta=0.2)
    assert costly["return"] == pytest.approx(decoy["return"] - 50 * (0.2 - DECOY_DELTA), abs=0.5)


def test_decoy_keys_are_checked():
    with pytest.raises(ValueError, match="decoy_distance"):
        make_env("PandaReachDecoyDense", decoy_distance=(0.2, 0.1))
    with pytest.raises(ValueError, match="delta"):
        make_env("PandaReachDecoyDense", delta=-0.1)
    with pytest.raises(ValueError, match="decoy"):
        scripted_policy("PandaReachDense", 1, "decoy")


def test_the_scripted_pusher_touches_the_cube_and_a_still_arm_never_does():
    n = 6
    env = make_env("PandaPushDense", num_envs=n, seed=1)
    td = env.rollout(
        EPISODE_STEPS, policy=scripted_policy("PandaPushDense", n), break_when_any_done=False
    )
    assert td["next", "touching"].any(1).float().mean() >= 0.8
    still = make_env("PandaPushDense", num_envs=n, seed=1)
    td = still.rollout(EPISODE_STEPS, policy=lambda td: td.set("action", torch.zeros(n, 3)))
    assert not td["next", "touching"].any()  # 18 cm above the table: never


def test_touching_counts_contacts_at_every_substep_and_leaves_the_physics_alone(monkeypatch):
    import mujoco

    import torchrl_varcur.envs.batched as batched

    n, seed = 24, 5
    actions = []

    def run(step_fn):
        monkeypatch.setattr(batched, "step_holding_contacts", step_fn)
        env = make_env("PandaPushDense", num_envs=n, seed=seed)
        pusher = scripted_policy("PandaPushDense", n)
        g = torch.Generator().manual_seed(0)
        td, flags, qpos = env.reset(), [], []
        for t in range(EPISODE_STEPS):
            if len(actions) <= t:  # the first run draws the actions, the others replay them
                noise = 0.5 * torch.randn(n, 3, generator=g)
                actions.append((pusher(td.clone())["action"] + noise).clamp(-1, 1))
            td = env.step(td.set("action", actions[t]))["next"]
            flags.append(td["touching"][:, 0].clone())
            qpos.append(np.stack([p.data.qpos.copy() for p in env.physics]))
        return torch.stack(flags, 1), np.stack(qpos), env

    ours, qpos, env = run(batched.step_holding_contacts)
    cube = env.physics[0].model.body("cube").id
    hand = env.physics[0].model.body("panda/hand").id
    bodies = env.physics[0].model.geom_bodyid

    def touching(data):
        c = data.contact
        return any(
            {bodies[a], bodies[b]} == {cube, hand} for a, b in zip(c.geom1, c.geom2, strict=True)
        )

    def reference(model, data, nstep, address):  # substep by substep, from data.contact
        mujoco.mj_step2(model, data)
        touched = False
        for _ in range(nstep - 1):
            mujoco.mj_step(model, data)
            touched |= touching(data)
        mujoco.mj_step1(model, data)
        touched |= touching(data)
        data.sensordata[address] = float(touched)

    def last_state_only(model, data, nstep, address):  # the stepping before this change
        mujoco.mj_step2(model, data)
        mujoco.mj_step(model, data, nstep - 1)
        mujoco.mj_step1(model, data)

    expected, qpos_ref, _ = run(reference)
    sampled, qpos_plain, _ = run(last_state_only)
    assert torch.equal(ours, expected)
    np.testing.assert_array_equal(qpos, qpos_plain)  # the same physics, bit for bit
    np.testing.assert_array_equal(qpos, qpos_ref)
    assert ours.any(1).sum() > sampled.any(1).sum()  # touches inside a step were missed
    assert (ours | ~sampled).all()  # and every sampled touch is still seen


@pytest.mark.parametrize("copy", [False, True])
def test_lazily_indexed_physics_is_dm_controls(copy):
    # PandaPhysics rebuilds dm_control's physics without its named indexers (built on first
    # use): the same state, the same attributes, the same named views and bindings as
    # dm_control's own mjcf.Physics, before and after a step.
    from torchrl_varcur.envs.panda_model import build_scene
    from torchrl_varcur.envs.tasks import PandaPhysics

    scene = build_scene(with_cube=True)
    ours, theirs = PandaPhysics.from_mjcf_model(scene), mjcf.Physics.from_mjcf_model(scene)
    if copy:
        ours, theirs = ours.copy(share_model=True), theirs.copy(share_model=True)
    assert ours._named is None  # not built yet
    cube = scene.find("body", "cube")
    assert (ours.bind(cube).xpos == theirs.bind(cube).xpos).all()
    assert set(vars(ours)) == set(vars(theirs))
    for physics in (ours, theirs):
        physics.named.data.qpos[:7] = [0.1, -0.2, 0.3, -1.9, 0.1, 1.8, 0.6]
        physics.step()
    assert ours.named.data.qpos.axes.row.names == theirs.named.data.qpos.axes.row.names
    np.testing.assert_array_equal(ours.data.qpos, theirs.data.qpos)
    np.testing.assert_array_equal(ours.named.data.xpos["cube"], theirs.named.data.xpos["cube"])
    np.testing.assert_array_equal(ours.bind(cube).xpos, theirs.bind(cube).xpos)
    assert ours.named.model.body_mass["cube"] == theirs.named.model.body_mass["cube"]
    again = pickle.loads(pickle.dumps(ours))  # rebuilt through _reload_from_data
    assert again._named is None
    np.testing.assert_array_equal(again.named.data.qpos, theirs.named.data.qpos)
