"""Where a training cycle's time goes: wall time inside chosen methods of live objects.

Cheaper than ``torch.profiler`` (which records every ATen call and slows a loop of tiny ops
several-fold): each wrapped method costs two ``perf_counter`` calls.
"""

from __future__ import annotations

import collections
import functools
import time


class StageTimer:
    """Accumulates the wall time spent in instance methods wrapped with :meth:`wrap`.

    ``totals`` lists the labels in the order they were wrapped. Use as a context manager:
    leaving it restores the original methods.

    Examples:
        >>> import types
        >>> obj = types.SimpleNamespace(work=lambda: sum(range(1000)))
        >>> with StageTimer() as timer:
        ...     timer.wrap(obj, "work", "work")
        ...     _ = obj.work()
        >>> timer.calls["work"]
        1
    """

    def __init__(self):
        self.totals: dict[str, float] = collections.defaultdict(float)
        self.calls: dict[str, int] = collections.defaultdict(int)
        self._wrapped: list[tuple[object, str, bool]] = []

    def wrap(self, obj, name: str, label: str, when=None) -> None:
        """Time ``obj.name(...)`` under ``label``; ``when(*args)`` False skips the call's time."""
        inner = getattr(obj, name)
        self.totals.setdefault(label, 0.0)

        @functools.wraps(inner)
        def timed(*args, **kwargs):
            if when is not None and not when(*args, **kwargs):
                return inner(*args, **kwargs)
            start = time.perf_counter()
            try:
                return inner(*args, **kwargs)
            finally:
                self.totals[label] += time.perf_counter() - start
                self.calls[label] += 1

        self._wrapped.append((obj, name, name in vars(obj)))
        setattr(obj, name, timed)

    def restore(self) -> None:
        """Put the original methods back (newest first)."""
        while self._wrapped:
            obj, name, had_own = self._wrapped.pop()
            original = getattr(obj, name).__wrapped__
            if had_own:
                setattr(obj, name, original)
            else:
                delattr(obj, name)

    def __enter__(self) -> StageTimer:
        return self

    def __exit__(self, *exc) -> None:
        self.restore()


def time_trainer_stages(trainer, timer: StageTimer) -> None:
    """Wrap a :class:`~torchrl_varcur.trainers.trainer.VarianceTrainer`'s stages (its
    engine's, one seed or a pack): env step (physics, transforms), policy, estimate, update.

    The policy's time counts only its calls on the training env's batch (the collector's),
    not the evaluation env's.
    """
    engine = trainer.engine
    env = engine.env
    timer.wrap(env, "step_and_maybe_reset", "env step (all)")
    timer.wrap(env.base_env, "_step", "  Panda env (IK, physics, observation)")
    timer.wrap(env.base_env, "_step_physics", "    of which MuJoCo physics")
    timer.wrap(env.transform, "_step", "  TorchRL transforms")

    batch = env.batch_size
    timer.wrap(
        engine.policy,  # the actor, or a pack's batched policy
        "forward",
        "policy inference",
        when=lambda td, *a, **k: td.batch_size == batch,
    )
    timer.wrap(engine, "estimate", "estimators (GAE + variance)")
    timer.wrap(engine, "optimise", "update (ClipPPOVarianceLoss + Adam)")
