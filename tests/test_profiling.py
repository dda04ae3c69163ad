"""StageTimer: accumulates time inside wrapped methods and restores them."""

import pathlib
import time
import types

from torchrl_varcur.trainers.profiling import StageTimer


class Worker:
    def work(self, seconds):
        time.sleep(seconds)
        return seconds


def test_stage_timer_accumulates_and_restores():
    worker = Worker()
    original = worker.work
    ns = types.SimpleNamespace(step=lambda n: n + 1)
    original_step = ns.step
    with StageTimer() as timer:
        timer.wrap(worker, "work", "work")
        timer.wrap(ns, "step", "big steps", when=lambda n: n > 10)
        assert worker.work(0.02) == 0.02 and worker.work(0.01) == 0.01
        assert ns.step(1) == 2 and ns.step(20) == 21
    assert timer.calls == {"work": 2, "big steps": 1}
    assert list(timer.totals) == ["work", "big steps"]  # the order they were wrapped in
    assert timer.totals["work"] >= 0.03  # sleep never returns early
    # Class methods come back as the class's, instance attributes as themselves.
    assert "work" not in vars(worker) and worker.work == original
    assert ns.step is original_step


def test_benchmark_train_prices_variants():
    # A smoke run of the benchmark's variant mode (its numbers are not checked: timing).
    import sys

    from . import scripts

    root = pathlib.Path(__file__).resolve().parents[1]
    out = scripts.run(
        [
            sys.executable,
            str(root / "examples" / "benchmark_train.py"),
            "--ppo",
            "fast",
            "--cycles",
            "1",
            "--variants",
            "original,tdv",
            "--repeats",
            "1",
        ],
        capture_output=True,
        text=True,
        timeout=300,
    )
    assert out.returncode == 0, out.stderr[-2000:]
    assert "tdv" in out.stdout and "x original" in out.stdout
