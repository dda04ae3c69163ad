"""Where the pack's trainer lived before one trainer held one seed or many: kept for one
release. Use :mod:`torchrl_varcur.trainers.trainer` (``VarianceTrainer`` with ``seeds=K``)
and :mod:`torchrl_varcur.trainers.engines` (``SeedPack``)."""

from torchrl_varcur.trainers.engines import SeedPack, seed_run_dir
from torchrl_varcur.trainers.trainer import PackedPPOTrainer


def pack_seeds(cfg) -> list[int]:
    """The seeds of a pack: ``seed, seed + 1, ..., seed + seeds - 1``."""
    return [cfg.seed + k for k in range(cfg.seeds)]


__all__ = ["PackedPPOTrainer", "SeedPack", "pack_seeds", "seed_run_dir"]
