"""``twin train axangnet|quatnet3d --dataset DIR --out MODEL``: train a learned estimator on a
twin-made dataset (Adam, dropout, early stopping on the validation split), deterministic for
``--seed``; prints one line per epoch on stderr and a summary (or one JSON line) at the end.
"""

from __future__ import annotations

import argparse
import json
import sys
from pathlib import Path
from typing import Any


def register(sub: Any) -> None:
    p = sub.add_parser(
        "train", help="train AxangNet or QuatNet3D on a dataset", description=__doc__
    )
    p.add_argument("kind", choices=("axangnet", "quatnet3d"), help="which network")
    p.add_argument("--dataset", type=Path, required=True, help="directory made by twin dataset")
    p.add_argument("--out", type=Path, required=True, help="model path (writes .pt and .json)")
    p.add_argument("--seed", type=int, default=1, help="training seed (default 1)")
    p.add_argument("--epochs", type=int, default=40, help="most epochs per network (default 40)")
    p.add_argument("--patience", type=int, default=5, help="early-stopping patience (default 5)")
    p.add_argument("--batch-size", type=int, default=16, help="steers per batch (default 16)")
    p.add_argument("--lr", type=float, default=5e-3, help="Adam learning rate (default 5e-3)")
    p.add_argument("--dropout", type=float, default=0.1, help="dropout (default 0.1)")
    p.add_argument(
        "--members",
        type=int,
        default=10,
        help="AxangNet ensemble size, each on a subsampled partition (default 10)",
    )
    p.add_argument(
        "--subsample", type=float, default=0.8, help="share of training steers per member"
    )
    p.add_argument("--threads", type=int, default=1, help="torch CPU threads (default 1)")
    p.add_argument("--json", action="store_true", help="print one JSON object as the last line")
    p.set_defaults(func=main)


def main(args: argparse.Namespace) -> int:
    from components.estimators.learned.train import TrainOptions, train_model

    options = TrainOptions(
        seed=args.seed,
        epochs=args.epochs,
        patience=args.patience,
        batch_size=args.batch_size,
        learning_rate=args.lr,
        dropout=args.dropout,
        members=args.members,
        subsample=args.subsample,
        threads=args.threads,
    )
    result = train_model(
        args.kind,
        args.dataset,
        args.out,
        options,
        progress=lambda line: print(line, file=sys.stderr, flush=True),
    )
    training = result["training"]
    summary = {
        "kind": args.kind,
        "model": result["path"],
        "dataset_hash": result["dataset"]["hash"],
        "wall_time_s": training["wall_time_s"],
        "final_val_loss": training["final_val_loss"],
        "final_val_error_deg": training["final_val_error_deg"],
        "epochs": [r["best_epoch"] for r in training["member_records"]],
    }
    if args.json:
        print(json.dumps(summary))
    else:
        for key, value in summary.items():
            print(f"{key}: {value}")
    return 0
