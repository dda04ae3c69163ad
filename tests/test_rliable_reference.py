"""Our robust aggregates against rliable's own implementation (run in its side environment).

rliable aggregates over tasks (its scores are normalised): our ``pool_envs=True``."""

import json
import os
import pathlib
import subprocess

import numpy as np
import pandas as pd
import pytest

from torchrl_varcur.analysis.robust import (
    improvement_table,
    iqm_table,
    performance_profile,
)

ROOT = pathlib.Path(__file__).resolve().parents[1]
RLIABLE_PYTHON = pathlib.Path(
    os.environ.get("RLIABLE_PYTHON", ROOT / ".venv-rliable" / "bin" / "python")
)


@pytest.fixture(scope="module")
def reference_and_data():
    if not RLIABLE_PYTHON.exists():
        if os.environ.get("CI"):
            pytest.fail(f"CI must run this check: no rliable environment at {RLIABLE_PYTHON}")
        pytest.skip(f"no rliable environment at {RLIABLE_PYTHON} (make rliable-env)")
    rng = np.random.default_rng(3)
    variants = {"original": 0.0, "tv": 0.3, "evad": -0.5}
    runs, envs = 12, ("A", "B")
    scores, rows = {}, []
    for variant, shift in variants.items():
        matrix = rng.normal(shift, 1.0, (runs, len(envs))) + np.array([0.0, 2.0])
        scores[variant] = matrix.tolist()
        for r in range(runs):
            for j, env in enumerate(envs):
                rows.append({"variant": variant, "env": env, "score": matrix[r, j]})
    taus = np.linspace(-2, 4, 13).tolist()
    request = {"scores": scores, "reference": "original", "taus": taus, "reps": 4000}
    out = subprocess.run(
        [str(RLIABLE_PYTHON), str(ROOT / "tests" / "rliable_reference.py")],
        input=json.dumps(request),
        capture_output=True,
        text=True,
        check=True,
    )
    return json.loads(out.stdout), pd.DataFrame(rows), taus


def _close_interval(ours, theirs, width):
    # Bootstrap endpoints differ by resampling noise only (different random streams).
    assert abs(ours[0] - theirs[0]) < 0.15 * width + 1e-9
    assert abs(ours[1] - theirs[1]) < 0.15 * width + 1e-9


def test_iqm_and_its_stratified_bootstrap_ci(reference_and_data):
    ref, data, _ = reference_and_data
    ours = iqm_table(data, "score", reps=4000, pool_envs=True).set_index("variant")
    for variant, value in ref["iqm"].items():
        assert ours.loc[variant, "iqm"] == pytest.approx(value, rel=1e-12)
        low, high = ref["iqm_ci"][variant]
        _close_interval(
            (ours.loc[variant, "ci_low"], ours.loc[variant, "ci_high"]), (low, high), high - low
        )


def test_probability_of_improvement(reference_and_data):
    ref, data, _ = reference_and_data
    ours = improvement_table(data, "score", "original", reps=200, pool_envs=True).set_index(
        "variant"
    )
    for variant, value in ref["improvement"].items():
        assert ours.loc[variant, "p_improvement"] == pytest.approx(value, rel=1e-12)


def test_performance_profile(reference_and_data):
    ref, data, taus = reference_and_data
    ours = performance_profile(data, "score", taus, reps=4000, pool_envs=True)
    for variant, curve in ref["profile"].items():
        mine = ours[ours.variant == variant].sort_values("tau")
        np.testing.assert_allclose(mine.fraction.to_numpy(), curve, rtol=0, atol=1e-12)
        low, high = (np.asarray(c) for c in ref["profile_ci"][variant])
        assert (np.abs(mine.ci_low.to_numpy() - low) <= 0.1).all()
        assert (np.abs(mine.ci_high.to_numpy() - high) <= 0.1).all()
