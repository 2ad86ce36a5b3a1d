"""Train a learned registrator on synthetic pairs generated on the fly.

    .venv/bin/python scripts/train_learned.py --model deepgmr --config configs/train_deepgmr.yaml
    .venv/bin/python scripts/train_learned.py --model rpmnet --config configs/train_rpmnet.yaml \
        --out runs/train/rpmnet --resume --set time_budget_s=300

Writes into the output folder: last.pt (resumable), best.pt (best validation loss; copy it to
fusion/registration/learned/weights/<model>.pt to make it the default), log.csv, curves.png,
train_config.yaml. A held-out validation set (fixed seed) is scored every `val_every` steps.
"""

from __future__ import annotations

import argparse
import json
import logging
import sys
from pathlib import Path


def main(argv: list[str] | None = None) -> int:
    """Parse arguments, train, print the summary; returns the exit status."""
    ap = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawTextHelpFormatter)
    ap.add_argument("--model", required=True, choices=["deepgmr", "rpmnet"])
    ap.add_argument("--config", type=Path, default=None, help="training YAML (default: built-in)")
    ap.add_argument("--out", type=Path, default=None, help="output folder (default: out_dir)")
    ap.add_argument("--resume", action="store_true", help="continue from <out>/last.pt")
    ap.add_argument(
        "--set",
        action="append",
        default=[],
        metavar="KEY=VALUE",
        help="override a config key (YAML value), e.g. --set time_budget_s=300",
    )
    ap.add_argument("-q", "--quiet", action="store_true", help="no progress bar")
    args = ap.parse_args(argv)
    logging.basicConfig(level=logging.INFO, format="%(levelname)s %(name)s: %(message)s")

    from fusion.errors import FusionError
    from fusion.optional import optional_import
    from fusion.progress import set_progress

    set_progress(not args.quiet)
    try:
        optional_import("torch", "learned", "training a learned registrator")
        from fusion.registration.learned.train_config import load_train_config
        from fusion.registration.learned.training import train

        cfg = load_train_config(args.config, args.model, args.set)
        out = args.out or Path(cfg.out_dir)
        summary = train(cfg, out, resume=args.resume)
    except FusionError as exc:
        print(f"error: {exc}", file=sys.stderr)
        return exc.exit_code
    print(json.dumps(summary, indent=2))
    print(f"checkpoints, log.csv and curves.png in {out}")
    return 0


if __name__ == "__main__":
    sys.exit(main())
