"""StageTimer: accumulates time inside wrapped methods and restores them; the training
benchmark's modes run, and its pack mode reports each round against its own floor."""

import functools
import importlib.util
import operator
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


def stub_pack_costs(monkeypatch, fits, floors):
    """The benchmark module with its fits, floor and stock pipeline replaced: ``fits`` maps
    seeds (or "K split") to an iterator of (seed-frames/s, s/cycle), ``floors`` iterates the
    floors (its module-level names are patched, so ``pack_costs`` sees the stubs)."""
    bt = benchmark()

    def app_config(overrides):
        seeds = int(next(o for o in overrides if o.startswith("seeds=")).split("=")[1])
        split = any(o.startswith("processes=") for o in overrides)
        ppo = types.SimpleNamespace(frames_per_cycle=100)
        return types.SimpleNamespace(seeds=seeds, split=split, num_envs=2, ppo=ppo)

    def ours(cfg):
        fps, per_cycle = next(fits[cfg.seeds])
        return fps, {"env step (all)": per_cycle / 2}, per_cycle

    def ours_in_processes(cfg):
        assert cfg.split
        return next(fits[f"{cfg.seeds} split"])

    monkeypatch.setattr(bt, "app_config", app_config)
    monkeypatch.setattr(bt, "ours", ours)
    monkeypatch.setattr(bt, "ours_in_processes", ours_in_processes)
    monkeypatch.setattr(bt, "physics_floor", lambda cfg, seeds, threads: next(floors))
    monkeypatch.setattr(bt, "stock", lambda cfg, parallel: (50.0, 0.0, 0.0))
    monkeypatch.setattr(bt, "run_parts", lambda *args: None)
    return bt


def test_pack_costs_sets_each_round_against_its_own_single_run_and_floor(monkeypatch, capsys):
    # pack_costs with its fits, floor and stock pipeline replaced by values that differ in
    # each round, so that a ratio to another round's single run, the medians' ratio for a
    # share, or a floor one round late would each print other numbers (hand-computed below).
    fits = {  # seeds -> (seed-frames/s, s/cycle) of the warm-up (seeds=1 only), then each round
        1: iter([(1.0, 9.0), (100.0, 1.0), (400.0, 0.5)]),
        4: iter([(300.0, 2.0), (600.0, 1.0)]),
        "4 split": iter([(500.0, 1.0), (800.0, 0.8)]),
    }
    bt = stub_pack_costs(monkeypatch, fits, iter([1000.0, 3000.0]))
    bt.pack_costs(["ppo=x"], [1, 4], False, 2, repeats=2, processes=2)
    out = capsys.readouterr().out
    for line in [
        "  round 0: seeds=1        100 seed-frames/s    1.000 s/cycle\n",
        "  round 0: seeds=4        300 seed-frames/s    2.000 s/cycle   3.00 x this round's single run\n",
        "  round 0: seeds=4   in 2 processes      500 seed-frames/s    1.000 s/cycle   5.00 x this round's single run\n",
        "  round 0: MuJoCo alone     1000 frames/s\n",
        "  round 1: seeds=4        600 seed-frames/s    1.000 s/cycle   1.50 x this round's single run\n",
        "  round 1: seeds=4   in 2 processes      800 seed-frames/s    0.800 s/cycle   2.00 x this round's single run\n",
        "  round 1: MuJoCo alone     3000 frames/s\n",
        # The table: medians of the rounds (single 250, stock 50), as before.
        "      4            450      1.80     9.00    1.500                         3.12      ",
        "once per round:     2000 frames/s (median; rounds 1000-3000)\n",
        # 4 seeds x 100 frames: per cycle 400 / 2 / 1000 = 0.2 and 400 / 1 / 3000 = 0.133
        # (median 0.167; the medians' ratio, 400 / 1.5 / 2000, would be 0.13); whole fits
        # 0.3 and 0.2 (0.25; the medians' ratio 0.225).
        "  seeds=4 reaches 0.17 of it per training cycle, 0.25 over whole fits\n",
        # Split: 0.4 and 0.167 (0.28); whole fits 0.5 and 0.267 (0.38).
        "  seeds=4 in 2 processes reaches 0.28 of it per training cycle, 0.38 over whole fits\n",
        # The breakdown is the last round's.
        "  seconds per cycle of seeds=4, last round (1.000; physics summed over threads):\n",
        "    env step (all)                                    0.500  ( 50%)\n",
    ]:
        assert line in out, f"{line!r} not in:\n{out}"
    assert not any(map(operator.length_hint, fits.values()))  # every fit was made, once


def test_pack_costs_of_the_single_run_alone_prices_no_floor(monkeypatch, capsys):
    fits = {1: iter([(1.0, 9.0), (100.0, 1.0), (400.0, 0.5)])}
    bt = stub_pack_costs(monkeypatch, fits, iter([]))  # a floor's call would raise
    bt.pack_costs(["ppo=x"], [1], False, 2, repeats=2)
    out = capsys.readouterr().out
    assert "      1            250      1.00     5.00    0.750" in out, out
    assert "MuJoCo alone" not in out and "share" not in out, out
    assert "  seconds per cycle of seeds=1, last round (0.500;" in out, out  # still broken down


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
        fps = float(rows[name][2])
        # The printed ratio is rounded to 0.005; recomputed from fps and single, each rounded
        # to 0.5, it may differ by up to ratio x (0.5 / fps + 0.5 / single) more.
        bound = 0.005 + fps / single * (0.5 / fps + 0.5 / single) + 1e-9
        assert float(rows[name][4]) == pytest.approx(fps / single, abs=bound)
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
        # Printed to 0.005; s/cycle rounded to 0.0005, fps and the floor to 0.5.
        share = frames / seconds / floor
        bound = 0.005 + share * (0.0005 / seconds + 0.5 / floor) + 1e-9
        assert float(per_cycle) == pytest.approx(share, abs=bound)
        bound = 0.005 + fps / floor * (0.5 / fps + 0.5 / floor) + 1e-9
        assert float(whole) == pytest.approx(fps / floor, abs=bound)


@pytest.mark.parametrize("sizes", ["4,8", "1,8,4", "1,1,4", "1,2.5"])
def test_benchmark_refuses_pack_sizes_that_do_not_start_from_the_single_run(sizes):
    out = scripts.run(
        # Small settings, so that a missing refusal fails fast instead of benchmarking.
        [sys.executable, str(BENCHMARK), "--ppo", "fast", "--cycles", "1", "--repeats", "1"]
        + ["--seeds", sizes],
        capture_output=True,
        text=True,
        timeout=300,
    )
    assert out.returncode == 2 and "ascending pack sizes from 1" in out.stderr, out.stderr


def test_benchmark_refuses_zero_rounds():
    cmd = [sys.executable, str(BENCHMARK), "--ppo", "fast", "--cycles", "1", "--repeats", "0"]
    out = scripts.run(cmd + ["--seeds", "1,2"], capture_output=True, text=True, timeout=300)
    assert out.returncode == 2 and "at least 1 round" in out.stderr, out.stderr
