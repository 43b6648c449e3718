"""Mirror maps against states mirrored in MuJoCo itself (body positions reflected through y = 0)."""

from __future__ import annotations

import numpy as np
import pytest
import torch
from tensordict import TensorDict

from perceptive_biped.env.cassie_env import GROUP_DIMS, CassieEnv
from perceptive_biped.env.config import EnvConfig
from perceptive_biped.env.mirror import MIRRORABLE_GROUPS, mirror_actions, mirror_observations, mirror_vector
from perceptive_biped.env.randomization import DomainRandomizationConfig
from perceptive_biped.robot.cassie import MOTOR_NAMES

REFLECT_Y = np.array([1.0, -1.0, 1.0])
QUAT_REFLECT = np.array([1.0, -1.0, 1.0, -1.0])
PSEUDO_REFLECT = np.array([-1.0, 1.0, -1.0])


def other_side(name: str) -> str:
    """The mirror twin of a body or joint name (``left-x`` ↔ ``right-x``; others are their own)."""
    if name.startswith("left-"):
        return "right-" + name[len("left-") :]
    if name.startswith("right-"):
        return "left-" + name[len("right-") :]
    return name


def mirrored_state(model, qpos: np.ndarray, qvel: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
    """qpos, qvel of the state mirrored through the x–z plane, built joint by joint from names.

    Hip roll and yaw hinges flip sign; every other hinge keeps it. The body-position check in
    the tests below is what shows that choice is the model's true mirror."""
    mq, mv = qpos.copy(), qvel.copy()
    mq[:3] = qpos[:3] * REFLECT_Y
    mq[3:7] = qpos[3:7] * QUAT_REFLECT
    mv[:3] = qvel[:3] * REFLECT_Y
    mv[3:6] = qvel[3:6] * PSEUDO_REFLECT
    for joint in range(1, model.njnt):
        twin = model.joint(other_side(model.joint(joint).name)).id
        a, b = model.jnt_qposadr[joint], model.jnt_qposadr[twin]
        da, db = model.jnt_dofadr[joint], model.jnt_dofadr[twin]
        if model.jnt_type[joint] == 1:  # ball joint: a quaternion and a local angular velocity
            mq[a : a + 4] = qpos[b : b + 4] * QUAT_REFLECT
            mv[da : da + 3] = qvel[db : db + 3] * PSEUDO_REFLECT
        else:
            sign = -1.0 if model.joint(joint).name.endswith(("hip-roll", "hip-yaw")) else 1.0
            mq[a] = sign * qpos[b]
            mv[da] = sign * qvel[db]
    return mq, mv


@pytest.fixture(scope="module")
def mirrored_pair():
    """Env 1 holds the mirror of env 0's mid-walk state, over mirrored sloped planes."""
    config = EnvConfig(
        num_envs=2,
        num_threads=1,
        observation_groups=("proprioception", "heights"),
        randomization=DomainRandomizationConfig(enabled=False),
    )
    env = CassieEnv(config, auto_reset=False)
    env.reset()
    generator = torch.Generator().manual_seed(0)
    for _ in range(6):
        env.step(0.3 * torch.randn(2, 10, generator=generator))
    field = config.model.height_field
    coords = -field.half_extent_m + field.cell_m * np.arange(field.num_vertices)
    y, x = np.meshgrid(coords, coords, indexing="ij")  # rows along +y
    env.set_terrain(np.array([0, 1]), np.stack([0.05 * x + 0.1 * y, 0.05 * x - 0.1 * y]))
    qpos, qvel = (np.array(a) for a in env.physics.env_state(0))
    mq, mv = mirrored_state(env.cassie.model, qpos, qvel)
    ctrl = np.array(env.physics.ctrl[0])
    env.physics.reset(np.array([1]), mq[None], mv[None], ctrl[None])
    env.state = env._read_state()
    env.episode_length_buf[1] = env.episode_length_buf[0] + config.gait_period_steps // 2
    env.commands[0] = torch.tensor([0.6, 0.3, 0.4])
    env.commands[1] = torch.tensor([0.6, -0.3, -0.4])
    return env


def test_mirrored_joint_state_reflects_every_body(mirrored_pair):
    model = mirrored_pair.cassie.model
    original, mirrored = mirrored_pair.physics.get_data(0), mirrored_pair.physics.get_data(1)
    for body in range(model.nbody):
        twin = model.body(other_side(model.body(body).name)).id
        np.testing.assert_allclose(mirrored.xpos[twin], original.xpos[body] * REFLECT_Y, atol=1e-9, err_msg=model.body(body).name)


def test_mirror_of_observations_is_observation_of_mirrored_state(mirrored_pair):
    obs = mirrored_pair.get_observations()
    assert obs["heights"][0].std() > 0.05  # the sloped plane makes the samples differ
    mirrored = mirror_observations(obs[0:1], ["proprioception", "heights"])
    torch.testing.assert_close(mirrored["proprioception"][0], obs["proprioception"][1], atol=1e-5, rtol=0)
    torch.testing.assert_close(mirrored["heights"][0], obs["heights"][1], atol=1e-4, rtol=0)
    # and the observations are not trivially symmetric: unmirrored they differ
    assert (obs["proprioception"][0] - obs["proprioception"][1]).abs().max() > 0.1
    assert (obs["heights"][0] - obs["heights"][1]).abs().max() > 0.05


def test_mirrored_actions_write_mirrored_pd_targets(mirrored_pair):
    actions = torch.tensor([[0.9, -0.8, 0.5, -1.5, 2.0, -0.2, 0.7, -0.3, 1.0, -2.5]])  # some clip
    mirrored_pair.step(torch.cat([actions, mirror_actions(actions)]))
    ctrl = np.array(mirrored_pair.physics.ctrl)
    motors = [mirrored_pair.cassie.model.actuator(n).id for n in MOTOR_NAMES]
    expected = mirror_actions(torch.as_tensor(ctrl[0, motors])).numpy()
    np.testing.assert_allclose(ctrl[1, motors], expected, atol=1e-6)
    assert np.abs(ctrl[1, motors] - ctrl[0, motors]).max() > 0.1


@pytest.mark.parametrize("kind", [*MIRRORABLE_GROUPS, "actions"])
def test_mirror_is_an_involution_that_moves_entries(kind):
    dim = 10 if kind == "actions" else GROUP_DIMS[kind]
    values = torch.randn(3, 5, dim, generator=torch.Generator().manual_seed(1))
    once = mirror_vector(values, kind)
    torch.testing.assert_close(mirror_vector(once, kind), values)
    if dim > 1:
        assert not torch.allclose(once, values)


def test_mirror_rejects_unknown_groups_and_wrong_sizes():
    obs = TensorDict({"privileged": torch.zeros(2, GROUP_DIMS["privileged"])}, batch_size=[2])
    with pytest.raises(ValueError, match="'privileged'.*no mirror map"):
        mirror_observations(obs, ["privileged"])
    with pytest.raises(ValueError, match="proprioception to mirror must have 44"):
        mirror_vector(torch.zeros(2, 43), "proprioception")
    with pytest.raises(ValueError, match="no mirror map for 'torques'"):
        mirror_vector(torch.zeros(2, 10), "torques")
