"""What made a run's numbers besides its config: the code's commit and the machine.

Float kernels differ between CPUs (oneDNN/MKL pick AVX2 or AVX-512 code paths, FMA
contracts differently), so a run repeats bit for bit only on the same CPU type with the
same thread counts, and the same code. Every attempt that trains a run (the first, and each
resume) records :func:`provenance`; ``summary.json`` lists them under ``provenance``.
"""

from __future__ import annotations

import datetime
import pathlib
import platform
import subprocess
import sys

NOT_A_CHECKOUT = "not a git checkout"
#: What makes the numbers, relative to the checkout's root (as a study's checkout check).
CODE_PATHS = (":/torchrl_varcur", ":/examples", ":/conf", ":/pyproject.toml")


def code_version(path=None) -> dict:
    """``{"commit": <sha>, "dirty": bool}`` of the git checkout holding ``path`` (default:
    this package's source), or ``{"commit": "not a git checkout", "dirty": None}``.

    ``dirty`` is true when the code (:data:`CODE_PATHS`) differs from the commit's: a
    tracked file changed, or an untracked, unignored one is there (``git status
    --porcelain``); records and docs written beside it do not count.
    """
    where = pathlib.Path(path) if path is not None else pathlib.Path(__file__).resolve().parent

    def git(*args):
        return subprocess.run(
            ["git", "-C", str(where), *args], capture_output=True, text=True, timeout=30
        )

    try:
        head = git("rev-parse", "HEAD")
        if head.returncode != 0:
            return {"commit": NOT_A_CHECKOUT, "dirty": None}
        status = git("status", "--porcelain", "--", *CODE_PATHS)
    except (OSError, subprocess.SubprocessError):
        return {"commit": NOT_A_CHECKOUT, "dirty": None}
    return {"commit": head.stdout.strip(), "dirty": bool(status.stdout.strip())}


def cpu_model() -> str:
    """The CPU's model name (``/proc/cpuinfo`` on Linux, else ``platform.processor()``)."""
    try:
        for line in pathlib.Path("/proc/cpuinfo").read_text().splitlines():
            if line.startswith("model name"):
                return line.split(":", 1)[1].strip()
    except OSError:
        pass
    return platform.processor() or "unknown"


def provenance(cfg, cycle: int = 0) -> dict:
    """This attempt's code and machine: commit and dirty flag, command line, CPU model and
    SIMD level as torch sees it (``torch.backends.cpu.get_cpu_capability()``), torch's
    intra-op threads, the env's physics threads, Python, platform, host, the cycle it
    started at and when (UTC)."""
    import torch

    return {
        **code_version(),
        "command": [pathlib.Path(sys.argv[0]).name, *sys.argv[1:]] if sys.argv else [],
        "cpu": cpu_model(),
        "cpu_capability": torch.backends.cpu.get_cpu_capability(),
        "torch_threads": torch.get_num_threads(),
        "physics_threads": int(cfg.env.num_threads),
        "python": platform.python_version(),
        "platform": platform.platform(),
        "host": platform.node(),
        "start_cycle": int(cycle),
        "started": datetime.datetime.now(datetime.timezone.utc).isoformat(timespec="seconds"),
    }
