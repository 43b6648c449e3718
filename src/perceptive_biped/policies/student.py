"""The student: recurrent attention belief encoder/decoder (Miki et al. 2022, as the reference builds it).

For proprioception p and noisy heights ñ = (ñ_l, ñ_r), every step:

    l_e          = [f_e(ñ_l), f_e(ñ_r)]                   shared foot encoder, 192
    h1, h2       = GRU_1([p, l_e]), GRU_2(h1)               two stacked GRUs of 192
    α            = σ(g_a(h2))                             encoder gate, 192
    b            = α ⊙ l_e + g_b(h2)                      belief, 192
    β            = σ(g_c([h1, h2]))                       decoder gate, 636
    reconstruction = β ⊙ ñ + g_d([h1, h2])                 clean heights, 636
    action       = Linear(LSTM_2×256([p, b]))             10

g_a, g_b: 192 → 192 → 192 → 192; g_c, g_d: 384 → 512 → 512 → 636 (LeakyReLU). The gates are
returned with every step so users can see when the policy distrusts its heights (α → 0 means
the belief ignores the encoded samples). Heights enter with the same fixed offset as the
teacher's (``HEIGHT_OFFSET_M``); the reconstruction is in the same offset units.
"""

from __future__ import annotations

import dataclasses

import torch
import torch.nn as nn

from perceptive_biped.env.cassie_env import HEIGHTS_DIM, NUM_ACTIONS, PROPRIOCEPTION_DIM
from perceptive_biped.policies.models import HEIGHT_OFFSET_M, FootHeightEncoder


def mlp(sizes: tuple[int, ...]) -> nn.Sequential:
    """Linear layers with LeakyReLU between them (none after the last)."""
    layers: list[nn.Module] = []
    for i, (width, size) in enumerate(zip(sizes[:-1], sizes[1:])):
        layers.append(nn.Linear(width, size))
        if i < len(sizes) - 2:
            layers.append(nn.LeakyReLU())
    return nn.Sequential(*layers)


@dataclasses.dataclass
class StudentState:
    """Recurrent state of the student: the two belief GRUs and the policy LSTM, (layers, N, H)."""

    gru1: torch.Tensor
    gru2: torch.Tensor
    lstm_h: torch.Tensor
    lstm_c: torch.Tensor

    def reset(self, done: torch.Tensor) -> "StudentState":
        """Zero the state of envs where ``done`` (N,) is true; others untouched."""
        keep = (~done.bool()).to(self.gru1.dtype)[None, :, None]
        return StudentState(self.gru1 * keep, self.gru2 * keep, self.lstm_h * keep, self.lstm_c * keep)


class StudentPolicy(nn.Module):
    """Belief encoder/decoder + policy LSTM operating on sequences (T, N, ·) or single steps (N, ·)."""

    def __init__(self, belief_dim: int = 192, policy_hidden: int = 256, policy_layers: int = 2):
        super().__init__()
        self.encoder = FootHeightEncoder()
        latent = 2 * self.encoder.latent
        if belief_dim != latent:
            raise ValueError(f"belief_dim must equal the foot latent size {latent}, got {belief_dim}")
        self.gru1 = nn.GRU(PROPRIOCEPTION_DIM + latent, belief_dim)
        self.gru2 = nn.GRU(belief_dim, belief_dim)
        self.gate_encoder = mlp((belief_dim, belief_dim, belief_dim, belief_dim))  # g_a
        self.belief_head = mlp((belief_dim, belief_dim, belief_dim, belief_dim))  # g_b
        self.gate_decoder = mlp((2 * belief_dim, 512, 512, HEIGHTS_DIM))  # g_c
        self.decoder = mlp((2 * belief_dim, 512, 512, HEIGHTS_DIM))  # g_d
        self.policy = nn.LSTM(PROPRIOCEPTION_DIM + belief_dim, policy_hidden, num_layers=policy_layers)
        self.action_head = nn.Linear(policy_hidden, NUM_ACTIONS)
        self.register_buffer("proprio_mean", torch.zeros(PROPRIOCEPTION_DIM))
        self.register_buffer("proprio_std", torch.ones(PROPRIOCEPTION_DIM))

    def initial_state(self, num_envs: int) -> StudentState:
        """Zero recurrent state for ``num_envs`` envs."""
        device = self.proprio_mean.device
        belief = self.gru1.hidden_size
        return StudentState(
            torch.zeros(1, num_envs, belief, device=device),
            torch.zeros(1, num_envs, belief, device=device),
            torch.zeros(self.policy.num_layers, num_envs, self.policy.hidden_size, device=device),
            torch.zeros(self.policy.num_layers, num_envs, self.policy.hidden_size, device=device),
        )

    def set_normalization(self, mean: torch.Tensor, std: torch.Tensor) -> None:
        """Fix the proprioception normalisation (e.g. the teacher's statistics)."""
        self.proprio_mean.copy_(mean)
        self.proprio_std.copy_(std.clamp(min=1e-3))

    def forward(
        self, proprioception: torch.Tensor, noisy_heights: torch.Tensor, state: StudentState | None = None
    ) -> tuple[dict[str, torch.Tensor], StudentState]:
        """Run the student over (T, N, ·) sequences, or one (N, ·) step.

        Returns ``actions`` (…, 10), ``reconstruction`` (…, 636, heights in metres),
        ``belief`` (…, 192) and the gates ``alpha`` (…, 192) and ``beta`` (…, 636), and the new state.
        """
        single = proprioception.dim() == 2
        if single:
            proprioception, noisy_heights = proprioception[None], noisy_heights[None]
        if proprioception.shape[-1] != PROPRIOCEPTION_DIM or noisy_heights.shape[-1] != HEIGHTS_DIM:
            raise ValueError(
                f"student expects proprioception (…, {PROPRIOCEPTION_DIM}) and noisy heights (…, {HEIGHTS_DIM}), "
                f"got {tuple(proprioception.shape)} and {tuple(noisy_heights.shape)}"
            )
        state = state or self.initial_state(proprioception.shape[1])
        p = (proprioception - self.proprio_mean) / self.proprio_std
        heights = noisy_heights + HEIGHT_OFFSET_M
        latent = self.encoder(heights)
        h1, gru1 = self.gru1(torch.cat([p, latent], dim=-1), state.gru1)
        h2, gru2 = self.gru2(h1, state.gru2)
        alpha = torch.sigmoid(self.gate_encoder(h2))
        belief = alpha * latent + self.belief_head(h2)
        both = torch.cat([h1, h2], dim=-1)
        beta = torch.sigmoid(self.gate_decoder(both))
        reconstruction = beta * heights + self.decoder(both) - HEIGHT_OFFSET_M
        out, (lstm_h, lstm_c) = self.policy(torch.cat([p, belief], dim=-1), (state.lstm_h, state.lstm_c))
        outputs = {
            "actions": self.action_head(out),
            "reconstruction": reconstruction,
            "belief": belief,
            "latent": latent,
            "alpha": alpha,
            "beta": beta,
        }
        if single:
            outputs = {k: v[0] for k, v in outputs.items()}
        return outputs, StudentState(gru1, gru2, lstm_h, lstm_c)


def masked_mse(prediction: torch.Tensor, target: torch.Tensor, mask: torch.Tensor) -> torch.Tensor:
    """Mean squared error over valid steps only: ``mask`` (T, N) is 1 on real steps, 0 on padding."""
    weights = mask.to(prediction.dtype)[..., None]
    count = weights.sum() * prediction.shape[-1]
    if count == 0:
        raise ValueError("masked_mse: the mask selects no steps")
    return ((prediction - target) ** 2 * weights).sum() / count


def distillation_loss(outputs: dict[str, torch.Tensor], teacher_actions: torch.Tensor, clean_heights: torch.Tensor, mask: torch.Tensor, reconstruction_weight: float = 0.5) -> dict[str, torch.Tensor]:
    """Action MSE + ``reconstruction_weight`` · reconstruction MSE, padded steps excluded."""
    action = masked_mse(outputs["actions"], teacher_actions, mask)
    reconstruction = masked_mse(outputs["reconstruction"], clean_heights, mask)
    return {"loss": action + reconstruction_weight * reconstruction, "action": action, "reconstruction": reconstruction}


class StudentActor(nn.Module):
    """The student behind rsl_rl's actor-model interface, so evaluation, play and rsl_rl algorithms
    treat it like the teacher and baseline models.

    ``forward(obs)`` takes a TensorDict with ``proprioception`` (N, 44) and ``noisy_heights``
    (N, 636) and returns actions (N, 10), keeping the recurrent state inside (reset per env with
    :meth:`reset`). The last step's belief outputs (``alpha``, ``beta``, ``reconstruction`` …) stay
    in :attr:`last_outputs` so the attention can be inspected.
    """

    is_recurrent: bool = True
    obs_groups_needed = ("proprioception", "noisy_heights")

    def __init__(self, student: StudentPolicy):
        super().__init__()
        self.student = student
        self.obs_groups = list(self.obs_groups_needed)
        self.hidden_state: StudentState | None = None
        self.last_outputs: dict[str, torch.Tensor] = {}

    def forward(self, obs, masks: torch.Tensor | None = None, hidden_state: StudentState | None = None, stochastic_output: bool = False) -> torch.Tensor:
        """Deterministic actions for one step (N, ·) or a sequence (T, N, ·) of observations.

        ``stochastic_output`` is accepted for interface compatibility; the student is deterministic.
        """
        missing = [g for g in self.obs_groups_needed if g not in obs.keys()]
        if missing:
            raise KeyError(f"student needs observation groups {self.obs_groups_needed}, missing {missing}")
        state = hidden_state if hidden_state is not None else self.hidden_state
        proprioception = obs["proprioception"]
        if state is not None and state.gru1.shape[1] != proprioception.shape[-2]:
            state = None  # a new batch size: start fresh rather than mix envs
        outputs, new_state = self.student(proprioception, obs["noisy_heights"], state)
        if hidden_state is None:
            self.hidden_state = new_state
        self.last_outputs = outputs
        return outputs["actions"]

    def reset(self, dones: torch.Tensor | None = None, hidden_state: StudentState | None = None) -> None:
        """Zero the recurrent state of envs where ``dones`` is true (all envs when ``None``)."""
        if hidden_state is not None:
            self.hidden_state = hidden_state
        elif dones is None or self.hidden_state is None:
            self.hidden_state = None
        else:
            self.hidden_state = self.hidden_state.reset(dones)

    def get_hidden_state(self) -> StudentState | None:
        """The recurrent state (two GRUs and the LSTM)."""
        return self.hidden_state

    def detach_hidden_state(self, dones: torch.Tensor | None = None) -> None:
        """Detach the state from the graph (truncated BPTT), zeroing finished envs when given."""
        if self.hidden_state is None:
            return
        state = StudentState(*(getattr(self.hidden_state, f.name).detach() for f in dataclasses.fields(StudentState)))
        self.hidden_state = state.reset(dones) if dones is not None else state
