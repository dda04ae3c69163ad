"""StageTimer: accumulates time inside wrapped methods and restores them; the training
benchmark's modes run, and its pack mode reports each round against its own floor."""

import functools
import importlib.util
import pathlib
import re
import sys
import time
import types

import pytest

from torchrl_varcur.trainers.profiling import StageTimer

from . import scripts

ROOT = pathlib.Path(__file__).resolve().parents[1]
BENCHMARK = ROOT / "examples" / "benchmark_train.py"


@functools.cache
def benchmark():
    """``examples/benchmark_train.py`` as a module (its helpers, not its ``main``)."""
    spec = importlib.util.spec_from_file_location("benchmark_train", BENCHMARK)
    module = importlib.util.module_from_spec(spec)
    spec.loader.exec_module(module)
    return module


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
    out = scripts.run(
        [
            sys.executable,
            str(BENCHMARK),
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


def test_floor_shares_are_medians_of_each_rounds_share_of_its_own_floor():
    # Hand-computed: 100 frames per cycle; rounds of 1, 1 and 4 s per cycle against floors of
    # 100, 400 and 50 frames/s give per-cycle shares 1.0, 0.25 and 0.5 (median 0.5), where
    # the medians' ratio would be 100 / 1 / 100 = 1.0; whole fits at 50, 50 and 20
    # seed-frames/s give 0.5, 0.125 and 0.4 (median 0.4), where the medians' ratio is 0.5.
    floor_shares = benchmark().floor_shares
    assert floor_shares(100, [1.0, 1.0, 4.0], [50.0, 50.0, 20.0], [100.0, 400.0, 50.0]) == (
        0.5,
        0.4,
    )
    assert floor_shares(300, [2.0], [60.0], [600.0]) == (0.25, 0.1)
    with pytest.raises(ValueError, match="one value per round"):
        floor_shares(100, [1.0, 2.0], [50.0, 50.0], [100.0])
    with pytest.raises(ValueError, match="one value per round"):
        floor_shares(100, [], [], [])


def test_a_rounds_line_gives_a_packs_ratio_to_that_rounds_single_run():
    round_line = benchmark().round_line
    line = round_line(2, "seeds=4  ", 1500.4, 2.5, 500.0)
    assert (
        line
        == "  round 2: seeds=4       1500 seed-frames/s    2.500 s/cycle   3.00 x this round's single run"
    )
    assert round_line(0, "seeds=1  ", 500.0, 1.25, None).endswith("  1.250 s/cycle")


def test_benchmark_pack_mode_reports_each_round_against_its_own_single_run_and_floor():
    # A smoke run of the pack mode, split over 2 processes: each round's lines, and the
    # shares recomputed from them (the printed numbers are rounded, hence the tolerances).
    cmd = [sys.executable, str(BENCHMARK), "--ppo", "fast", "--cycles", "1"]
    cmd += ["--seeds", "1,4", "--processes", "2", "--repeats", "1"]
    out = scripts.run(cmd, capture_output=True, text=True, timeout=600)
    assert out.returncode == 0, out.stderr[-2000:]
    fit = re.compile(
        r"round 0: (seeds=\d+(?: +in 2 processes)?) +(\d+) seed-frames/s +([\d.]+) s/cycle"
        r"(?: +([\d.]+) x this round's single run)?"
    )
    rows = {
        m[1].split()[0] + (" split" if "in" in m[1] else ""): m for m in fit.finditer(out.stdout)
    }
    assert set(rows) == {"seeds=1", "seeds=4", "seeds=4 split"}, out.stdout
    single = float(rows["seeds=1"][2])
    assert rows["seeds=1"][4] is None  # the single run has no ratio to itself
    for name in ("seeds=4", "seeds=4 split"):
        assert float(rows[name][4]) == pytest.approx(float(rows[name][2]) / single, abs=0.01)
    floor = float(re.search(r"round 0: MuJoCo alone +(\d+) frames/s", out.stdout)[1])
    assert re.search(rf"once per round: +{floor:.0f} frames/s \(median; rounds", out.stdout)
    frames = 4 * 16 * 128  # 4 seeds x the fast preset's 16 copies x 128 steps per cycle
    shares = re.findall(
        r"(seeds=4(?: in 2 processes)?) reaches ([\d.]+) of it per training cycle, ([\d.]+) "
        r"over whole fits",
        out.stdout,
    )
    assert [s[0] for s in shares] == ["seeds=4", "seeds=4 in 2 processes"], out.stdout
    for (_, per_cycle, whole), name in zip(shares, ("seeds=4", "seeds=4 split"), strict=True):
        seconds, fps = float(rows[name][3]), float(rows[name][2])
        assert float(per_cycle) == pytest.approx(frames / seconds / floor, abs=0.006)
        assert float(whole) == pytest.approx(fps / floor, abs=0.006)


@pytest.mark.parametrize("sizes", ["4,8", "1,8,4", "1,1,4"])
def test_benchmark_refuses_pack_sizes_that_do_not_start_from_the_single_run(sizes):
    out = scripts.run(
        [sys.executable, str(BENCHMARK), "--seeds", sizes],
        capture_output=True,
        text=True,
        timeout=300,
    )
    assert out.returncode == 2 and "ascending pack sizes from 1" in out.stderr, out.stderr
