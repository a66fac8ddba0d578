"""Benchmark (d), reader: the ``time/*`` rows of an IRL job's metrics.jsonl, per iteration.

Usage: ``python3 bench/irl_times.py METRICS_JSONL [SB3_SECONDS_PER_1000_STEPS]``
(standard library only). Prints one line per iteration, the mean over every
iteration and over iterations 2.. (iteration 1 also holds the 1 000 uniform-random
steps before learning starts), and with the SB3 figure the ratio of a steady
iteration to SB3's 1 000 steps.
"""

from __future__ import annotations

import json
import sys

PHASES = [
    ("time/iteration_s", "iteration"),
    ("time/sac_updates_s", "sac_updates"),
    ("time/sac_phase_s", "sac_phase"),
    ("time/rollouts_s", "rollouts"),
    ("time/critic_s", "critic"),
    ("time/reward_s", "reward"),
    ("time/eval_s", "eval"),
]
GOAL = 2.5


def line(label: str, row: dict[str, float]) -> str:
    parts = [f"{name}={row[tag]:.2f}" if tag in row else f"{name}=-" for tag, name in PHASES]
    return f"stirl {label}: " + " ".join(parts)


def mean(rows: list[dict[str, float]]) -> dict[str, float]:
    out = {}
    for tag, _ in PHASES:
        values = [r[tag] for r in rows if tag in r]
        if values:
            out[tag] = sum(values) / len(values)
    return out


def main() -> int:
    with open(sys.argv[1]) as f:
        rows = [json.loads(text) for text in f if text.strip()]
    # Every time/* row but eval_s is logged at the env step its iteration ended at;
    # eval_s at the step of the policy evaluated, which is the same step.
    ends = [r["step"] for r in rows if r["tag"] == "time/iteration_s"]
    if not ends:
        print("stirl: no time/iteration_s rows", file=sys.stderr)
        return 1
    by_step: dict[int, dict[str, float]] = {s: {} for s in ends}
    for r in rows:
        if r["tag"].startswith("time/") and r["step"] in by_step:
            by_step[r["step"]][r["tag"]] = r["value"]
    iterations = [by_step[s] for s in ends]
    for i, row in enumerate(iterations, 1):
        print(line(f"iteration {i}", row) + " (seconds)")
    print(line(f"mean 1..{len(iterations)}", mean(iterations)))
    steady = iterations[1:] or iterations
    first = 2 if len(iterations) > 1 else 1
    steady_mean = mean(steady)
    print(line(f"mean {first}..{len(iterations)}", steady_mean))
    if len(sys.argv) > 2:
        sb3 = float(sys.argv[2])
        ratio = steady_mean["time/iteration_s"] / sb3
        print(f"ratio stirl_iteration / sb3_1000_steps = {ratio:.2f} (goal <= {GOAL}; iterations {first}..{len(iterations)})")
        print(f"ratio with iteration 1 included = {mean(iterations)['time/iteration_s'] / sb3:.2f}")
    return 0


if __name__ == "__main__":
    sys.exit(main())
