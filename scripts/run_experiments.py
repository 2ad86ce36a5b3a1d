"""Run an experiments file: scenes × variants × repetitions, resumable (finished runs skip).

Usage: .venv/bin/python scripts/run_experiments.py configs/experiments/objects.yaml
Then:  .venv/bin/python scripts/aggregate_report.py configs/experiments/objects.yaml
"""

from __future__ import annotations

import argparse
import logging
import sys

from fusion.errors import FusionError
from fusion.experiments import run_experiments


def main() -> int:
    ap = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawTextHelpFormatter)
    ap.add_argument("experiments", help="the experiments YAML")
    args = ap.parse_args()
    logging.basicConfig(level=logging.INFO, format="%(message)s")
    try:
        counts = run_experiments(args.experiments)
    except FusionError as exc:
        print(f"run_experiments: error: {exc}", file=sys.stderr)
        return exc.exit_code
    print(
        f"{counts['total']} runs: {counts['ran']} ran, {counts['skipped']} already complete, "
        f"{counts['failed']} failed"
    )
    return 1 if counts["failed"] else 0


if __name__ == "__main__":
    sys.exit(main())
