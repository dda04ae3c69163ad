"""What a run is filed under: its env's label, with the task keys that differ from the
task's defaults (so a run on a changed task is never filed as the task)."""

from __future__ import annotations

from torchrl_varcur.envs.constants import DECOY_DEFAULTS


def env_label(name: str, params: dict | None = None) -> str:
    """``name``, with the decoy keys that differ from the task's defaults, e.g.
    ``PandaReachDecoyDense[delta=0.03]``: runs on a changed task are never filed as the task."""
    changed = [
        f"{k}={_plain_value(v)}"
        for k, v in (params or {}).items()
        if v is not None
        and k in DECOY_DEFAULTS
        and _plain_value(v) != _plain_value(DECOY_DEFAULTS[k])
    ]
    return f"{name}[{','.join(changed)}]" if changed else name


def _plain_value(v):
    return [float(x) for x in v] if isinstance(v, (list, tuple)) else float(v)
