"""Teacher and baseline networks as rsl_rl models.

* :class:`FootHeightEncoder` — 318 → 256 → 160 → 96 with LeakyReLU, one set of weights shared by
  both feet, so the two feet give a 192-d latent (the paper's "200" is a typo).
* :class:`LocomotionRNNModel` — an rsl_rl ``RNNModel`` whose RNN input is the normalised flat
  groups (proprioception, and privileged for a critic) concatenated with the foot latent of the
  ``heights`` group when that group is routed to it. The teacher actor is this model on
  (proprioception, heights) with a 2 × 256 LSTM and a linear head to 10 action means with a learned
  log-std; the blind baseline is the same on proprioception alone. The paper's recurrent critic is
  the same class with one output.

Heights are fed as ``heights + HEIGHT_OFFSET_M`` (≈ 0 on flat ground at standing height): a fixed
offset, recorded in the export metadata, instead of running statistics.
"""

from __future__ import annotations

import torch
import torch.nn as nn
from rsl_rl.models import RNNModel
from rsl_rl.modules import EmpiricalNormalization, HiddenState
from tensordict import TensorDict

from perceptive_biped.sensing import HEIGHT_POINTS_PER_FOOT

HEIGHT_OFFSET_M = 1.0
"""Added to height samples before the encoder (they are ≈ −1 m on flat ground)."""
HEIGHT_GROUPS = ("heights", "noisy_heights")


class FootHeightEncoder(nn.Module):
    """Shared per-foot MLP: (…, 2, 318) heights → (…, 2 × latent) foot latents."""

    def __init__(self, points: int = HEIGHT_POINTS_PER_FOOT, hidden: tuple[int, ...] = (256, 160), latent: int = 96):
        super().__init__()
        layers: list[nn.Module] = []
        width = points
        for size in (*hidden, latent):
            layers += [nn.Linear(width, size), nn.LeakyReLU()]
            width = size
        self.net = nn.Sequential(*layers[:-1])  # linear output layer
        self.points, self.latent = points, latent
        for module in self.net:
            if isinstance(module, nn.Linear):  # the reference's orthogonal init, gain √2
                nn.init.orthogonal_(module.weight, gain=2**0.5)
                nn.init.zeros_(module.bias)

    def forward(self, heights: torch.Tensor) -> torch.Tensor:
        """Encode flattened (…, 2·points) or (…, 2, points) heights [m, already offset]."""
        feet = heights.reshape(*heights.shape[:-1], 2, self.points) if heights.shape[-1] != self.points else heights
        return self.net(feet).flatten(-2)


class LocomotionRNNModel(RNNModel):
    """rsl_rl RNN model with a foot height encoder in front of the recurrent core.

    Args (beyond rsl_rl's ``RNNModel``):
        head_hidden_dims: hidden layers between the RNN and the output; ``()`` is the paper's
            linear head.
        encoder_hidden_dims, foot_latent_dim: the foot encoder's shape.
    """

    def __init__(
        self,
        obs: TensorDict,
        obs_groups: dict[str, list[str]],
        obs_set: str,
        output_dim: int,
        head_hidden_dims: tuple[int, ...] | list[int] = (),
        activation: str = "elu",
        obs_normalization: bool = True,
        distribution_cfg: dict | None = None,
        rnn_type: str = "lstm",
        rnn_hidden_dim: int = 256,
        rnn_num_layers: int = 2,
        encoder_hidden_dims: tuple[int, ...] | list[int] = (256, 160),
        foot_latent_dim: int = 96,
    ) -> None:
        groups = list(obs_groups[obs_set])
        self.height_group = next((g for g in groups if g in HEIGHT_GROUPS), None)
        self.flat_groups = [g for g in groups if g not in HEIGHT_GROUPS]
        if sum(g in HEIGHT_GROUPS for g in groups) > 1:
            raise ValueError(f"a model takes one height group, got {groups}")
        if not self.flat_groups:
            raise ValueError(f"a model needs at least one flat observation group besides heights, got {groups}")
        self.flat_dim = sum(obs[g].shape[-1] for g in self.flat_groups)
        self.foot_latent_dim = foot_latent_dim if self.height_group else 0
        super().__init__(
            obs,
            obs_groups,
            obs_set,
            output_dim,
            hidden_dims=tuple(head_hidden_dims) or (rnn_hidden_dim,),
            activation=activation,
            obs_normalization=obs_normalization,
            distribution_cfg=distribution_cfg,
            rnn_type=rnn_type,
            rnn_hidden_dim=rnn_hidden_dim,
            rnn_num_layers=rnn_num_layers,
        )
        self.obs_normalizer = EmpiricalNormalization(self.flat_dim) if obs_normalization else nn.Identity()
        self.foot_encoder = (
            FootHeightEncoder(HEIGHT_POINTS_PER_FOOT, tuple(encoder_hidden_dims), foot_latent_dim) if self.height_group else None
        )
        if not head_hidden_dims:
            # the paper's head: one linear layer from the LSTM output (rsl_rl's MLP needs a hidden layer)
            out = self.mlp[-1].out_features
            self.mlp = nn.Sequential(nn.Linear(rnn_hidden_dim, out))
            nn.init.orthogonal_(self.mlp[0].weight, gain=0.01 if distribution_cfg else 1.0)
            nn.init.zeros_(self.mlp[0].bias)
            if self.distribution is not None:
                self.distribution.init_mlp_weights(nn.Sequential(self.mlp[0], nn.Identity()))

    def _get_obs_dim(self, obs: TensorDict, obs_groups: dict[str, list[str]], obs_set: str) -> tuple[list[str], int]:
        groups = list(obs_groups[obs_set])
        for group in groups:
            if obs[group].dim() != 2:
                raise ValueError(f"observation group {group!r} must be 2-D (N, D), got {tuple(obs[group].shape)}")
        return groups, self.flat_dim + 2 * self.foot_latent_dim

    def encode(self, obs: TensorDict) -> torch.Tensor:
        """RNN input: normalised flat groups ⊕ foot latents (…, flat_dim + 2·latent)."""
        flat = self.obs_normalizer(torch.cat([obs[g] for g in self.flat_groups], dim=-1))
        if self.foot_encoder is None:
            return flat
        return torch.cat([flat, self.foot_encoder(obs[self.height_group] + HEIGHT_OFFSET_M)], dim=-1)

    def get_latent(self, obs: TensorDict, masks: torch.Tensor | None = None, hidden_state: HiddenState = None) -> torch.Tensor:
        """Encoder and normaliser, then the RNN (rollout mode without masks, batch mode with)."""
        return self.rnn(self.encode(obs), masks, hidden_state).squeeze(0)

    def update_normalization(self, obs: TensorDict) -> None:
        """Update running statistics of the flat groups."""
        if self.obs_normalization:
            self.obs_normalizer.update(torch.cat([obs[g] for g in self.flat_groups], dim=-1))  # type: ignore

    def as_onnx(self, verbose: bool = False) -> nn.Module:  # pragma: no cover - replaced by policies.export
        """Refuse rsl_rl's exporter, which does not know the height encoder; see ``policies.export``."""
        raise NotImplementedError("use perceptive_biped.policies.export for ONNX export")


def blind_state_from_teacher(teacher_state: dict[str, torch.Tensor], flat_dim: int, pelvis_height_m: float = 1.0) -> dict[str, torch.Tensor]:
    """Fold a teacher actor's weights into a blind (baseline) actor's state dict.

    On flat ground the height samples are all ``-pelvis_height_m`` [m], so the foot latent is a
    constant vector ``c``; its contribution ``W_latent @ c`` to the first LSTM layer's input
    gates is moved into that layer's input bias and the latent columns are dropped. The result
    acts exactly like the teacher on flat ground with the pelvis at ``pelvis_height_m``, a
    blind warm start that carries no terrain information (flat heights have none).

    Args:
        teacher_state: ``state_dict()`` of a teacher :class:`LocomotionRNNModel`.
        flat_dim: width of the normalised flat (proprioception) input the blind actor takes.
        pelvis_height_m: pelvis height above the flat ground the latent is evaluated at [m].
    """
    encoder_keys = {k: v for k, v in teacher_state.items() if k.startswith("foot_encoder.")}
    weight_ih = teacher_state["rnn.rnn.weight_ih_l0"]
    if not encoder_keys or weight_ih.shape[1] <= flat_dim:
        raise ValueError(
            f"not a teacher actor state: need foot_encoder.* weights and an LSTM input wider than flat_dim={flat_dim}, "
            f"got input width {weight_ih.shape[1]}"
        )
    weights = sorted((int(k.split(".")[2]), v) for k, v in encoder_keys.items() if k.endswith(".weight"))
    widths = [v.shape[0] for _, v in weights]
    points, hidden, latent_per_foot = weights[0][1].shape[1], tuple(widths[:-1]), widths[-1]
    if weight_ih.shape[1] != flat_dim + 2 * latent_per_foot:
        raise ValueError(f"teacher LSTM input width {weight_ih.shape[1]} != flat_dim {flat_dim} + 2 x latent {latent_per_foot}")
    encoder = FootHeightEncoder(points, hidden, latent_per_foot)
    encoder.load_state_dict({k.removeprefix("foot_encoder."): v for k, v in encoder_keys.items()})
    with torch.no_grad():
        flat_heights = torch.full((1, 2 * points), -pelvis_height_m + HEIGHT_OFFSET_M)
        latent = encoder(flat_heights)[0]
    state = {k: v.clone() for k, v in teacher_state.items() if not k.startswith("foot_encoder.")}
    state["rnn.rnn.weight_ih_l0"] = weight_ih[:, :flat_dim].clone()
    state["rnn.rnn.bias_ih_l0"] = teacher_state["rnn.rnn.bias_ih_l0"] + weight_ih[:, flat_dim:] @ latent
    return state


def widened_input_columns(old_groups: list[str], new_groups: list[str], group_dims: dict[str, int]) -> tuple[list[int], int]:
    """Where each RNN input column of an actor on ``old_groups`` lands in one on ``new_groups``.

    ``new_groups`` must be ``old_groups`` with flat groups added (same height group, old order
    kept). The RNN input is the flat groups in order, then the foot latents (unchanged in width).
    Returns the new column index of every old flat column and the width of the new flat input (the
    latents follow it, so old latent column ``k`` lands at that width + ``k``). Raises ValueError
    naming both lists otherwise.
    """
    old_flat = [g for g in old_groups if g not in HEIGHT_GROUPS]
    new_flat = [g for g in new_groups if g not in HEIGHT_GROUPS]
    old_heights = [g for g in old_groups if g in HEIGHT_GROUPS]
    positions = [new_flat.index(g) if g in new_flat else -1 for g in old_flat]
    if old_heights != [g for g in new_groups if g in HEIGHT_GROUPS] or -1 in positions or positions != sorted(positions):
        raise ValueError(
            f"can only widen an actor by adding flat observation groups: {old_groups} -> {new_groups} "
            "(same height group, the old groups in their old order)"
        )
    return flat_group_columns(new_groups, old_flat, group_dims), sum(group_dims[g] for g in new_flat)


def flat_group_columns(groups: list[str], names: list[str], group_dims: dict[str, int]) -> list[int]:
    """RNN input column indices of the flat groups ``names`` in an actor reading ``groups``.

    The RNN input is the flat groups in ``groups``' order (each ``group_dims[g]`` wide), then the
    foot latents. Raises ValueError naming a group of ``names`` that is not a flat group of ``groups``.
    """
    starts, offset = {}, 0
    for group in (g for g in groups if g not in HEIGHT_GROUPS):
        starts[group], offset = offset, offset + group_dims[group]
    missing = [g for g in names if g not in starts]
    if missing:
        raise ValueError(f"groups {missing} are not flat input groups of an actor on {groups} (flat ones: {list(starts)})")
    return [starts[g] + k for g in names for k in range(group_dims[g])]


def widen_actor_state(
    state: dict[str, torch.Tensor],
    old_groups: list[str],
    new_groups: list[str],
    group_dims: dict[str, int],
    added_mean: torch.Tensor,
    added_std: torch.Tensor,
) -> dict[str, torch.Tensor]:
    """An actor state on ``old_groups`` widened to ``new_groups`` (:func:`widened_input_columns`).

    The new inputs get zero weights in the first LSTM layer, so the widened actor acts exactly as
    the old one until training gives them weight; their normaliser statistics start at
    ``added_mean`` and ``added_std`` (one value per added column, in the added groups' order, in
    the inputs' units), the old statistics and their count are kept.
    """
    columns, new_flat_dim = widened_input_columns(old_groups, new_groups, group_dims)
    weight_ih = state["rnn.rnn.weight_ih_l0"]
    old_flat_dim = len(columns)
    latent_dim = weight_ih.shape[1] - old_flat_dim
    every_column = columns + [new_flat_dim + k for k in range(latent_dim)]
    out = {k: v.clone() for k, v in state.items()}
    out["rnn.rnn.weight_ih_l0"] = widen_columns(weight_ih, every_column, new_flat_dim + latent_dim)
    added = [k for k in range(new_flat_dim) if k not in set(columns)]
    if len(added_mean) != len(added) or len(added_std) != len(added):
        raise ValueError(f"need a mean and a std for each of the {len(added)} added input columns, got {len(added_mean)} and {len(added_std)}")
    if "obs_normalizer._mean" in state:
        for name, fill in (("_mean", added_mean), ("_var", added_std.square()), ("_std", added_std)):
            key = f"obs_normalizer.{name}"
            widened = widen_columns(state[key], columns, new_flat_dim)
            widened[:, added] = fill.to(widened.dtype)
            out[key] = widened
    return out


def widen_columns(matrix: torch.Tensor, columns: list[int], width: int) -> torch.Tensor:
    """A copy of 2-D ``matrix`` with its columns moved to ``columns`` of a zero matrix ``width`` wide."""
    out = torch.zeros(matrix.shape[0], width, dtype=matrix.dtype, device=matrix.device)
    out[:, columns] = matrix
    return out
