"""The paper's MDP as a batched environment."""

from astrostab.envs.env import AstroEnv

__all__ = ["AstroEnv"]
