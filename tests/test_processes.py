"""A pack split over processes (``processes=P``) against the pack in one process.

References: ``numpy.array_split`` for the parts; the same pack trained in one process (the
same numbers bitwise: a packed seed does not depend on the other seeds of its pack); an
uninterrupted pack for kill and resume; builtins that return, raise or exit for the
process runner.
"""

import json
import logging
import operator
import os
import signal
import subprocess
import sys
import time

import numpy as np
import pytest
import torch

from tests.test_trainer import ROOT, SMALL, comparable, make_cfg, same_numbers, same_summary
from torchrl_varcur.records.files import load_checkpoint
from torchrl_varcur.records.metrics import read_metrics
from torchrl_varcur.trainers import ConfigError, VarianceTrainer
from torchrl_varcur.trainers.engines import seed_run_dir
from torchrl_varcur.trainers.processes import PartError, pack_parts, run_parts


@pytest.mark.parametrize(("seeds", "processes"), [(10, 2), (10, 3), (7, 3), (4, 4), (5, 1)])
def test_parts_are_numpys_array_split_of_the_seeds(seeds, processes):
    ours = pack_parts(range(100, 100 + seeds), processes)
    theirs = [list(a) for a in np.array_split(np.arange(100, 100 + seeds), processes)]
    assert ours == theirs
    assert pack_parts(range(10), 3) == [[0, 1, 2, 3], [4, 5, 6], [7, 8, 9]]  # by hand
    with pytest.raises(ValueError, match="cannot split"):
        pack_parts(range(3), 4)


def test_run_parts_returns_in_order_and_raises_a_failed_parts_error_after_the_others():
    assert run_parts(operator.add, [(1, 2), (3, 4), (5, 6)]) == [3, 7, 11]
    with pytest.raises(ZeroDivisionError) as info:
        run_parts(operator.truediv, [(1, 2), (1, 0), (3, 4)])
    assert any("raised in part 1 of 3" in note for note in getattr(info.value, "__notes__", []))
    # A part that ends without a result (its process exits) is named, with its exit code.
    with pytest.raises(PartError, match="part 1 of 2 .* exit code 3"):
        run_parts(eval, [("1 + 1",), ("__import__('os')._exit(3)",)])


def test_a_parts_log_records_reach_the_callers_handlers(caplog):
    with caplog.at_level(logging.INFO):
        run_parts(logging.warning, [("from part %s", "zero"), ("from part %s", "one")])
    messages = sorted(r.getMessage() for r in caplog.records if r.getMessage().startswith("from"))
    assert messages == ["from part one", "from part zero"]


def _params(job, seed):
    state = load_checkpoint(seed_run_dir(job, seed) / "checkpoints" / "last.pt")
    return {key: state[key] for key in ("loss", "optimizer", "env_transform", "torch_rng")}


def _same_runs(job_a, job_b, seeds):
    for seed in seeds:
        rows = [
            comparable(read_metrics(seed_run_dir(j, seed) / "metrics.csv")) for j in (job_a, job_b)
        ]
        assert len(rows[0]) == len(rows[1]) > 0
        for a, b in zip(*rows, strict=True):
            same_numbers(a, b)
        summaries = [
            json.loads((seed_run_dir(j, seed) / "summary.json").read_text()) for j in (job_a, job_b)
        ]
        same_summary(*summaries)
        a, b = (_params(j, seed) for j in (job_a, job_b))
        flat_a = torch.utils._pytree.tree_leaves(a)
        flat_b = torch.utils._pytree.tree_leaves(b)
        assert len(flat_a) == len(flat_b)
        for x, y in zip(flat_a, flat_b, strict=True):
            if isinstance(x, torch.Tensor):
                assert torch.equal(x, y)


def test_a_pack_in_two_processes_is_the_pack_in_one_bitwise(tmp_path):
    overrides = ["variant=evad", "seed=3", "seeds=5", "cycles=3"]
    one = VarianceTrainer(make_cfg(*overrides), tmp_path / "one")
    one.fit()
    two = VarianceTrainer(make_cfg(*overrides, "processes=2"), tmp_path / "two")
    assert two.parts == [[3, 4, 5], [6, 7]] and two.run_state.status == "fresh"
    summaries = two.fit()
    assert [s["seed"] for s in summaries] == [3, 4, 5, 6, 7]
    assert two.stopped_seeds == {}
    _same_runs(tmp_path / "one", tmp_path / "two", range(3, 8))
    checkpoints = sorted(p.name for p in (tmp_path / "two" / "checkpoints").iterdir())
    assert checkpoints == ["pack-3-5.pt", "pack-6-7.pt"]
    # Each seed's record names the job's seeds and its place among them, as in one process.
    for seed in (3, 6):
        record = (seed_run_dir(tmp_path / "two", seed) / "config.yaml").read_text()
        assert record == (seed_run_dir(tmp_path / "one", seed) / "config.yaml").read_text().replace(
            "processes: 1", "processes: 2"
        )
    # A re-run finds it complete; another split is refused, naming the split it had.
    again = VarianceTrainer(make_cfg(*overrides, "processes=2", "resume=true"), tmp_path / "two")
    assert again.run_state.status == "complete" and len(again.fit()) == 5
    with pytest.raises(ConfigError, match="resume it with processes=2"):
        VarianceTrainer(make_cfg(*overrides, "resume=true"), tmp_path / "two")
    with pytest.raises(ConfigError, match="resume it with processes=1"):
        VarianceTrainer(make_cfg(*overrides, "processes=2", "resume=true"), tmp_path / "one")


def test_killed_split_pack_stops_every_part_and_resumes_as_uninterrupted(tmp_path):
    overrides = ["variant=noise", "seed=2", "seeds=4", "cycles=6", "eval_every=2"]
    VarianceTrainer(make_cfg(*overrides), tmp_path / "ref").fit()
    job = tmp_path / "killed"
    cmd = [
        sys.executable,
        str(ROOT / "examples" / "train.py"),
        *SMALL,
        *overrides,
        "processes=2",
        f"hydra.run.dir={job}",
    ]
    proc = subprocess.Popen(cmd, stdout=subprocess.DEVNULL, stderr=subprocess.DEVNULL, cwd=tmp_path)
    first = job / "checkpoints" / "pack-2-3.pt"
    deadline = time.time() + 180
    while not first.exists() and proc.poll() is None and time.time() < deadline:
        time.sleep(0.02)
    os.kill(proc.pid, signal.SIGKILL)  # the caller only: its parts must stop with it
    proc.wait()
    assert proc.returncode == -signal.SIGKILL, "the job finished before it could be killed"
    time.sleep(8)  # far longer than the parts' remaining cycles, had they trained on
    assert not any((seed_run_dir(job, s) / "summary.json").exists() for s in range(2, 6))
    assert 1 <= load_checkpoint(first)["cycle"] < 6
    resumed = VarianceTrainer(make_cfg(*overrides, "processes=2", "resume=true"), job)
    assert resumed.run_state.status == "resume"
    resumed.fit()
    _same_runs(tmp_path / "ref", job, range(2, 6))


def test_impossible_splits_are_refused_before_any_work(tmp_path):
    with pytest.raises(ConfigError, match="processes <= seeds / 2"):
        VarianceTrainer(make_cfg("seeds=3", "processes=2"), tmp_path / "a")
    with pytest.raises(ConfigError, match="processes <= seeds / 2"):
        VarianceTrainer(make_cfg("processes=2"), tmp_path / "b")
    with pytest.raises(ConfigError, match="processes"):
        VarianceTrainer(make_cfg("seeds=4", "processes=0"), tmp_path / "c")
    with pytest.raises(ConfigError, match="is not one of the parts"):
        VarianceTrainer(make_cfg("seeds=4", "processes=2"), tmp_path / "d", part=[0, 2])
    assert not any(tmp_path.iterdir())
