"""Network shapes, parameter counts, recurrent-state handling and ONNX export."""

import numpy as np
import torch
from tensordict import TensorDict

from perceptive_biped.policies.export import StepPolicy, export_onnx, run_onnx, zero_state
import pytest

from perceptive_biped.policies.models import FootHeightEncoder, LocomotionRNNModel, blind_state_from_teacher, widen_actor_state, widened_input_columns

GAUSSIAN = {"class_name": "GaussianDistribution", "init_std": 1.0, "std_type": "log"}


def observations(n=3):
    return TensorDict(
        {"proprioception": torch.randn(n, 44), "heights": torch.randn(n, 636) * 0.1 - 1.0, "privileged": torch.randn(n, 26)},
        batch_size=[n],
    )


def count(module):
    return sum(p.numel() for p in module.parameters())


def test_foot_encoder_is_shared_between_feet_with_the_reference_size():
    encoder = FootHeightEncoder()
    assert count(encoder) == 138_240
    heights = torch.randn(5, 636)
    latent = encoder(heights)
    assert latent.shape == (5, 192)
    torch.testing.assert_close(latent[:, :96], encoder(heights[:, :318].reshape(5, 1, 318)).reshape(5, 96))
    torch.testing.assert_close(latent[:, 96:], encoder(heights[:, 318:].reshape(5, 1, 318)).reshape(5, 96))


def test_teacher_and_baseline_shapes_and_parameter_counts():
    obs = observations()
    teacher = LocomotionRNNModel(obs, {"actor": ["proprioception", "heights"]}, "actor", 10, distribution_cfg=GAUSSIAN)
    baseline = LocomotionRNNModel(obs, {"actor": ["proprioception"]}, "actor", 10, distribution_cfg=GAUSSIAN)
    lstm_teacher = 4 * 256 * (236 + 256) + 8 * 256 + 4 * 256 * 512 + 8 * 256
    assert count(teacher.rnn) == lstm_teacher == 1_032_192
    assert count(teacher) == 138_240 + lstm_teacher + 256 * 10 + 10 + 10  # encoder, LSTM, head, log-std
    assert count(baseline) == 4 * 256 * (44 + 256) + 8 * 256 + 4 * 256 * 512 + 8 * 256 + 2570 + 10
    actions = teacher(obs, stochastic_output=True)
    assert actions.shape == (3, 10) and teacher.get_output_log_prob(actions).shape == (3,)
    assert teacher.rnn.hidden_state[0].shape == (2, 3, 256)


def test_teacher_folds_into_a_blind_actor_that_acts_identically_on_flat_ground():
    obs = observations(5)
    teacher = LocomotionRNNModel(obs, {"actor": ["proprioception", "heights"]}, "actor", 10, distribution_cfg=GAUSSIAN)
    teacher.update_normalization(obs)
    torch.nn.init.orthogonal_(teacher.mlp[0].weight)  # a unit-gain head, so differences are visible
    blind = LocomotionRNNModel(obs, {"actor": ["proprioception"]}, "actor", 10, distribution_cfg=GAUSSIAN)
    blind.load_state_dict(blind_state_from_teacher(teacher.state_dict(), flat_dim=44, pelvis_height_m=0.9))
    flat = obs.clone()
    for _ in range(3):  # a few recurrent steps: the hidden states must stay equal too
        flat["proprioception"] = torch.randn(5, 44)
        flat["heights"] = torch.full((5, 636), -0.9)  # flat ground 0.9 m below the pelvis
        torch.testing.assert_close(blind(flat), teacher(flat), rtol=0, atol=1e-5)
    flat["heights"] = torch.full((5, 636), -0.7)  # other terrain: the teacher sees it, the blind actor does not
    assert not torch.allclose(blind(flat), teacher(flat), atol=1e-3)
    with pytest.raises(ValueError, match="not a teacher actor state"):
        blind_state_from_teacher(blind.state_dict(), flat_dim=44)


def test_a_widened_teacher_acts_as_before_whatever_its_new_input_and_learns_from_it():
    obs = observations(4)
    obs["friction"] = torch.rand(4, 1) + 0.5
    dims = {"proprioception": 44, "friction": 1, "heights": 636}
    old_groups, new_groups = ["proprioception", "heights"], ["proprioception", "friction", "heights"]
    teacher = LocomotionRNNModel(obs, {"actor": old_groups}, "actor", 10, distribution_cfg=GAUSSIAN)
    teacher.update_normalization(obs)
    torch.nn.init.orthogonal_(teacher.mlp[0].weight)  # a unit-gain head, so differences are visible
    wide = LocomotionRNNModel(obs, {"actor": new_groups}, "actor", 10, distribution_cfg=GAUSSIAN)
    state = widen_actor_state(teacher.state_dict(), old_groups, new_groups, dims, torch.tensor([0.8]), torch.tensor([0.17]))
    wide.load_state_dict(state)
    assert state["rnn.rnn.weight_ih_l0"].shape == (1024, 44 + 1 + 192)
    assert torch.equal(state["rnn.rnn.weight_ih_l0"][:, 44], torch.zeros(1024))
    torch.testing.assert_close(state["obs_normalizer._mean"][0, 44], torch.tensor(0.8))
    torch.testing.assert_close(state["obs_normalizer._var"][0, 44], torch.tensor(0.17**2))
    assert torch.equal(state["obs_normalizer._mean"][:, :44], teacher.state_dict()["obs_normalizer._mean"])
    assert torch.equal(state["obs_normalizer.count"], teacher.state_dict()["obs_normalizer.count"])
    for _ in range(3):  # recurrent steps with any friction: same actions and hidden states
        obs["proprioception"], obs["friction"] = torch.randn(4, 44), torch.rand(4, 1) * 3
        torch.testing.assert_close(wide(obs), teacher(obs), rtol=0, atol=1e-6)
    # the new column is a live input: a weight on it changes the actions
    with torch.no_grad():
        wide.rnn.rnn.weight_ih_l0[:, 44] = 1.0
    assert not torch.allclose(wide(obs), teacher(obs), atol=1e-4)


def test_widening_only_adds_flat_groups_in_order():
    dims = {"proprioception": 44, "friction": 1, "privileged": 26, "heights": 636}
    columns, flat = widened_input_columns(["proprioception", "heights"], ["proprioception", "friction", "heights"], dims)
    assert columns == list(range(44)) and flat == 45
    columns, flat = widened_input_columns(["friction", "heights"], ["proprioception", "friction", "heights"], dims)
    assert columns == [44] and flat == 45
    for old, new in (
        (["proprioception", "heights"], ["proprioception", "friction"]),  # the height group dropped
        (["proprioception", "friction", "heights"], ["proprioception", "heights"]),  # narrowed
        (["proprioception", "friction", "heights"], ["friction", "proprioception", "heights"]),  # reordered
    ):
        with pytest.raises(ValueError, match="only widen"):
            widened_input_columns(old, new, dims)


def test_recurrent_state_is_reset_for_finished_envs_only():
    obs = observations(4)
    model = LocomotionRNNModel(obs, {"actor": ["proprioception", "heights"]}, "actor", 10, distribution_cfg=GAUSSIAN)
    model(obs)
    before = tuple(s.clone() for s in model.get_hidden_state())
    model.reset(torch.tensor([0, 1, 0, 1]))
    after = model.get_hidden_state()
    for old, new in zip(before, after):
        assert torch.all(new[:, [1, 3]] == 0)
        torch.testing.assert_close(new[:, [0, 2]], old[:, [0, 2]])


def test_onnx_export_matches_pytorch(tmp_path):
    obs = observations(1)
    groups = {"actor": ["proprioception", "heights"]}
    actor = LocomotionRNNModel(obs, groups, "actor", 10, distribution_cfg=GAUSSIAN).eval()
    actor.obs_normalizer._mean.normal_()  # non-trivial normalisation statistics
    actor.obs_normalizer._std.uniform_(0.5, 2.0)
    import dataclasses

    from perceptive_biped.robot import CassieModelConfig
    from perceptive_biped.training.config import TrainConfig, to_dict

    config = {
        "kind": "teacher",
        "group_dims": {"proprioception": 44, "heights": 636},
        "iteration": 0,
        "env_steps": 0,
        "train_config": to_dict(TrainConfig()),
    }
    onnx_path, metadata_path = export_onnx(actor, config, tmp_path / "policy.onnx")
    step = StepPolicy(actor).eval()
    h, c = zero_state(actor)
    actor.reset()
    for _ in range(5):
        frame = observations(1)
        with torch.no_grad():
            expected = actor(TensorDict({k: frame[k] for k in groups["actor"]}, batch_size=[1]))
            reference, h_next, c_next = step(frame["proprioception"], frame["heights"], h, c)
        torch.testing.assert_close(expected, reference)
        got = run_onnx(onnx_path, {"proprioception": frame["proprioception"].numpy(), "heights": frame["heights"].numpy(), "h_in": h.numpy(), "c_in": c.numpy()})
        np.testing.assert_allclose(got[0], reference.numpy(), atol=1e-5)
        np.testing.assert_allclose(got[1], h_next.numpy(), atol=1e-5)
        h, c = torch.as_tensor(got[1]), torch.as_tensor(got[2])
    import json

    metadata = json.loads(metadata_path.read_text())
    assert metadata["inputs"] == ["proprioception", "heights", "h_in", "c_in"]
    assert metadata["pd_gains"]["kp_nm_per_rad"][:5] == [100.0, 100.0, 88.0, 96.0, 50.0]
    assert len(metadata["normalization"]["mean"]) == 44 and metadata["lstm_state_shape"] == [2, 1, 256]
    action = metadata["action"]
    assert action["pd_target_margin_rad"] == 0.0 and action["target_range_rad"] == action["joint_range_rad"]
    wide = dict(config, train_config=to_dict(dataclasses.replace(TrainConfig(), env=dataclasses.replace(TrainConfig().env, model=CassieModelConfig(pd_target_margin_rad=0.5)))))
    _, wide_path = export_onnx(actor, wide, tmp_path / "wide" / "policy.onnx")
    wide_action = json.loads(wide_path.read_text())["action"]
    np.testing.assert_allclose(wide_action["target_range_rad"], np.asarray(action["joint_range_rad"]) + [-0.5, 0.5])


def test_onnx_export_of_a_teacher_that_reads_friction(tmp_path):
    import json

    from perceptive_biped.training.config import TrainConfig, to_dict

    groups = {"actor": ["proprioception", "friction", "heights"]}
    frame = observations(1)
    frame["friction"] = torch.tensor([[0.6]])
    actor = LocomotionRNNModel(frame, groups, "actor", 10, distribution_cfg=GAUSSIAN).eval()
    actor.obs_normalizer._mean.normal_()
    torch.nn.init.orthogonal_(actor.mlp[0].weight)
    config = {"kind": "teacher", "group_dims": {"proprioception": 44, "friction": 1, "heights": 636}, "iteration": 0, "env_steps": 0}
    config["train_config"] = to_dict(TrainConfig(actor_privileged=("friction",)))
    onnx_path, metadata_path = export_onnx(actor, config, tmp_path / "policy.onnx")
    h, c = zero_state(actor)
    with torch.no_grad():
        expected = actor(TensorDict({k: frame[k] for k in groups["actor"]}, batch_size=[1]))
    got = run_onnx(onnx_path, {**{k: frame[k].numpy() for k in groups["actor"]}, "h_in": h.numpy(), "c_in": c.numpy()})
    np.testing.assert_allclose(got[0], expected.numpy(), atol=1e-5)
    metadata = json.loads(metadata_path.read_text())
    assert metadata["inputs"] == ["proprioception", "friction", "heights", "h_in", "c_in"]
    assert metadata["observation_layout"]["friction"][0]["name"] == "friction_factor"
    assert len(metadata["normalization"]["mean"]) == 45
