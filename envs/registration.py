"""Register the minebrake environments with Gymnasium (run on ``import envs``)."""

from __future__ import annotations

from gymnasium.envs.registration import register, registry

#: the one id of the env; its earlier versions are refused with Gymnasium's DeprecatedEnv
ENV_ID = "MineTrainBraking-v2"
MAX_EPISODE_STEPS = 600  # 60 s at the default control step of 0.1 s


def register_envs() -> None:
    """Register ENV_ID (idempotent). Only the latest version is registered, so that
    ``gym.make("MineTrainBraking-v1")`` raises ``gymnasium.error.DeprecatedEnv`` naming it."""
    if ENV_ID in registry:
        return
    register(
        id=ENV_ID,
        entry_point="envs.mine_train_env:MineTrainBrakingEnv",
        vector_entry_point="envs.vector_env:MineTrainBrakingVectorEnv",
        max_episode_steps=MAX_EPISODE_STEPS,
    )


register_envs()
