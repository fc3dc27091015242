"""The clairvoyant QMDP expert: it reads the true maps and plans with the true POMDP (the demonstrator)."""

from .clairvoyant import ClairvoyantExpert, ExpertConfig, true_kernel, true_reward

__all__ = ["ExpertConfig", "ClairvoyantExpert", "true_kernel", "true_reward"]
