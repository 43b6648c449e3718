"""Recurrent mirror loss: mirrored sequences replay exactly, the loss trains, configs are checked."""

from __future__ import annotations

import copy
import csv
import dataclasses

import pytest
import torch

from perceptive_biped.env.mirror import mirror_observations
from perceptive_biped.training.config import PPOConfig, preset
from perceptive_biped.training.mirror import MirrorPPO
from perceptive_biped.training.trainer import Trainer


def mirrored_config(coefficient: float = 0.5, episode_length_steps: int = 11):
    """A small teacher (proprioception + heights actor) whose short episodes end inside rollouts."""
    config = preset("default", "teacher")
    return dataclasses.replace(
        config,
        env=dataclasses.replace(config.env, num_envs=6, num_threads=1, episode_length_steps=episode_length_steps),
        ppo=dataclasses.replace(config.ppo, num_steps_per_env=8, num_mini_batches=3, num_learning_epochs=1, mirror_loss_coef=coefficient),
    )


def test_mirrored_trajectories_replay_the_step_by_step_mirrored_pass(tmp_path):
    trainer = Trainer(mirrored_config(), tmp_path, progress=False)
    alg = trainer.alg
    assert isinstance(alg, MirrorPPO)
    groups = alg.symmetry.groups
    assert groups == ["proprioception", "heights"]
    reference_actor = copy.deepcopy(alg.actor)
    obs = trainer.env.get_observations()
    history = []  # (mirrored observations, dones) of every step since the envs' first reset
    steps = alg.storage.num_transitions_per_env
    for rollout in range(3):  # three rollouts of 8 steps over 11-step episodes: starts mid-episode and resets
        if rollout:
            alg.storage.clear()
        with torch.inference_mode():
            for _ in range(steps):
                mirrored = mirror_observations(obs, groups).clone()
                actions = alg.act(obs)
                obs, rewards, dones, extras = trainer.env.step(actions)
                alg.process_env_step(obs, rewards, dones, extras)
                history.append((mirrored, dones.clone()))
    assert alg.storage.dones[:-1].any() and not alg.storage.dones[0].all()

    # independent replay: the actor stepped through every mirrored observation from the start
    expected = []
    with torch.no_grad():
        reference_actor.reset()
        for mirrored, dones in history:
            expected.append(reference_actor(mirrored))
            reference_actor.reset(dones)
    expected = torch.stack(expected[-steps:])

    alg.symmetry.prepare(alg.storage.dones, alg._mirror_rollout_start)
    replayed = []
    with torch.no_grad():
        for batch in alg.storage.recurrent_mini_batch_generator(alg.num_mini_batches, 1):
            replayed.append(alg.symmetry.mirrored_action_means(alg.actor, batch))
    torch.testing.assert_close(torch.cat(replayed, dim=1), expected, atol=1e-5, rtol=1e-5)


def test_mirror_loss_has_gradients_and_is_logged(tmp_path):
    trainer = Trainer(mirrored_config(coefficient=1.0), tmp_path, progress=False)
    trainer.train(total_steps=2 * trainer.steps_per_iteration)
    with open(tmp_path / "progress.csv", newline="") as handle:
        rows = list(csv.DictReader(handle))
    losses = [float(row["loss_symmetry"]) for row in rows]
    assert len(losses) == 2 and all(0 < loss < 10 for loss in losses)

    # one more rollout, then the loss alone: its gradient reaches the LSTM and the encoder
    alg = trainer.alg
    obs = trainer.env.get_observations()
    alg.storage.clear()
    with torch.inference_mode():
        for _ in range(alg.storage.num_transitions_per_env):
            actions = alg.act(obs)
            obs, rewards, dones, extras = trainer.env.step(actions)
            alg.process_env_step(obs, rewards, dones, extras)
    alg.symmetry.prepare(alg.storage.dones, alg._mirror_rollout_start)
    batch = next(alg.storage.recurrent_mini_batch_generator(alg.num_mini_batches, 1))
    alg.actor(batch.observations, masks=batch.masks, hidden_state=batch.hidden_states[0], stochastic_output=True)
    alg.actor.zero_grad()
    alg.symmetry.compute_loss(alg.actor, batch, batch.observations.batch_size[0]).backward()
    assert alg.actor.rnn.rnn.weight_ih_l0.grad.abs().sum() > 0
    assert any(p.grad is not None and p.grad.abs().sum() > 0 for p in alg.actor.foot_encoder.parameters())


def test_a_run_without_the_loss_is_plain_ppo_and_bad_settings_are_refused(tmp_path):
    plain = Trainer(mirrored_config(coefficient=0.0), tmp_path / "plain", progress=False)
    assert type(plain.alg).__name__ == "PPO" and plain.alg.symmetry is None
    with pytest.raises(ValueError, match="mirror_loss_coef must be a finite number >= 0, got -0.1"):
        PPOConfig(mirror_loss_coef=-0.1)
    with pytest.raises(ValueError, match="mirror_loss_coef must be a finite number >= 0, got nan"):
        PPOConfig(mirror_loss_coef=float("nan"))
    friction = Trainer(dataclasses.replace(mirrored_config(), actor_privileged=("friction",)), tmp_path / "friction", progress=False)
    assert isinstance(friction.alg, MirrorPPO) and "friction" in friction.alg.symmetry.groups


def test_a_resumed_mirror_run_keeps_the_loss(tmp_path):
    first = Trainer(mirrored_config(), tmp_path, progress=False)
    first.train(total_steps=first.steps_per_iteration)
    resumed = Trainer(mirrored_config(coefficient=0.0), tmp_path, resume=True, progress=False)  # the saved config wins
    assert isinstance(resumed.alg, MirrorPPO) and resumed.config.ppo.mirror_loss_coef == 0.5
    assert resumed.alg._mirror_hidden is None
    resumed.train(total_steps=2 * first.steps_per_iteration)
    with open(tmp_path / "progress.csv", newline="") as handle:
        assert [float(row["loss_symmetry"]) > 0 for row in csv.DictReader(handle)] == [True, True]
