"""Load a trained actor from a checkpoint (weights only) for deterministic evaluation and export."""

from __future__ import annotations

import warnings
from pathlib import Path

import torch
from rsl_rl.models import MLPModel
from tensordict import TensorDict

from astrostab.config import ConfigError
from astrostab.envs.observations import frame_dims
from astrostab.robot import NUM_JOINTS
from astrostab.train.checkpoint import POLICY_KEYS, CheckpointError, load_checkpoint
from astrostab.train.config import TrainCfg, load_train_cfg, rsl_rl_dict


def dummy_obs(cfg: TrainCfg, batch: int = 1) -> TensorDict:
    """Zero observations with the shapes of `cfg` (sizes the networks)."""
    oc = cfg.env.observations
    actor_dim, critic_dim = frame_dims(oc.goal)
    return TensorDict(
        {
            "actor": torch.zeros(batch, oc.actor_frames * actor_dim),
            "critic": torch.zeros(batch, oc.critic_frames * critic_dim),
        },
        batch_size=[batch],
    )


def build_actor(cfg: TrainCfg) -> MLPModel:
    """The actor network of `cfg`, exactly as rsl_rl builds it for training."""
    return _build(cfg, "actor", NUM_JOINTS)


def build_critic(cfg: TrainCfg) -> MLPModel:
    """The critic network of `cfg`, exactly as rsl_rl builds it for training (diagnostics read it)."""
    return _build(cfg, "critic", 1)


def _build(cfg: TrainCfg, group: str, outputs: int) -> MLPModel:
    kwargs = {k: v for k, v in rsl_rl_dict(cfg)[group].items() if k != "class_name"}
    return MLPModel(dummy_obs(cfg), {"actor": ["actor"], "critic": ["critic"]}, group, outputs, **kwargs)


def load_policy(path: str | Path) -> tuple[MLPModel, TrainCfg, dict]:
    """Actor (eval mode, normalizer included), its training config and the raw checkpoint payload."""
    payload = load_checkpoint(path, POLICY_KEYS)
    filled: list[str] = []
    try:
        cfg = load_train_cfg(payload["config"], filled)
    except ConfigError as e:
        raise CheckpointError(f"checkpoint {path}: stored config is invalid ({e})") from None
    if filled:
        warnings.warn(f"checkpoint {path}: config predates keys {filled}; using their defaults", stacklevel=2)
    actor = build_actor(cfg)
    try:
        actor.load_state_dict(payload["actor_state_dict"])
    except (RuntimeError, KeyError, TypeError) as e:
        first = str(e).strip().splitlines()[0][:160]
        raise CheckpointError(f"checkpoint {path}: actor weights do not fit the architecture ({first})") from None
    actor.eval()
    return actor, cfg, payload


@torch.inference_mode()
def deterministic_actions(actor: MLPModel, obs: TensorDict) -> torch.Tensor:
    """The policy mean (no sampling), as the paper's forward runs use."""
    return actor(obs)
