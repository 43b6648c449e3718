"""The student's belief encoder/decoder: gates, belief identity, masking, recurrence, learning."""

import pytest
import torch

from tensordict import TensorDict

from perceptive_biped.policies.models import LocomotionRNNModel
from perceptive_biped.policies.student import StudentActor, StudentPolicy, distillation_loss, masked_mse


def batch(t=6, n=3, seed=0):
    g = torch.Generator().manual_seed(seed)
    return torch.randn(t, n, 44, generator=g), torch.randn(t, n, 636, generator=g) * 0.05 - 1.0


def test_shapes_gates_and_parameter_count():
    torch.manual_seed(0)
    student = StudentPolicy()
    p, h = batch()
    out, state = student(p, h)
    assert out["actions"].shape == (6, 3, 10) and out["reconstruction"].shape == (6, 3, 636)
    for gate in ("alpha", "beta"):
        assert torch.all((out[gate] > 0) & (out[gate] < 1))
    count = sum(x.numel() for x in student.parameters())
    assert count == pytest.approx(3.44e6, rel=0.02)  # the reference's ≈ 3.44 M


def test_belief_equals_the_latent_when_alpha_is_one_and_g_b_is_zero():
    student = StudentPolicy()
    with torch.no_grad():
        last_gate, last_belief = student.gate_encoder[-1], student.belief_head[-1]
        last_gate.weight.zero_()
        last_gate.bias.fill_(100.0)  # σ(100) = 1 in float32
        last_belief.weight.zero_()
        last_belief.bias.zero_()
    out, _ = student(*batch())
    assert torch.all(out["alpha"] == 1.0)
    torch.testing.assert_close(out["belief"], out["latent"])


def test_masked_loss_ignores_padding_exactly():
    prediction, target = torch.randn(5, 2, 4), torch.randn(5, 2, 4)
    mask = torch.tensor([[1, 1], [1, 1], [1, 0], [0, 0], [0, 0]])
    loss = masked_mse(prediction, target, mask)
    valid = mask.bool()
    assert loss == pytest.approx(((prediction[valid] - target[valid]) ** 2).mean().item(), rel=1e-6)
    garbage = prediction.clone()
    garbage[~valid] = 1e6
    assert masked_mse(garbage, target, mask) == loss
    with pytest.raises(ValueError, match="no steps"):
        masked_mse(prediction, target, torch.zeros(5, 2))


def test_sequence_and_stepwise_runs_agree_and_reset_touches_finished_envs_only():
    student = StudentPolicy()
    p, h = batch(t=4)
    sequence, _ = student(p, h)
    state = student.initial_state(3)
    for t in range(4):
        step, state = student(p[t], h[t], state)
        torch.testing.assert_close(step["actions"], sequence["actions"][t], atol=1e-5, rtol=1e-5)
    cleared = state.reset(torch.tensor([True, False, False]))
    assert torch.all(cleared.lstm_h[:, 0] == 0) and torch.all(cleared.gru1[:, 0] == 0)
    torch.testing.assert_close(cleared.lstm_c[:, 1:], state.lstm_c[:, 1:])
    with pytest.raises(ValueError, match="noisy heights"):
        student(p[0], h[0, :, :318])


def test_training_lowers_both_losses_and_reconstructs_noise_free_heights():
    torch.manual_seed(0)
    student = StudentPolicy()
    p, clean = batch(t=8, n=4, seed=1)
    target_actions = torch.tanh(p[..., :10])  # a learnable function of the input
    mask = torch.ones(8, 4)
    optimizer = torch.optim.Adam(student.parameters(), lr=1e-3)
    first = None
    for _ in range(60):
        out, _ = student(p, clean)  # noise-free input: the decoder can learn to pass it through
        losses = distillation_loss(out, target_actions, clean, mask)
        first = first or {k: v.item() for k, v in losses.items()}
        optimizer.zero_grad()
        losses["loss"].backward()
        optimizer.step()
    assert losses["action"].item() < 0.5 * first["action"]
    assert losses["reconstruction"].item() < 0.5 * first["reconstruction"]


def test_student_onnx_export_matches_pytorch(tmp_path):
    import numpy as np

    from perceptive_biped.policies.export import StudentStep, export_student_onnx, run_onnx

    torch.manual_seed(1)
    student = StudentPolicy().eval()
    onnx_path, metadata_path = export_student_onnx(student, {"epoch": 0}, tmp_path / "student.onnx")
    step = StudentStep(student)
    state = student.initial_state(1)
    states = [state.gru1, state.gru2, state.lstm_h, state.lstm_c]
    p, h = batch(t=4, n=1)
    for t in range(4):
        with torch.no_grad():
            reference = step(p[t], h[t], *states)
        got = run_onnx(onnx_path, {"proprioception": p[t].numpy(), "noisy_heights": h[t].numpy(), "gru1_in": states[0].numpy(), "gru2_in": states[1].numpy(), "h_in": states[2].numpy(), "c_in": states[3].numpy()})
        for ours, theirs in zip(got, reference):
            np.testing.assert_allclose(ours, theirs.numpy(), atol=1e-5)
        states = [torch.as_tensor(x) for x in got[4:]]
    assert "alpha" in metadata_path.read_text()


def test_student_actor_follows_the_rsl_rl_model_interface():
    torch.manual_seed(0)
    student = StudentPolicy()
    actor = StudentActor(student)
    for name in ("forward", "reset", "get_hidden_state", "detach_hidden_state"):
        assert callable(getattr(LocomotionRNNModel, name)) and callable(getattr(actor, name))
    assert actor.is_recurrent and LocomotionRNNModel.is_recurrent
    p, h = batch(t=3)
    sequence, _ = student(p, h)
    for t in range(3):
        actions = actor(TensorDict({"proprioception": p[t], "noisy_heights": h[t]}, batch_size=[3]))
        torch.testing.assert_close(actions, sequence["actions"][t], atol=1e-5, rtol=1e-5)
    assert torch.all((actor.last_outputs["alpha"] > 0) & (actor.last_outputs["alpha"] < 1))
    before = actor.get_hidden_state()
    actor.reset(torch.tensor([1, 0, 0]))  # rsl_rl passes dones as integers
    after = actor.get_hidden_state()
    assert torch.all(after.lstm_h[:, 0] == 0) and torch.equal(after.gru2[:, 1:], before.gru2[:, 1:])
    actor.detach_hidden_state()
    assert not actor.get_hidden_state().lstm_c.requires_grad
    actor.reset()
    fresh = actor(TensorDict({"proprioception": p[0], "noisy_heights": h[0]}, batch_size=[3]))
    torch.testing.assert_close(fresh, sequence["actions"][0], atol=1e-5, rtol=1e-5)
    with pytest.raises(KeyError, match="noisy_heights"):
        actor(TensorDict({"proprioception": p[0]}, batch_size=[3]))
