"""Export a policy checkpoint to ONNX plus ``metadata.json`` — the deployment contract.

The ONNX graph takes the raw observation groups and the LSTM state and returns the action and the
next state; normalisation and the height offset are inside the graph:

    inputs:  proprioception (1, 44), [heights (1, 636)], h_in (2, 1, 256), c_in (2, 1, 256)
    outputs: actions (1, 10), h_out (2, 1, 256), c_out (2, 1, 256)

Start an episode with zero states. ``metadata.json`` says how to build the inputs and use the
output: observation layouts and units, action → PD target mapping (scale, neutral, clip range),
PD gains, torque limits, rates and joint names.
"""

from __future__ import annotations

import copy
import warnings
from pathlib import Path

import numpy as np
import torch
import torch.nn as nn

from perceptive_biped.env.cassie_env import FRICTION_LAYOUT, PRIVILEGED_LAYOUT, PROPRIOCEPTION_LAYOUT
from perceptive_biped.policies.models import HEIGHT_OFFSET_M, LocomotionRNNModel
from perceptive_biped.robot.cassie import ACTION_SCALE_RAD, MOTOR_NAMES, NEUTRAL_TARGETS_RAD, CassieModel, CassieModelConfig
from perceptive_biped.sensing.pattern import RING_POINTS, RING_RADII_M
from perceptive_biped.training.checkpoint import pd_target_margin_of, write_json_atomic
from perceptive_biped.training.config import TrainConfig, from_dict


class StepPolicy(nn.Module):
    """One deterministic policy step with explicit LSTM state (what ONNX exports)."""

    def __init__(self, actor: LocomotionRNNModel):
        super().__init__()
        self.groups = list(actor.flat_groups) + ([actor.height_group] if actor.height_group else [])
        self.normalizer = copy.deepcopy(actor.obs_normalizer)
        self.foot_encoder = copy.deepcopy(actor.foot_encoder)
        self.lstm = copy.deepcopy(actor.rnn.rnn)
        self.head = copy.deepcopy(actor.mlp)
        self.has_heights = actor.height_group is not None

    def forward(self, *args: torch.Tensor) -> tuple[torch.Tensor, torch.Tensor, torch.Tensor]:
        """``(flat groups…, [heights], h, c)`` → ``(actions, h, c)``."""
        *observations, h, c = args
        flat_count = len(observations) - int(self.has_heights)
        x = self.normalizer(torch.cat(observations[:flat_count], dim=-1))
        if self.has_heights:
            x = torch.cat([x, self.foot_encoder(observations[-1] + HEIGHT_OFFSET_M)], dim=-1)
        out, (h, c) = self.lstm(x.unsqueeze(0), (h, c))
        return self.head(out.squeeze(0)), h, c


def zero_state(actor: LocomotionRNNModel) -> tuple[torch.Tensor, torch.Tensor]:
    """Zero LSTM (h, c) for one env."""
    shape = (actor.rnn.rnn.num_layers, 1, actor.rnn.rnn.hidden_size)
    return torch.zeros(shape), torch.zeros(shape)


def export_onnx(actor: LocomotionRNNModel, config: dict, out_path: Path) -> tuple[Path, Path]:
    """Write ``out_path`` (ONNX) and ``metadata.json`` beside it; returns both paths."""
    out_path = Path(out_path)
    out_path.parent.mkdir(parents=True, exist_ok=True)
    step = StepPolicy(actor).eval()
    dims = config["group_dims"]
    inputs = [torch.zeros(1, dims[g]) for g in step.groups] + list(zero_state(actor))
    input_names = [*step.groups, "h_in", "c_in"]
    _export_atomic(step, tuple(inputs), out_path, input_names, ["actions", "h_out", "c_out"])
    metadata_path = out_path.with_name("metadata.json")
    write_json_atomic(metadata_path, deployment_metadata(actor, config, input_names))
    return out_path, metadata_path


def _export_atomic(module: nn.Module, inputs: tuple, out_path: Path, input_names: list[str], output_names: list[str]) -> None:
    """Trace ``module`` at batch 1 into ``out_path`` (ONNX opset 18) through a temp file and a rename."""
    tmp = out_path.with_name(f".{out_path.name}.tmp")
    with warnings.catch_warnings():
        # The exporter warns that an LSTM traced without h0/c0 inputs breaks at other batch sizes;
        # here the states are graph inputs and the graph is for one robot, so the warning does not apply.
        warnings.filterwarnings("ignore", message="Exporting a model to ONNX with a batch_size other than 1")
        # Shape checks branch on Python ints at trace time; the graph is traced at the one shape it
        # serves, and the ONNX tests compare its outputs with PyTorch's.
        warnings.filterwarnings("ignore", category=torch.jit.TracerWarning, message="Converting a tensor to a Python boolean")
        torch.onnx.export(module, inputs, str(tmp), input_names=input_names, output_names=output_names, opset_version=18, dynamo=False)
    tmp.replace(out_path)


def robot_contract(pd_target_margin_rad: float = 0.0) -> dict:
    """Action → PD-target mapping, motors, PD gains and torque limits, read from the model built
    with the policy's ``pd_target_margin_rad`` [rad] (how far targets may pass the joint limits)."""
    cassie = CassieModel(CassieModelConfig(pd_target_margin_rad=pd_target_margin_rad))
    return {
        "action": {
            "pd_target_rad": "action * scale + neutral, clipped to target_range",
            "scale": ACTION_SCALE_RAD.tolist(),
            "neutral_rad": NEUTRAL_TARGETS_RAD.tolist(),
            "target_range_rad": cassie.indices.target_range_rad.tolist(),
            "joint_range_rad": cassie.indices.joint_range_rad.tolist(),
            "pd_target_margin_rad": pd_target_margin_rad,
        },
        "motors": list(MOTOR_NAMES),
        "pd_gains": {
            "kp_nm_per_rad": cassie.model.actuator_gainprm[:, 0].tolist(),
            "kd_nm_s_per_rad": (-cassie.model.actuator_biasprm[:, 2]).tolist(),
        },
        "torque_limits_nm": cassie.indices.torque_limit_nm.tolist(),
    }


def deployment_metadata(actor: LocomotionRNNModel, config: dict, input_names: list[str]) -> dict:
    """The deployment contract of a policy (JSON-able)."""
    train = from_dict(TrainConfig, config["train_config"])
    layouts = {
        "proprioception": [{"name": n, "size": s, "meaning": m} for n, s, m in PROPRIOCEPTION_LAYOUT],
        "privileged": [{"name": n, "size": s, "meaning": m} for n, s, m in PRIVILEGED_LAYOUT],
        "friction": [{"name": n, "size": s, "meaning": m} for n, s, m in FRICTION_LAYOUT],
        "heights": {
            "meaning": "terrain height minus pelvis height [m], left foot's 318 points then the right's",
            "ring_radii_m": list(RING_RADII_M),
            "ring_points": list(RING_POINTS),
            "angle": "point p of a ring with n points at 2πp/n − 90° from the pelvis heading, centred on the foot body origin",
            "offset_added_in_graph_m": HEIGHT_OFFSET_M,
        },
    }
    normalizer = actor.obs_normalizer
    normalization = None
    if hasattr(normalizer, "_mean"):
        normalization = {
            "groups": list(actor.flat_groups),
            "mean": normalizer.mean.tolist(),
            "std": normalizer.std.tolist(),
            "eps": normalizer.eps,
            "formula": "(x - mean) / (std + eps), applied inside the graph",
        }
    return {
        "format": 1,
        "policy": config["kind"],
        "inputs": input_names,
        "outputs": ["actions", "h_out", "c_out"],
        "lstm_state_shape": [actor.rnn.rnn.num_layers, 1, actor.rnn.rnn.hidden_size],
        "observation_layout": {g: layouts[g] for g in actor.flat_groups + ([actor.height_group] if actor.height_group else []) if g in layouts},
        "normalization": normalization,
        **robot_contract(train.env.model.pd_target_margin_rad),
        "rates_hz": {"policy": train.env.model.policy_hz, "pd": 2000.0, "trained_physics": train.env.model.sim_hz},
        "gait_period_steps": train.env.gait_period_steps,
        "trained": {"iteration": config["iteration"], "env_steps": config["env_steps"]},
    }


def run_onnx(path: Path, feeds: dict[str, np.ndarray]) -> list[np.ndarray]:
    """Evaluate an exported policy with onnxruntime (for checks and deployment tests)."""
    import onnxruntime

    session = onnxruntime.InferenceSession(str(path), providers=["CPUExecutionProvider"])
    return session.run(None, {k: np.asarray(v, dtype=np.float32) for k, v in feeds.items()})


class StudentStep(nn.Module):
    """One student step with explicit GRU and LSTM states (what ONNX exports)."""

    def __init__(self, student: nn.Module):
        super().__init__()
        self.student = copy.deepcopy(student).eval()

    def forward(self, proprioception, noisy_heights, gru1, gru2, h, c):
        """→ actions, reconstruction, alpha, beta and the next states."""
        from perceptive_biped.policies.student import StudentState

        out, state = self.student(proprioception, noisy_heights, StudentState(gru1, gru2, h, c))
        return out["actions"], out["reconstruction"], out["alpha"], out["beta"], state.gru1, state.gru2, state.lstm_h, state.lstm_c


STUDENT_INPUTS = ["proprioception", "noisy_heights", "gru1_in", "gru2_in", "h_in", "c_in"]
STUDENT_OUTPUTS = ["actions", "reconstruction", "alpha", "beta", "gru1_out", "gru2_out", "h_out", "c_out"]


def export_student_onnx(student: nn.Module, config: dict, out_path: Path) -> tuple[Path, Path]:
    """Write the student's ONNX graph (GRU and LSTM states in and out) and ``metadata.json``."""
    out_path = Path(out_path)
    out_path.parent.mkdir(parents=True, exist_ok=True)
    step = StudentStep(student)
    state = student.initial_state(1)
    inputs = (torch.zeros(1, 44), torch.zeros(1, 636) - 1.0, state.gru1, state.gru2, state.lstm_h, state.lstm_c)
    _export_atomic(step, inputs, out_path, STUDENT_INPUTS, STUDENT_OUTPUTS)
    metadata = {
        "format": 1,
        "policy": "student",
        "inputs": STUDENT_INPUTS,
        "outputs": STUDENT_OUTPUTS,
        "state_shapes": {name: list(t.shape) for name, t in zip(STUDENT_INPUTS[2:], inputs[2:])},
        "observation_layout": {
            "proprioception": [{"name": n, "size": s, "meaning": m} for n, s, m in PROPRIOCEPTION_LAYOUT],
            "noisy_heights": "terrain height minus pelvis height [m] from the robot's height map, left foot's 318 points then the right's",
        },
        "normalization": {"proprio_mean": student.proprio_mean.tolist(), "proprio_std": student.proprio_std.tolist(), "inside_graph": True},
        "gates": "alpha (192): trust in the encoded heights; beta (636): trust in each raw sample of the reconstruction",
        **robot_contract(pd_target_margin_of(config)),
        "rates_hz": {"policy": 40.0, "pd": 2000.0},
        "trained": {"epoch": config.get("epoch")},
    }
    metadata_path = out_path.with_name("metadata.json")
    write_json_atomic(metadata_path, metadata)
    return out_path, metadata_path


def export_checkpoint(checkpoint: Path, out_path: Path) -> tuple[Path, Path]:
    """Load a teacher, baseline or student checkpoint directory and export it."""
    from perceptive_biped.training.checkpoint import load_checkpoint
    from perceptive_biped.training.trainer import load_policy

    if load_checkpoint(Path(checkpoint))["config"].get("kind") == "student":
        from perceptive_biped.training.distill import load_student

        student, config = load_student(Path(checkpoint))
        return export_student_onnx(student, config, out_path)
    actor, config = load_policy(Path(checkpoint))
    return export_onnx(actor, config, out_path)
