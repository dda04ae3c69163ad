"""Pre-registered studies (spec section 13): a study's plan as data, and its stages' sweeps."""

from torchrl_varcur.studies.plan import PlanError, StudyPlan, Sweep, VariantPlan, check_checkout

__all__ = ["PlanError", "StudyPlan", "Sweep", "VariantPlan", "check_checkout"]
