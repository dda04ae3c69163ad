"""A pack split over processes (``processes=P``) against the pack in one process.

References: ``numpy.array_split`` for the parts; the same pack trained in one process (the
same numbers bitwise: a packed seed does not depend on the other seeds of its pack); an
uninterrupted pack for kill and resume; builtins that return, raise or exit for the
process runner.
"""

import json
import logging
import operator
import pathlib
import re
import shutil
import signal
import subprocess
import sys
import time

import numpy as np
import pytest
import torch

from tests import scripts
from tests.test_trainer import ROOT, SMALL, comparable, make_cfg, same_numbers, same_summary
from torchrl_varcur.analysis.collect import collect_runs
from torchrl_varcur.records.files import load_checkpoint
from torchrl_varcur.records.metrics import read_metrics
from torchrl_varcur.trainers import ConfigError, NonFiniteError, VarianceTrainer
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


class Unrebuildable(Exception):
    """Pickles, but its __init__ takes other arguments than its args: unpickling fails."""

    def __init__(self, a, b):
        super().__init__(f"{a} and {b}")


def part_task(kind: str, path: str) -> str:
    """For the runner's tests: sleep then write ``path``, or raise at once."""
    if kind == "slow":
        time.sleep(2)
        pathlib.Path(path).write_text("done")
        return "slow"
    if kind == "unrebuildable":
        raise Unrebuildable(1, 2)
    raise ZeroDivisionError("on purpose")


def flood(seconds: float) -> None:
    """For the interrupt test: log records of 20 kB (several pipe writes each) for
    ``seconds``, 100 a second: a loaded caller keeps up, so that none piles up in memory."""
    end = time.time() + seconds
    while time.time() < end:
        logging.getLogger("flood").warning("x" * 20_000)
        time.sleep(0.01)


def test_run_parts_returns_in_order_and_raises_a_failed_parts_error_after_the_others(tmp_path):
    assert run_parts(operator.add, [(1, 2), (3, 4), (5, 6)]) == [3, 7, 11]
    done = tmp_path / "slow.txt"
    with pytest.raises(ZeroDivisionError) as info:
        run_parts(part_task, [("slow", str(done)), ("raise", ""), ("slow", str(tmp_path / "b"))])
    assert any("raised in part 1 of 3" in note for note in getattr(info.value, "__notes__", []))
    assert done.read_text() == "done"  # the others finished before the error was raised
    # An exception that cannot be rebuilt in the caller arrives as its text.
    with pytest.raises(RuntimeError, match="Unrebuildable: 1 and 2"):
        run_parts(part_task, [("unrebuildable", ""), ("slow", str(tmp_path / "c"))])
    assert (tmp_path / "c").read_text() == "done"
    # A part that ends without a result (its process exits) is named, with its exit code.
    with pytest.raises(PartError, match="part 1 of 2 .* exit code 3"):
        run_parts(eval, [("1 + 1",), ("__import__('os')._exit(3)",)])


def _script(body: str) -> list[str]:
    return [sys.executable, "-c", f"import sys; sys.path.insert(0, {str(ROOT)!r})\n{body}"]


def test_an_interrupted_caller_stops_its_parts_even_while_they_log(tmp_path):
    # The caller takes SIGINT as KeyboardInterrupt whatever disposition or mask it inherits
    # from the test runner: on fresh-clone runs of the whole suite started in the background
    # beside training jobs, the interrupt never arrived ("records seen: True", then "returned
    # without an interrupt": run_parts was fine, the signal was not delivered); a shell
    # without job control starts background commands with SIGINT ignored, and Python keeps
    # an ignored SIGINT ignored. Its root handler writes to /dev/null (force: absl's first
    # log, on importing dm_control, installs a stderr handler that a plain basicConfig would
    # keep). It prints where it got to, so that a failure says which step did not happen.
    body = (
        "import logging, os, signal, threading, time, traceback\n"
        "from tests.test_processes import flood\n"
        "from torchrl_varcur.trainers.processes import run_parts\n"
        "logging.basicConfig(stream=open(os.devnull, 'w'), force=True)\n"
        "signal.signal(signal.SIGINT, signal.default_int_handler)\n"
        "signal.pthread_sigmask(signal.SIG_UNBLOCK, [signal.SIGINT])\n"
        "t0 = time.monotonic()\n"
        "logging_ = threading.Event()\n"
        "class Seen(logging.Handler):\n"
        "    def emit(self, record):\n"
        "        logging_.set()\n"
        "logging.getLogger('flood').addHandler(Seen())\n"
        "def interrupt():\n"  # once the parts are logging, mid-stream
        "    seen = logging_.wait(120)\n"
        "    print(f'records seen: {seen} at {time.monotonic() - t0:.1f} s', flush=True)\n"
        "    time.sleep(2)\n"
        "    os.kill(os.getpid(), signal.SIGINT)\n"
        "threading.Thread(target=interrupt, daemon=True).start()\n"
        "try:\n"
        "    run_parts(flood, [(120,), (120,)])\n"
        "    print('returned without an interrupt', flush=True)\n"
        "except KeyboardInterrupt:\n"
        "    print(f'interrupted, stopped at {time.monotonic() - t0:.0f} s', flush=True)\n"
        "except BaseException:\n"
        "    traceback.print_exc(file=sys.stdout)\n"
        "import multiprocessing\n"
        "print(f'parts left: {len(multiprocessing.active_children())}', flush=True)\n"
    )
    out = subprocess.run(_script(body), capture_output=True, text=True, timeout=150)
    why = (out.returncode, out.stdout, out.stderr[-2000:])
    assert "records seen: True" in out.stdout, why  # interrupted while the parts log
    stopped = re.search(r"interrupted, stopped at (\d+) s", out.stdout)
    assert stopped, why
    # ... and stopped them: well before their 120 s of logging ended by itself.
    assert int(stopped.group(1)) < 80 and "parts left: 0" in out.stdout, why


def test_a_schedulers_signal_to_the_whole_group_is_the_callers_alone(tmp_path):
    # Slurm's --signal reaches every process of the step: the server and the parts ignore
    # it, the caller's handler runs, and the parts' results arrive.
    body = (
        "import os, signal, threading, time\n"
        "from torchrl_varcur.trainers.processes import run_parts\n"
        "got = []\n"
        "signal.signal(signal.SIGUSR2, lambda *a: got.append(1))\n"
        "threading.Timer(7, lambda: os.killpg(os.getpgid(0), signal.SIGUSR2)).start()\n"
        "result = run_parts(time.sleep, [(12,), (12,)])\n"
        "from multiprocessing import forkserver\n"
        "server = forkserver._forkserver._forkserver_pid\n"
        "blocked = signal.SIGUSR2 in signal.pthread_sigmask(signal.SIG_BLOCK, [])\n"
        "print(result, got, os.waitpid(server, os.WNOHANG) == (0, 0), blocked, flush=True)\n"
    )
    out = subprocess.run(
        _script(body), capture_output=True, text=True, timeout=120, start_new_session=True
    )
    # ... and the parts' server is still running (a dead server misreports its parts).
    # (and the caller's own mask is as it was: the signal was its main thread's to take).
    assert out.stdout.strip() == "[None, None] [1] True False", (out.stdout, out.stderr[-2000:])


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


def _descendants(pid: int) -> set[int]:
    children: dict[int, list[int]] = {}
    for stat in pathlib.Path("/proc").glob("[0-9]*/stat"):
        try:
            fields = stat.read_text().rsplit(")", 1)[1].split()
        except OSError:
            continue
        children.setdefault(int(fields[1]), []).append(int(stat.parent.name))
    out, todo = set(), [pid]
    while todo:
        for child in children.get(todo.pop(), []):
            out.add(child)
            todo.append(child)
    return out


def _alive(pid: int) -> bool:
    try:
        state = pathlib.Path(f"/proc/{pid}/stat").read_text().rsplit(")", 1)[1].split()[0]
    except OSError:
        return False
    return state != "Z"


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
    # A re-run finds it complete.
    again = VarianceTrainer(make_cfg(*overrides, "processes=2", "resume=true"), tmp_path / "two")
    assert again.run_state.status == "complete" and len(again.fit()) == 5
    # A complete pack is complete in any split: a sweep re-run with another processes skips it.
    for job, processes in ((tmp_path / "one", 2), (tmp_path / "two", 1)):
        done = VarianceTrainer(make_cfg(*overrides, f"processes={processes}", "resume=true"), job)
        assert done.run_state.status == "complete" and len(done.fit()) == 5
    # An unfinished one resumes only in its own split, named in the refusal.
    for job, other, had in ((tmp_path / "two", 1, 2), (tmp_path / "one", 2, 1)):
        path = seed_run_dir(job, 7) / "summary.json"
        summary = path.read_text()
        path.unlink()
        with pytest.raises(ConfigError, match=f"resume it with processes={had}"):
            VarianceTrainer(make_cfg(*overrides, f"processes={other}", "resume=true"), job)
        path.write_text(summary)
    # A part that left nothing (killed, or failed while building, before its first record)
    # starts afresh beside the others' records, and gives the same runs.
    job = tmp_path / "two"
    for seed in (6, 7):
        shutil.rmtree(seed_run_dir(job, seed))
    (job / "checkpoints" / "pack-6-7.pt").unlink()
    # The analysis lists that part's seeds as failed runs of the job, not as nothing.
    runs = collect_runs(job)[0].set_index("seed")
    assert runs.loc[[6, 7], "status"].tolist() == ["failed", "failed"]
    assert runs.loc[[3, 4, 5], "status"].tolist() == ["complete"] * 3
    again = VarianceTrainer(make_cfg(*overrides, "processes=2", "resume=true"), job)
    assert again.part_resume == [True, False] and again.run_state.status == "resume"
    assert [s["seed"] for s in again.fit()] == [3, 4, 5, 6, 7]
    _same_runs(tmp_path / "one", job, range(3, 8))
    with pytest.raises(AttributeError, match="split over processes"):
        again.runs  # noqa: B018 (the parent holds no runs: its parts did)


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
    first = job / "checkpoints" / "pack-2-3.pt"
    with scripts.started(cmd, cwd=tmp_path) as proc:
        deadline = time.time() + 180
        while not first.exists() and proc.poll() is None and time.time() < deadline:
            time.sleep(0.02)
        started = _descendants(proc.pid)  # its forkserver, the parts, the resource tracker
        proc.kill()  # SIGKILL to the caller only: its parts must stop with it
        proc.wait()
    assert proc.returncode == -signal.SIGKILL, "the job finished before it could be killed"
    assert len(started) >= 3
    deadline = time.time() + 30
    while any(_alive(p) for p in started) and time.time() < deadline:
        time.sleep(0.1)
    assert not any(_alive(p) for p in started), "a part (or its server) outlived the job"
    assert not any((seed_run_dir(job, s) / "summary.json").exists() for s in range(2, 6))
    assert 1 <= load_checkpoint(first)["cycle"] < 6
    resumed = VarianceTrainer(make_cfg(*overrides, "processes=2", "resume=true"), job)
    assert resumed.run_state.status == "resume"
    resumed.fit()
    _same_runs(tmp_path / "ref", job, range(2, 6))


def test_stopped_seeds_of_a_split_pack_fail_it_now_and_on_every_rerun(tmp_path):
    # Every seed stops at its first update (lr 1e38): each part stops all of its own, the
    # job fails as a pack in one process does, naming every seed.
    cfg = ["seed=0", "seeds=4", "processes=2", "ppo.lr=1e38"]
    pack = VarianceTrainer(make_cfg(*cfg), tmp_path / "nan")
    with pytest.raises(NonFiniteError, match="every seed of the pack"):
        pack.fit()
    assert sorted(pack.stopped_seeds) == [0, 1, 2, 3]
    # A complete split pack with one stopped seed (its records edited to say so): a re-run
    # finds it complete and still names the seed, and a part that resumes beside it
    # returns only the finished seeds' summaries.
    job = tmp_path / "edited"
    VarianceTrainer(make_cfg("seed=0", "seeds=4", "processes=2"), job).fit()
    why = "cycle 1: non-finite loss term 'loss_critic' (edited)"
    part = job / "checkpoints" / "pack-0-1.pt"
    state = load_checkpoint(part)
    state["members"][1]["stopped"] = why
    torch.save(state, part)
    summary_path = seed_run_dir(job, 1) / "summary.json"
    summary = json.loads(summary_path.read_text())
    summary_path.write_text(json.dumps({**summary, "complete": False, "stopped": why}))
    again = VarianceTrainer(make_cfg("seed=0", "seeds=4", "processes=2", "resume=true"), job)
    assert again.run_state.status == "complete" and again.stopped_seeds == {1: why}
    # Complete in any split, its stopped seed counted as finished: one process skips it too.
    alone = VarianceTrainer(make_cfg("seed=0", "seeds=4", "resume=true"), job)
    assert alone.run_state.status == "complete"
    for s in (2, 3):  # the other part killed after its last checkpoint, before its files
        (seed_run_dir(job, s) / "summary.json").unlink()
    mixed = VarianceTrainer(make_cfg("seed=0", "seeds=4", "processes=2", "resume=true"), job)
    assert mixed.run_state.status == "resume"
    assert [s["seed"] for s in mixed.fit()] == [0, 2, 3]
    assert mixed.stopped_seeds == {1: why}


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
