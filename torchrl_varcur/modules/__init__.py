"""Policy and value networks for the trainer: the thesis' Beta policy and tanh MLPs."""

from torchrl_varcur.modules.distributions import ScaledBeta
from torchrl_varcur.modules.models import make_actor, make_critic

__all__ = ["ScaledBeta", "make_actor", "make_critic"]
