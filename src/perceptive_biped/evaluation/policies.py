"""One interface over teacher, baseline, student, random and zero policies for evaluation and play."""

from __future__ import annotations

import argparse
import math
from pathlib import Path

import torch
from tensordict import TensorDict

from perceptive_biped.training import checkpoint as ckpt

BUILTIN = ("random", "zero")
SHIPPED_ORDER = ("student", "teacher", "flat_teacher")
"""Shipped checkpoints under ``checkpoints/``, best first (the demo picks the first present)."""


def shipped_checkpoint_dirs() -> list[Path]:
    """Where shipped checkpoints are looked for: the repository next to this source tree (an
    editable install from a clone), then ``./checkpoints``."""
    repo = Path(__file__).resolve().parents[3] / "checkpoints"
    here = Path.cwd() / "checkpoints"
    return [repo] if repo.resolve() == here.resolve() else [repo, here]


def shipped_policy() -> Path:
    """The best shipped policy checkpoint (``SHIPPED_ORDER``); clear error when none is found."""
    for name in SHIPPED_ORDER:
        for root in shipped_checkpoint_dirs():
            if (root / name / ckpt.CONFIG_FILE).exists():
                return root / name
    searched = [str(root) for root in shipped_checkpoint_dirs()]
    raise ckpt.CheckpointError(f"no shipped policy {SHIPPED_ORDER} found under {searched}; pass --policy CKPT or --policy random")


def margin_argument(text: str) -> float:
    """Parse a command-line ``--pd-target-margin-rad`` [rad]: a finite angle >= 0 (argparse ``type``)."""
    try:
        margin = float(text)
    except ValueError:
        margin = float("nan")
    if not (math.isfinite(margin) and margin >= 0):
        raise argparse.ArgumentTypeError(f"--pd-target-margin-rad must be a finite angle >= 0 [rad], got {text}")
    return margin


def add_pelvis_mass_scale_option(parser: argparse.ArgumentParser) -> None:
    """Add ``--pelvis-mass-scale LOW HIGH`` (the pelvis mass factor's own range; LOW = HIGH pins
    it, every other randomised draw unchanged: ``DomainRandomizationConfig.pelvis_mass_scale``)."""
    parser.add_argument(
        "--pelvis-mass-scale", type=float, nargs=2, metavar=("LOW", "HIGH"),
        help="draw the pelvis mass factor from [LOW, HIGH] (LOW = HIGH pins it); every other draw unchanged",
    )


class EvalPolicy:
    """Deterministic actions for a batch of envs with per-env recurrent state.

    Attributes:
        name: the directory name of a checkpoint, or ``random`` / ``zero``.
        kind: ``teacher``, ``baseline``, ``student``, ``random`` or ``zero``.
        groups: observation groups it needs from the env.
        pd_target_margin_rad: how far [rad] its PD targets may pass the joint limits: that of the
            robot it trained on (:func:`~perceptive_biped.training.checkpoint.pd_target_margin_of`), which evaluation envs reproduce.
    """

    def __init__(
        self, name: str, kind: str, groups: tuple[str, ...], model: torch.nn.Module | None = None, seed: int = 0, pd_target_margin_rad: float = 0.0
    ):
        self.name, self.kind, self.groups, self.model = name, kind, groups, model
        self.pd_target_margin_rad = float(pd_target_margin_rad)
        self._generator = torch.Generator().manual_seed(seed)
        self.device = torch.device("cpu")

    def to(self, device: torch.device | str) -> "EvalPolicy":
        """Run the policy on ``device`` (the env's); returns self."""
        self.device = torch.device(device)
        if self.model is not None:
            self.model.to(self.device)
        return self

    def reset(self, num_envs: int) -> None:
        """Fresh recurrent state for ``num_envs`` envs."""
        if self.model is not None:
            self.model.reset()

    def reset_done(self, dones: torch.Tensor) -> None:
        """Zero the recurrent state of finished envs only."""
        if self.model is not None:
            self.model.reset(dones.long())

    @property
    def last_outputs(self) -> dict[str, torch.Tensor]:
        """The student's last belief outputs (gates, reconstruction); empty for other kinds."""
        return getattr(self.model, "last_outputs", {})

    @torch.inference_mode()
    def act(self, obs: TensorDict) -> torch.Tensor:
        """Actions (N, 10) for observations of every env."""
        n = obs.batch_size[0]
        if self.kind == "zero":
            return torch.zeros(n, 10, device=self.device)
        if self.kind == "random":
            return (torch.randn(n, 10, generator=self._generator) * 0.3).to(self.device)
        return self.model(obs)


def load_eval_policy(spec: str | Path, seed: int = 0) -> EvalPolicy:
    """``random``, ``zero``, a checkpoint directory or a run directory (its latest checkpoint) →
    :class:`EvalPolicy` (clear errors otherwise)."""
    if str(spec) in BUILTIN:
        return EvalPolicy(str(spec), str(spec), ("proprioception",), seed=seed)
    path = Path(spec)
    if not path.is_dir():
        raise ckpt.CheckpointError(f"policy {spec!r} is neither {BUILTIN} nor a checkpoint directory")
    try:
        path = ckpt.resolve_checkpoint(path)  # a run directory → its latest checkpoint
    except ckpt.CheckpointError:
        pass  # load_checkpoint below names what is wrong with this directory
    kind = ckpt.load_checkpoint(path)["config"].get("kind")
    if kind == "student":
        from perceptive_biped.training.distill import load_student

        from perceptive_biped.policies.student import StudentActor

        student, config = load_student(path)
        actor = StudentActor(student).eval()
        return EvalPolicy(path.name, "student", actor.obs_groups_needed, actor, pd_target_margin_rad=ckpt.pd_target_margin_of(config))
    from perceptive_biped.training.trainer import load_policy

    actor, config = load_policy(path)
    return EvalPolicy(path.name, config["kind"], tuple(config["obs_groups"]["actor"]), actor, pd_target_margin_rad=ckpt.pd_target_margin_of(config))
