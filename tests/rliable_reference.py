"""rliable's own numbers for tests/test_rliable_reference.py, run in the side environment that
has rliable (``make rliable-env``: rliable 1.2.0 pins arch 7.2, which needs pandas < 3).

Reads ``{"scores": {variant: [[run x env]]}, "reference": name, "taus": [...]}`` as JSON on
stdin and prints rliable's IQM with its stratified bootstrap CI, probability of improvement
over the reference, and the run-score performance profile with its CI, as JSON.
"""

import json
import sys

import numpy as np
from rliable import library as rly
from rliable import metrics


def main() -> None:
    request = json.load(sys.stdin)
    scores = {k: np.asarray(v, float) for k, v in request["scores"].items()}
    taus = np.asarray(request["taus"], float)
    reps = int(request.get("reps", 2000))
    point, ci = rly.get_interval_estimates(
        scores,
        lambda x: np.array([metrics.aggregate_iqm(x)]),
        reps=reps,
        random_state=np.random.RandomState(0),
    )
    profile, profile_ci = rly.create_performance_profile(scores, taus, reps=reps)
    ref = scores[request["reference"]]
    out = {
        "iqm": {k: float(v[0]) for k, v in point.items()},
        "iqm_ci": {k: [float(v[0, 0]), float(v[1, 0])] for k, v in ci.items()},
        "improvement": {
            k: float(metrics.probability_of_improvement(v, ref))
            for k, v in scores.items()
            if k != request["reference"]
        },
        "profile": {k: v.tolist() for k, v in profile.items()},
        "profile_ci": {k: v.tolist() for k, v in profile_ci.items()},
    }
    json.dump(out, sys.stdout)


if __name__ == "__main__":
    main()
