"""Recurrent PPO with a left–right mirror loss on the actor (rsl_rl's ``Symmetry`` refuses LSTMs).

The mirror loss (Yu, Turk & Liu 2018) asks the policy to act on a mirrored observation as the
mirror of how it acts on the original: ``‖μ(M_o o) − M_a μ(o)‖²`` over the PPO mini-batch, with
the target side detached, as rsl_rl's own ``Symmetry.compute_loss``. For an LSTM the mirrored
observation *sequence* needs its own hidden state: the mirror of a hidden state is not
defined. :class:`MirrorPPO` therefore runs a second, gradient-free LSTM pass over the mirrored
observations during every rollout, reset with the real one at episode ends, and keeps its value
at the rollout's start. In the update every trajectory that starts at step 0 of the rollout
replays the mirrored sequence from that saved state, and every trajectory that starts after a
reset from zeros, exactly as the original sequences replay from rsl_rl's saved hidden states.

Cost: one extra LSTM step per env step while collecting (no gradient) and one extra actor
forward and backward per mini-batch. ``PPOConfig.mirror_loss_coef = 0`` (the default) builds
rsl_rl's plain ``PPO`` instead, so runs without the loss are unchanged.
"""

from __future__ import annotations

import math

import torch
from rsl_rl.algorithms import PPO
from rsl_rl.storage.rollout_storage import RolloutStorage
from tensordict import TensorDict

from perceptive_biped.env.mirror import check_mirrorable, mirror_actions, mirror_observations

HiddenState = tuple[torch.Tensor, ...]


class RecurrentMirrorLoss:
    """The mirror loss in the slot of rsl_rl's ``PPO.symmetry`` (same interface: no data
    augmentation, ``compute_loss`` once per mini-batch, weighted by ``mirror_loss_coeff``)."""

    use_data_augmentation = False
    use_mirror_loss = True

    def __init__(self, groups: list[str], coefficient: float, num_mini_batches: int):
        self.groups = list(groups)
        self.mirror_loss_coeff = coefficient
        self.num_mini_batches = num_mini_batches
        self._start_states: HiddenState = ()
        self._slices: list[tuple[int, int]] = []
        self._calls = 0

    def augment_batch(self, batch: RolloutStorage.Batch, original_batch_size: int) -> None:
        """No augmentation: mirrored samples enter through the loss alone (PPO's importance ratios
        of mirrored actions would need the mirrored sequences' old log-probabilities)."""

    def prepare(self, dones: torch.Tensor, rollout_start: HiddenState) -> None:
        """Lay out the mirrored pass's initial hidden states for the coming update.

        ``dones`` (T, N, 1) from the rollout storage; ``rollout_start`` the mirrored LSTM state
        (h, c), each (layers, N, hidden), at the rollout's first step. Trajectories are ordered
        env by env and in time within an env, as ``RolloutStorage.recurrent_mini_batch_generator``
        orders them, and mini-batch i takes the trajectories of envs [i·N/M, (i+1)·N/M)."""
        done = dones.squeeze(-1).bool()
        num_envs = done.shape[1]
        starts = torch.zeros_like(done)
        starts[0] = True
        starts[1:] = done[:-1]
        per_env = starts.sum(dim=0)
        first_of_env = torch.cumsum(per_env, 0) - per_env
        total = int(per_env.sum())
        states = []
        for state in rollout_start:
            full = torch.zeros(state.shape[0], total, state.shape[2], dtype=state.dtype, device=state.device)
            full[:, first_of_env] = state
            states.append(full)
        self._start_states = tuple(states)
        bounds = [int(first_of_env[i * num_envs // self.num_mini_batches]) for i in range(self.num_mini_batches)] + [total]
        self._slices = list(zip(bounds[:-1], bounds[1:]))
        self._calls = 0

    def compute_loss(self, actor: torch.nn.Module, batch: RolloutStorage.Batch, original_batch_size: int) -> torch.Tensor:
        """Mean squared difference [unit action²] between the actor's mean action on the mirrored
        trajectories and the mirror of its mean action on the originals (detached).

        Called by ``PPO.update`` right after it ran the actor on ``batch``, whose action mean the
        distribution still holds."""
        mirrored = self.mirrored_action_means(actor, batch)
        target = mirror_actions(actor.distribution.mean.detach())
        if mirrored.shape != target.shape:
            raise RuntimeError(f"mirrored action means {tuple(mirrored.shape)} do not match the batch's {tuple(target.shape)}")
        return torch.nn.functional.mse_loss(mirrored, target)

    def mirrored_action_means(self, actor: torch.nn.Module, batch: RolloutStorage.Batch) -> torch.Tensor:
        """The actor's mean actions (T, envs of the mini-batch, 10) on the mirrored trajectories of
        the next mini-batch, each replayed from its mirrored initial hidden state."""
        if not self._slices:
            raise RuntimeError("RecurrentMirrorLoss.prepare must run before the update")
        first, last = self._slices[self._calls % self.num_mini_batches]
        self._calls += 1
        trajectories = batch.observations.batch_size[1]
        if trajectories != last - first:
            raise RuntimeError(
                f"mini-batch holds {trajectories} trajectories where the mirror layout expects {last - first}: "
                "rsl_rl's recurrent mini-batch order changed"
            )
        hidden = tuple(state[:, first:last].contiguous() for state in self._start_states)
        return actor(mirror_observations(batch.observations, self.groups), masks=batch.masks, hidden_state=hidden)


class MirrorPPO(PPO):
    """rsl_rl PPO for a recurrent :class:`~perceptive_biped.policies.models.LocomotionRNNModel`
    actor plus :class:`RecurrentMirrorLoss` weighted by ``mirror_loss_coef`` (> 0)."""

    def __init__(self, actor, critic, storage, *, mirror_loss_coef: float, **kwargs):
        super().__init__(actor, critic, storage, **kwargs)
        if not (math.isfinite(mirror_loss_coef) and mirror_loss_coef > 0):
            raise ValueError(f"mirror_loss_coef must be a finite number > 0, got {mirror_loss_coef}")
        if not hasattr(actor, "encode") or not isinstance(getattr(actor.rnn, "rnn", None), torch.nn.LSTM):
            raise ValueError(f"MirrorPPO needs an LSTM LocomotionRNNModel actor, got {type(actor).__name__}")
        groups = list(actor.obs_groups)
        check_mirrorable(groups)
        self.symmetry = RecurrentMirrorLoss(groups, mirror_loss_coef, self.num_mini_batches)
        self._mirror_hidden: HiddenState | None = None
        self._mirror_rollout_start: HiddenState | None = None

    def reset_mirror_state(self) -> None:
        """Forget the mirrored pass's hidden state (with the actor's own reset, e.g. on resume)."""
        self._mirror_hidden = None
        self._mirror_rollout_start = None

    def act(self, obs: TensorDict) -> torch.Tensor:
        """PPO's act, after advancing the mirrored hidden state by the mirrored observations."""
        if self.storage.step == 0:
            self._mirror_rollout_start = None if self._mirror_hidden is None else tuple(s.clone() for s in self._mirror_hidden)
        with torch.no_grad():
            encoded = self.actor.encode(mirror_observations(obs, self.symmetry.groups)).unsqueeze(0)
            _, self._mirror_hidden = self.actor.rnn.rnn(encoded, self._mirror_hidden)
        return super().act(obs)

    def process_env_step(self, obs: TensorDict, rewards: torch.Tensor, dones: torch.Tensor, extras: dict) -> None:
        """PPO's step bookkeeping; finished episodes also restart the mirrored hidden state."""
        super().process_env_step(obs, rewards, dones, extras)
        if self._mirror_hidden is not None:
            for state in self._mirror_hidden:
                state[..., dones == 1, :] = 0.0

    def update(self) -> dict[str, float]:
        """PPO's update with the mirror loss (logged as ``symmetry``)."""
        start = self._mirror_rollout_start
        if start is None:  # the rollout began from fresh episodes
            layers, hidden = self.actor.rnn.rnn.num_layers, self.actor.rnn.rnn.hidden_size
            zeros = torch.zeros(layers, self.storage.num_envs, hidden, device=self.storage.dones.device)
            start = (zeros, zeros.clone())
        self.symmetry.prepare(self.storage.dones, start)
        return super().update()
