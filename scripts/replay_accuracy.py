"""The replay (analysis.engine.replay) against solve_ivp with events, and its speed.

Usage: ``python scripts/replay_accuracy.py``. Prints, for the seeded random
events of ``tests/analysis/test_replay.py`` (6 per law case, 6 s windows at
h = 0.1 s, θ = 0.3 s), the largest follower-position and minimum-gap
differences at several sub-step counts, then the time of 1,000 events.
"""

from __future__ import annotations

import sys
import time
from pathlib import Path

import numpy as np

sys.path.insert(0, str(Path(__file__).resolve().parents[1]))

from tests.analysis.test_replay import ISO, LENGTH, H, N, _events, _reference, _replay  # noqa: E402

CASES = {
    "bounds": (1, {"demand_bounds": ISO}, None),
    "bounds + set speed": (2, {"demand_bounds": ISO, "desired_speed": 22.0}, None),
    "unbounded": (3, {}, None),
    "bounds, max-braking": (4, {"demand_bounds": ISO}, -5.0),
}


def main() -> None:
    for name, (seed, law, u_b) in CASES.items():
        ev = _events(seed)
        refs = []
        for e in range(len(ev["v0"])):
            mode = "linear" if u_b is None else "max-braking"
            ref, cutin = _reference(ev, e, mode=mode, max_braking=-5.0 if u_b is None else u_b, **law)
            ts = np.linspace(ev["switch"][e] * H, N * H, 3001)
            gaps = np.array([cutin.state(np.array([t]))[0][0] - ref(t)[0] - LENGTH for t in ts])
            refs.append((ref, gaps.min()))
        for q in (5, 10, 20):
            out = _replay(ev, max_braking=u_b, substeps=q, **law)
            dp = max(np.abs(np.array([r(t) for t in out.times])[:, 0] - out.follower[e, :, 0]).max()
                     for e, (r, _) in enumerate(refs))  # fmt: skip
            dg = max(abs(out.min_gap[e] - g) for e, (_, g) in enumerate(refs))
            print(f"{name:22s} substeps {q:2d}: max |Δp_f| {dp:.1e} m, max |Δ min gap| {dg:.1e} m")
    ev = _events(7, n_events=334)
    ev = {k: (v.subset(np.arange(1000) % 334) if k == "sets" else np.resize(v, (1000,) + np.shape(v)[1:]))
          for k, v in ev.items()}  # fmt: skip
    for q in (5, 10):
        t0 = time.perf_counter()
        _replay(ev, demand_bounds=ISO, desired_speed=30.0, substeps=q)
        print(f"1,000 events, 6 s at h = 0.1 s, substeps {q}: {time.perf_counter() - t0:.2f} s")


if __name__ == "__main__":
    main()
