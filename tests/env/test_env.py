"""The batched environment: observations against MuJoCo state, episodes, determinism, bad input."""

import dataclasses
import math

import mujoco
import numpy as np
import pytest
import torch

from perceptive_biped.env import GROUP_DIMS, OBSERVATION_GROUPS, PRIVILEGED_LAYOUT, PROPRIOCEPTION_DIM, CassieEnv, EnvConfig
from perceptive_biped.env import gait
from perceptive_biped.env.config import CommandConfig, RewardConfig
from perceptive_biped.robot import ACTION_SCALE_RAD, MEASURED_JOINT_NAMES, MOTOR_NAMES, NEUTRAL_TARGETS_RAD


def small_env(**overrides) -> CassieEnv:
    return CassieEnv(EnvConfig(num_envs=overrides.pop("num_envs", 4), num_threads=2, **overrides))


def test_proprioception_layout_and_units_against_mujoco_state():
    env = small_env(observation_groups=("proprioception", "privileged"))
    generator = torch.Generator().manual_seed(0)
    for _ in range(3):
        obs, *_ = env.step(torch.randn(4, 10, generator=generator) * 0.1)
    proprio = obs["proprioception"].numpy()
    assert proprio.shape == (4, PROPRIOCEPTION_DIM)
    model = env.cassie.model
    for i in range(4):
        qpos, qvel = env.physics.qpos[i], env.physics.qvel[i]
        motor_q = [qpos[model.joint(n).qposadr[0]] for n in MOTOR_NAMES]
        motor_v = [qvel[model.joint(n).dofadr[0]] for n in MOTOR_NAMES]
        joint_q = [qpos[model.joint(n).qposadr[0]] for n in MEASURED_JOINT_NAMES]
        joint_v = [qvel[model.joint(n).dofadr[0]] for n in MEASURED_JOINT_NAMES]
        np.testing.assert_allclose(proprio[i, 0:10], motor_q, atol=1e-5)
        np.testing.assert_allclose(proprio[i, 10:20], motor_v, atol=1e-4)
        np.testing.assert_allclose(proprio[i, 20:26], joint_q, atol=1e-5)
        np.testing.assert_allclose(proprio[i, 26:32], joint_v, atol=1e-4)
        # heading-frame quaternion: the world quaternion with its yaw removed (MuJoCo's own algebra)
        quat = qpos[3:7]
        yaw = math.atan2(2 * (quat[0] * quat[3] + quat[1] * quat[2]), 1 - 2 * (quat[2] ** 2 + quat[3] ** 2))
        inverse_yaw, expected = np.zeros(4), np.zeros(4)
        mujoco.mju_axisAngle2Quat(inverse_yaw, np.array([0.0, 0.0, 1.0]), -yaw)
        mujoco.mju_mulQuat(expected, inverse_yaw, quat)
        expected *= np.sign(expected[0])
        np.testing.assert_allclose(proprio[i, 32:36], expected, atol=1e-5)
        np.testing.assert_allclose(proprio[i, 36:39], qvel[3:6], atol=1e-4)
        np.testing.assert_allclose(proprio[i, 39:42], env.commands[i].numpy())
        phase = int(env.episode_length_buf[i]) % 28 / 28
        np.testing.assert_allclose(proprio[i, 42:44], [math.sin(2 * math.pi * phase), math.sin(2 * math.pi * (phase + 0.5))], atol=1e-5)


def test_heading_frame_orientation_removes_yaw():
    env = small_env(num_envs=2)
    obs = env.get_observations()["proprioception"]
    qpos = env.cassie.home_qpos.copy()
    rotated = qpos.copy()
    yaw_quat = np.zeros(4)
    mujoco.mju_axisAngle2Quat(yaw_quat, np.array([0.0, 0.0, 1.0]), 2.0)
    mujoco.mju_mulQuat(rotated[3:7], yaw_quat, qpos[3:7])
    env.physics.reset(np.array([1]), rotated[None], np.zeros((1, env.cassie.model.nv)), NEUTRAL_TARGETS_RAD[None])
    env.state = env._read_state()
    obs = env.get_observations()["proprioception"]
    np.testing.assert_allclose(obs[0, 32:36].numpy(), obs[1, 32:36].numpy(), atol=1e-6)


def test_observation_groups_have_their_sizes_and_unrequested_groups_are_absent():
    env = small_env(observation_groups=OBSERVATION_GROUPS)
    obs = env.get_observations()
    assert {k: v.shape[1] for k, v in obs.items()} == GROUP_DIMS
    # the friction group is the privileged friction factor, which the randomisation drew
    names = [name for name, _, _ in PRIVILEGED_LAYOUT]
    friction_column = sum(size for _, size, _ in PRIVILEGED_LAYOUT[: names.index("friction_factor")])
    assert torch.equal(obs["friction"][:, 0], obs["privileged"][:, friction_column])
    assert torch.equal(obs["friction"][:, 0], env.randomization_factors[:, 0])
    assert len(set(obs["friction"][:, 0].tolist())) > 1  # drawn per env
    lean = small_env(observation_groups=("proprioception",))
    assert list(lean.get_observations().keys()) == ["proprioception"]


def test_privileged_group_against_mujoco_state():
    env = small_env(num_envs=2)
    for _ in range(2):
        obs, *_ = env.step(torch.zeros(2, 10))
    privileged = obs["privileged"].numpy()
    sensor = env.cassie.indices.sensor
    for i in range(2):
        yaw = float(env.state.yaw[i])
        velocity = env.physics.qvel[i, :3]
        np.testing.assert_allclose(
            privileged[i, 0:2],
            [math.cos(yaw) * velocity[0] + math.sin(yaw) * velocity[1], -math.sin(yaw) * velocity[0] + math.cos(yaw) * velocity[1]],
            atol=1e-4,
        )
        assert privileged[i, 3] == pytest.approx(env.physics.qpos[i, 2], abs=1e-5)  # flat field at z = 0
        np.testing.assert_allclose(privileged[i, 4:7], env.physics.sensordata[i, sensor["left-foot-contact"]][1:], rtol=1e-5, atol=1e-3)


def test_actions_map_to_clipped_pd_targets():
    env = small_env(num_envs=2)
    actions = torch.zeros(2, 10)
    actions[1] = 3.0
    env.step(actions)
    np.testing.assert_allclose(env.physics.ctrl[0], NEUTRAL_TARGETS_RAD, atol=1e-6)
    unclipped = 3.0 * ACTION_SCALE_RAD + NEUTRAL_TARGETS_RAD
    expected = np.clip(unclipped, env.cassie.model.actuator_ctrlrange[:, 0], env.cassie.model.actuator_ctrlrange[:, 1])
    np.testing.assert_allclose(env.physics.ctrl[1], expected, atol=1e-6)
    np.testing.assert_allclose(env.targets[1].numpy(), unclipped, atol=1e-6)


def test_a_pd_target_margin_moves_the_clip_but_not_the_action_limit_penalty():
    from perceptive_biped.robot import CassieModelConfig

    actions = torch.zeros(2, 10)
    actions[1] = 3.0
    unclipped = 3.0 * ACTION_SCALE_RAD + NEUTRAL_TARGETS_RAD
    penalties = {}
    for margin in (0.0, 0.5):
        env = small_env(num_envs=2, model=CassieModelConfig(sim_hz=1000.0, pd_target_margin_rad=margin))
        env.step(actions)
        joint_low, joint_high = env.cassie.indices.joint_range_rad.T
        np.testing.assert_allclose(env.physics.ctrl[1], np.clip(unclipped, joint_low - margin, joint_high + margin), atol=1e-6)
        penalties[margin] = env.episode_term_sums["action_limit"].numpy().copy()
        excess = np.clip(unclipped - joint_high, 0, None) + np.clip(joint_low - unclipped, 0, None)
        # the penalty is on the joint range whatever the margin: −weight · Σ excess [rad]
        assert penalties[margin][1] == pytest.approx(-env.config.rewards.action_limit * excess.sum(), rel=1e-5)
        assert penalties[margin][0] == 0.0
    assert (np.clip(unclipped, joint_low - 0.5, joint_high + 0.5) != np.clip(unclipped, joint_low, joint_high)).any()


def test_gait_clocks_match_the_reference_values():
    clock = gait.foot_force_clock(28, 0.6)
    left = [-0.251, -0.022] + [0.0] * 13 + [-0.022, -0.251, -0.749, -0.978] + [-1.0] * 7 + [-0.978, -0.749]
    np.testing.assert_allclose(clock[0], left, atol=1.5e-3)
    np.testing.assert_allclose(clock[1], np.roll(clock[0], 14))
    np.testing.assert_allclose(gait.foot_velocity_clock(28, 0.6), -(clock + 1))


def test_same_seed_gives_identical_rollouts_and_another_seed_differs():
    def rollout(seed: int) -> list[np.ndarray]:
        env = small_env(seed=seed)
        generator = torch.Generator().manual_seed(123)
        out = []
        for _ in range(60):
            obs, reward, done, _ = env.step(torch.randn(4, 10, generator=generator) * 0.3)
            out.append(np.concatenate([obs["proprioception"].numpy().ravel(), reward.numpy(), done.numpy()]))
        return out

    first, second, other = rollout(7), rollout(7), rollout(8)
    for a, b in zip(first, second):
        np.testing.assert_array_equal(a, b)
    assert any(not np.array_equal(a, c) for a, c in zip(first, other))


def test_two_thousand_random_steps_over_sixteen_envs_stay_finite():
    env = small_env(num_envs=16, observation_groups=("proprioception", "privileged"))
    generator = torch.Generator().manual_seed(0)
    finished = 0
    for _ in range(2000):
        obs, reward, done, extras = env.step(torch.randn(16, 10, generator=generator) * 0.5)
        assert torch.isfinite(reward).all()
        assert all(torch.isfinite(v).all() for v in obs.values())
        finished += int(done.sum())
    assert finished > 16  # random actions fall over and get reset
    assert env.diverged_total == 0


def test_time_outs_end_episodes_at_300_steps_and_are_bootstrappable():
    env = small_env(num_envs=2, min_pelvis_height_m=0.0, max_pelvis_height_m=3.0)
    for step in range(1, 301):
        _, _, done, extras = env.step(torch.zeros(2, 10))
        if step < 300:
            assert not done.any()
    assert done.all() and extras["time_outs"].all() and not extras["terminated"].any()
    assert extras["log"]["Episode/length_steps"] == 300
    assert (env.episode_length_buf == 0).all()


def test_falls_terminate_without_bootstrapping():
    env = small_env(num_envs=2, min_pelvis_height_m=2.0)  # standing at 1 m counts as a fall
    _, _, done, extras = env.step(torch.zeros(2, 10))
    assert done.all() and extras["terminated"].all() and not extras["time_outs"].any()
    assert extras["log"]["Episode/fall_fraction"] == 1.0


def test_falls_are_logged_by_the_command_in_force():
    env = small_env(num_envs=4, min_pelvis_height_m=2.0)  # every env falls on its first step
    env.commands[:] = torch.tensor([[0.0, 0.0, 0.0], [-0.5, 0.1, 0.0], [-0.3, -0.2, 1.0], [0.0, 0.0, -1.0]])
    _, _, _, extras = env.step(torch.zeros(4, 10))
    by_command = {key: value for key, value in extras["log"].items() if key.startswith("Command/")}
    assert by_command == {f"Command/fall_fraction_{kind}": 1.0 for kind in ("still", "backward", "turn")}


class MujocoFeet:
    """Reads of an env's MuJoCo data, independent of the env's own state: sole positions, contacts,
    and the rotation into each env's heading frame."""

    def __init__(self, env: CassieEnv):
        sensor = env.cassie.indices.sensor
        self.env = env
        self.foot_site = [sensor[f"{side}-foot-pos"] for side in ("left", "right")]
        self.contact_site = [sensor[f"{side}-foot-contact"] for side in ("left", "right")]

    def positions(self) -> np.ndarray:
        """World sole positions (N, 2, 3) [m]."""
        return np.stack([self.env.physics.sensordata[:, site] for site in self.foot_site], axis=1)

    def in_contact(self) -> np.ndarray:
        """Feet whose net terrain force exceeds the contact threshold (N, 2)."""
        data = self.env.physics.sensordata
        force = np.stack([np.linalg.norm(data[:, site][:, 1:], axis=-1) for site in self.contact_site], axis=1)
        return force > self.env.config.rewards.contact_threshold_n

    def into_heading(self, delta_xy: np.ndarray) -> np.ndarray:
        """Per-foot world xy vectors (N, 2, 2) rotated by minus each pelvis's yaw from its qpos quaternion."""
        w, x, y, z = self.env.physics.qpos[:, 3:7].T
        yaw = np.arctan2(2 * (w * z + x * y), 1 - 2 * (y * y + z * z))[:, None]
        return np.stack([np.cos(yaw) * delta_xy[..., 0] + np.sin(yaw) * delta_xy[..., 1],
                         -np.sin(yaw) * delta_xy[..., 0] + np.cos(yaw) * delta_xy[..., 1]], axis=-1)


def four_walking_commands_env(**weights: float) -> tuple[CassieEnv, np.ndarray, MujocoFeet]:
    """4 envs that never fall, paid only the given reward terms, with fixed xy commands: the env, its
    xy commands [m/s], and its feet read from MuJoCo."""
    only = {name: 0.0 for name in RewardConfig.TERMS} | weights
    env = small_env(
        num_envs=4, rewards=RewardConfig(**only), commands=CommandConfig(resample_during_episode=False), min_pelvis_height_m=0.0
    )
    env.commands[:] = torch.tensor([[-0.5, 0.0, 0.0], [0.0, 0.6, 0.0], [0.8, 0.0, 0.0], [0.6, -0.3, 0.0]])
    return env, env.commands.numpy()[:, :2], MujocoFeet(env)


def test_swing_progress_pays_each_touch_down_for_the_distance_its_swing_covered_in_mujoco():
    env, command, feet = four_walking_commands_env(swing_progress=1.0)
    anchor, was_in_contact = feet.positions(), np.ones((4, 2), bool)
    generator, touch_downs = torch.Generator().manual_seed(0), 0
    for _ in range(60):
        _, reward, done, _ = env.step(0.6 * torch.randn(4, 10, generator=generator))
        assert not done.any()
        now, in_contact = feet.positions(), feet.in_contact()
        heading = feet.into_heading(now[..., :2] - anchor[..., :2])
        stride = (command**2).sum(-1) * env.config.gait_period_steps * env.policy_dt_s
        fraction = np.clip((heading * command[:, None]).sum(-1) / stride[:, None], -1.0, 1.0)
        first_contact = in_contact & ~was_in_contact
        touch_downs += int(first_contact.sum())
        np.testing.assert_allclose(reward.numpy(), (fraction * first_contact).sum(-1), atol=1e-4)
        anchor = np.where(in_contact[..., None], now, anchor)
        was_in_contact = in_contact
    assert touch_downs >= 8  # the random actions lift the feet often enough to test something


def test_foot_placement_and_pelvis_height_against_mujoco_feet_and_pelvis():
    env, command, feet = four_walking_commands_env(foot_placement=1.0, pelvis_height=0.5)
    feet_from_pelvis = lambda: feet.into_heading(feet.positions()[..., :2] - env.physics.qpos[:, None, :2])  # noqa: E731
    home = feet_from_pelvis()  # the freshly reset standing pose
    was_in_contact = np.ones((4, 2), bool)
    generator, touch_downs = torch.Generator().manual_seed(1), 0
    for _ in range(60):
        _, reward, done, _ = env.step(0.6 * torch.randn(4, 10, generator=generator))
        assert not done.any()
        in_contact = feet.in_contact()
        first_contact = in_contact & ~was_in_contact
        half_stance_s = 0.5 * env.config.stance_ratio * env.config.gait_period_steps * env.policy_dt_s
        along_s = ((feet_from_pelvis() - home) * command[:, None]).sum(-1) / (command**2).sum(-1)[:, None]
        placement = (np.clip(along_s / half_stance_s, -1.0, 1.0) * first_contact).sum(-1)
        below_m = np.clip(0.9 - env.physics.qpos[:, 2], 0.0, None)  # flat ground at z = 0
        np.testing.assert_allclose(reward.numpy(), placement + 0.5 * np.exp(-((below_m / 0.1) ** 2)), atol=1e-4)
        touch_downs += int(first_contact.sum())
        was_in_contact = in_contact
    assert touch_downs >= 8


def test_commands_are_redrawn_at_reset_and_once_mid_episode():
    env = small_env(num_envs=64, min_pelvis_height_m=0.0)
    first = env.commands.clone()
    env.command_change_step[:] = 5
    changed = torch.zeros(64, dtype=torch.bool)
    for step in range(1, 8):
        env.step(torch.zeros(64, 10))
        if step == 4:
            assert torch.equal(env.commands, first)
    changed = (env.commands != first).any(dim=1)
    assert changed.float().mean() > 0.5
    env.reset()
    assert (env.commands != first).any(dim=1).float().mean() > 0.5


def test_a_diverging_env_is_reset_counted_and_the_batch_continues():
    env = small_env(num_envs=3)
    env.physics.qvel[1, :] = np.nan
    obs, reward, done, extras = env.step(torch.zeros(3, 10))
    assert done.tolist() == [False, True, False]
    assert extras["terminated"][1] and not extras["time_outs"][1]
    assert reward[1] == 0.0
    assert env.diverged_total == 1 and extras["log"]["Sim/diverged_total"] == 1.0
    assert env.episode_length_buf[1] == 0 and np.isfinite(env.physics.qvel).all()
    assert all(torch.isfinite(v).all() for v in obs.values())


def test_bad_actions_are_rejected_with_clear_errors_and_leave_state_untouched():
    env = small_env(num_envs=2)
    before = env.physics.qpos.copy()
    with pytest.raises(ValueError, match=r"shape \(2, 10\)"):
        env.step(torch.zeros(2, 9))
    bad = torch.zeros(2, 10)
    bad[1, 3] = float("nan")
    with pytest.raises(ValueError, match=r"NaN or inf for envs \[1\]"):
        env.step(bad)
    bad[1, 3] = float("inf")
    with pytest.raises(ValueError, match="NaN or inf"):
        env.step(bad)
    np.testing.assert_array_equal(env.physics.qpos, before)


@pytest.mark.parametrize(
    "overrides, message",
    [
        ({"num_envs": 0}, "num_envs"),
        ({"episode_length_steps": -5}, "episode_length_steps"),
        ({"observation_groups": ("proprioception", "camera")}, "camera"),
        ({"device": "not-a-device"}, "device"),
        ({"stance_ratio": 1.5}, "stance_ratio"),
        ({"min_pelvis_height_m": 3.5}, "min_pelvis_height_m"),
        ({"num_threads": -1}, "num_threads"),
    ],
)
def test_invalid_env_configs_are_rejected(overrides, message):
    with pytest.raises(ValueError, match=message):
        dataclasses.replace(EnvConfig(), **overrides)


def test_gait_clock_factor_is_validated():
    env = small_env(num_envs=1)
    with pytest.raises(ValueError, match="gait clock factor"):
        env.set_gait_clock_factor(1.5)
    env.set_gait_clock_factor(0.0)
    _, _, _, _ = env.step(torch.zeros(1, 10))


def test_reset_speed_fraction_starts_the_robot_moving_along_its_command():
    still, moving = small_env(num_envs=8, seed=3), small_env(num_envs=8, seed=3, reset_speed_fraction=0.8)
    assert torch.equal(still.commands, moving.commands)  # the option draws nothing from the env's generator
    np.testing.assert_array_equal(still.physics.qvel, 0.0)
    commands = moving.commands.numpy()
    np.testing.assert_allclose(moving.physics.qvel[:, :2], 0.8 * commands[:, :2], rtol=1e-6, atol=1e-7)
    np.testing.assert_array_equal(moving.physics.qvel[:, 2:], 0.0)
    # MuJoCo's own pelvis velocity after one policy step still points along the command
    moving.step(torch.zeros(8, 10))
    walking = np.linalg.norm(commands[:, :2], axis=-1) > 0.25
    assert walking.sum() >= 3
    along = (moving.physics.qvel[:, :2] * commands[:, :2]).sum(-1)
    assert (along[walking] > 0).all()
    with pytest.raises(ValueError, match="reset_speed_fraction"):
        EnvConfig(reset_speed_fraction=-0.1)


def test_heading_target_integrates_the_commanded_yaw_rate_from_the_reset_yaw():
    """ψ_target = ψ₀ + Σ ω_cmd·dt, and the heading term pays exp(−(wrap(ψ − ψ_target)/s)²) on MuJoCo's yaw."""
    rewards = RewardConfig(**{name: 0.0 for name in RewardConfig.TERMS if name != "heading"}, heading=1.0)
    env = small_env(num_envs=2, rewards=rewards, commands=CommandConfig(resample_during_episode=False), min_pelvis_height_m=0.0)
    start = env.heading_target.clone()
    quat = env.physics.qpos[:, 3:7]
    yaw0 = np.arctan2(2 * (quat[:, 0] * quat[:, 3] + quat[:, 1] * quat[:, 2]), 1 - 2 * (quat[:, 2] ** 2 + quat[:, 3] ** 2))
    np.testing.assert_allclose(start.numpy(), yaw0, atol=1e-5)
    env.commands[:] = torch.tensor([[0.0, 0.0, 1.0], [1.0, 0.0, 0.0]])
    for step in range(1, 21):
        _, reward, *_ = env.step(torch.zeros(2, 10))
        np.testing.assert_allclose(env.heading_target.numpy(), start.numpy() + np.array([1.0, 0.0]) * step * env.policy_dt_s, atol=1e-6)
        quat = env.physics.qpos[:, 3:7]
        yaw = np.arctan2(2 * (quat[:, 0] * quat[:, 3] + quat[:, 1] * quat[:, 2]), 1 - 2 * (quat[:, 2] ** 2 + quat[:, 3] ** 2))
        error = np.angle(np.exp(1j * (yaw - env.heading_target.numpy())))
        np.testing.assert_allclose(reward.numpy(), np.exp(-((error / 0.5) ** 2)), rtol=1e-4, atol=1e-6)
    # standing still under a 1 rad/s command falls behind its heading; under a forward one it keeps it
    assert reward[0] < 0.5 < 0.9 < reward[1]
    env.reset_envs(np.array([0]))
    np.testing.assert_allclose(env.heading_target[0].item(), env.state.yaw[0].item(), atol=1e-6)


def test_foot_friction_ratio_is_taken_about_mujocos_contact_normal_on_a_slope():
    from perceptive_biped.terrain.curriculum import TerrainConfig

    # terrain off keeps the slope at reset; the reward term reads the ratio the env reports
    env = small_env(num_envs=3, terrain=TerrainConfig(enabled=False), rewards=RewardConfig(friction_demand=1.0))
    field = env.config.model.height_field
    coordinate = -field.half_extent_m + field.cell_m * np.arange(field.num_vertices)
    slope = 0.12  # rising along x: a vertical load there needs 0.12 of friction
    env.set_terrain(np.arange(3), np.repeat(np.broadcast_to(slope * coordinate, (len(coordinate),) * 2)[None], 3, axis=0))
    env.reset()
    normal = np.array([-slope, 0.0, 1.0]) / math.hypot(slope, 1.0)
    terrain_geom = env.cassie.indices.terrain_geom
    compared, charged = 0, 0.0
    for _ in range(10):
        charged_before = env.episode_term_sums["friction_demand"].clone()
        env.step(torch.zeros(3, 10))
        ratio = env.foot_friction_ratio().numpy()
        charge = (env.episode_term_sums["friction_demand"] - charged_before).numpy()
        np.testing.assert_allclose(charge, -np.clip(ratio - 0.35, 0.0, 1.0).sum(-1), atol=1e-6)
        charged += float(-charge.sum())
        for env_id in range(3):
            # every foot-terrain contact MuJoCo made is about the plane's normal (sign: geom order)
            data = env.physics.get_data(env_id)
            for contact in data.contact[: data.ncon]:
                if terrain_geom in (contact.geom1, contact.geom2):
                    assert abs(float(contact.frame[:3] @ normal)) == pytest.approx(1.0, abs=1e-6)
            # the terrain's force on each foot is minus MuJoCo's contact sensor (force on the terrain)
            force_on_feet = -env.state.foot_force[env_id].numpy().astype(float)
            for side in range(2):
                normal_force = float(force_on_feet[side] @ normal)
                if normal_force <= env.config.rewards.contact_threshold_n:
                    assert ratio[env_id, side] == 0.0
                    continue
                expected = np.linalg.norm(force_on_feet[side] - normal_force * normal) / normal_force
                assert ratio[env_id, side] == pytest.approx(expected, rel=1e-4, abs=1e-5)
                compared += 1
    assert compared >= 20 and charged > 0.1  # loaded stance feet and real charges, not empty sums


@pytest.mark.parametrize(
    "files, paid_by",
    [
        # backward and 27° off backward are paid; left, forward and forward-right are not
        (("backward_reversed_0.5",), ["backward_reversed_0.5", None, None, "backward_reversed_0.5"]),
        # with lateral gaits the left command is paid by the left one; forward-right is 63° off right
        (("backward_reversed_0.5", "right_0.5", "left_mirrored_0.5"), ["backward_reversed_0.5", "left_mirrored_0.5", None, "backward_reversed_0.5"]),
    ],
)
def test_reference_motion_pays_the_nearest_references_row_of_each_steps_clock_phase_against_mujocos_motors(files, paid_by):
    from perceptive_biped.env.reference import load_reference

    env, _, _ = four_walking_commands_env(reference_motion=1.0, reference_motion_files=files)
    env.commands[3] = torch.tensor([-0.4, -0.2, 0.0])  # 27° off the backward reference's direction
    references = {name: load_reference(name) for name in files}
    model = env.cassie.model
    motor_qpos = [model.jnt_qposadr[model.actuator(name).trnid[0]] for name in MOTOR_NAMES]
    generator = torch.Generator().manual_seed(2)
    for step in range(40):
        _, reward, done, _ = env.step(0.3 * torch.randn(4, 10, generator=generator))
        assert not done.any()
        for env_id, name in enumerate(paid_by):
            if name is None:
                assert reward[env_id] == 0.0
                continue
            reference = references[name].motor_pos_rad[step % references[name].period_steps]
            error = env.physics.qpos[env_id, motor_qpos] - reference
            assert float(reward[env_id]) == pytest.approx(np.exp(-(error**2).mean() / 0.3**2), abs=1e-5)
    paid = [env_id for env_id, name in enumerate(paid_by) if name is not None]
    assert (reward[paid] > 1e-3).all()  # the random actions stay close enough to each reference to test something


def test_a_gait_reference_on_another_clock_or_overlapping_another_is_rejected():
    rewards = RewardConfig(reference_motion=1.0, reference_motion_files=("backward_reversed_0.5",))
    with pytest.raises(ValueError, match="28-step period with 17 stance steps; this env's clock has 20 and 12"):
        small_env(num_envs=1, rewards=rewards, gait_period_steps=20)
    with pytest.raises(ValueError, match="neither a shipped reference"):
        small_env(num_envs=1, rewards=dataclasses.replace(rewards, reference_motion_files=("no_such_gait",)))
    with pytest.raises(ValueError, match="'right_0.5' and 'right_0.5' point 0° apart; references must be at least 90° apart"):
        small_env(num_envs=1, rewards=dataclasses.replace(rewards, reference_motion_files=("right_0.5", "right_0.5")))
