"""Is the extruder surrogates' error at the H shape's designs the paper's window MLP's blind spot, or the data's?

    python experiments/extruder_surrogate_blind_spot.py [--results results/extruder-path-fast] [--seed 0]
                                                       [--encoder RUN_DIR] [--epochs 12] [--out runs/blind-spot]

Trains a surrogate of a wholly different kind on the same data as the reproduce directory's: a
two-layer bidirectional GRU that reads the whole design path (its point increments, so it is
translation-invariant like the leash) and predicts every fiber point's offset. The window MLP sees
30 points either side of a point; the GRU sees the whole path. Prints both surrogates' validation
mean squared error, then, at the seed's encoder's designs for the three shapes over 12 turns,
each one's squared error against the fiber the leash lays and the Chamfer distance it predicts,
beside the true one. If the GRU misses the H as the window MLP does, the error comes from designs
neither has seen, not from the window. The GRU is trained by the library's ``fit_surrogate`` (Adam
1e-3 decayed 0.8 per epoch, batches of 32, best validation epoch), about 20 minutes on one core;
its checkpoint in ``--out`` resumes an interrupted fit and is loaded when finished.

Answer (docs/notes/extruder-path.md, seed 0 of ``results/extruder-path-fast``): the data's. The GRU
validates at an MSE of
6.7e-5 against the window MLP's 6.0e-5; at the encoder's designs over 12 turns it predicts a Chamfer
of 0.00641 / 0.00752 / 0.00765 (square / star / H) where the leash lays 0.00654 / 0.01059 / 0.01139
(window MLP: 0.00705 / 0.00735 / 0.00755), with squared errors 4.47 / 9.23 / 14.64e-5 (window MLP
4.84 / 7.83 / 13.14e-5). Neither surrogate can tell what the leash does with the H designs; only
samples at those designs would teach them.
"""

from __future__ import annotations

import argparse
import json
from pathlib import Path

import numpy as np
import torch
from torch import nn

import amorsyn.data as datamod
from amorsyn.fit.train import TrainConfig, fit_surrogate
from amorsyn.nn.nets import predict
from amorsyn.problems.extruder_path.problem import ExtruderPath, shape_goals
from amorsyn.problems.extruder_path.shapes import SHAPES
from amorsyn.store.checkpoints import load_model

TURNS = 12


class GRUSurrogate(nn.Module):
    """Design path ``(b, n, 2)`` -> fiber points: path + offsets read from both directions of the path."""

    def __init__(self, hidden: int = 128, scale_in: float = 1.0, scale_out: float = 1.0):
        super().__init__()
        self.gru = nn.GRU(2, hidden, num_layers=2, batch_first=True, bidirectional=True)
        self.head = nn.Sequential(nn.Linear(2 * hidden, 128), nn.ReLU(), nn.Linear(128, 2))
        self.register_buffer("scale_in", torch.tensor(scale_in))
        self.register_buffer("scale_out", torch.tensor(scale_out))

    def forward(self, paths: torch.Tensor) -> torch.Tensor:
        steps = torch.diff(paths, dim=1, prepend=paths[:, :1])
        offsets = self.head(self.gru(steps / self.scale_in)[0]) * self.scale_out
        # the fiber is anchored at the first point, as the window MLP's anchor=True
        return paths + torch.cat([torch.zeros_like(offsets[:, :1]), offsets[:, 1:]], 1)


class GRUExtruder(ExtruderPath):
    """The extruder-path problem with the GRU as its surrogate, so the library's ``fit_surrogate`` trains it."""

    def make_surrogate(self, data=None, **architecture) -> nn.Module:
        if data is None:
            return GRUSurrogate()
        theta, u = torch.as_tensor(data.theta), torch.as_tensor(data.u)
        return GRUSurrogate(scale_in=float(torch.diff(theta, dim=1).std()), scale_out=float((u - theta).std()))


GRU_TRAINING = TrainConfig(epochs=12, batch_size=32, lr=1e-3, lr_decay=0.8)


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter)
    parser.add_argument("--results", type=Path, default=Path("results/extruder-path-fast"))
    parser.add_argument("--seed", type=int, default=0, help="whose window-MLP surrogate and encoder to compare")
    parser.add_argument("--encoder", type=Path, help="encoder run directory (default: the seed's only one)")
    parser.add_argument("--epochs", type=int, default=12)
    parser.add_argument("--out", type=Path, default=Path("runs/blind-spot"))
    args = parser.parse_args()
    torch.set_num_threads(1)
    seed_dir = args.results / "runs" / f"seed-{args.seed}"
    if not (args.results / "data").is_dir() or not (seed_dir / "surrogate" / "model.pt").exists():
        raise SystemExit(
            f"error: {args.results} needs data/ and runs/seed-{args.seed}/surrogate "
            "(run or restore the reproduce directory first)"
        )
    preset = json.loads((args.results / "preset.json").read_text())
    train, val, _ = datamod.load(args.results / "data").split(tuple(preset["split"]))
    window = load_model(seed_dir / "surrogate")[0]
    encoders = [args.encoder] if args.encoder else sorted(seed_dir.glob("reg-*/encoder"))
    if len(encoders) != 1:
        raise SystemExit(f"error: {seed_dir} holds {len(encoders)} encoders; name one with --encoder")
    encoder, problem, _ = load_model(encoders[0])
    # the checkpoint resumes an interrupted fit and, once finished, is the trained GRU
    gru = fit_surrogate(
        GRUExtruder(**problem.config()),
        train,
        val,
        GRU_TRAINING.replace(epochs=args.epochs),
        checkpoint=args.out / f"gru-{args.epochs}-epochs.pt",
    ).model
    goals = shape_goals(problem.n_points, TURNS)
    theta = predict(encoder, goals)
    laid = problem.simulate(theta)

    def by_shape(per_goal: np.ndarray) -> np.ndarray:
        return np.asarray(per_goal).reshape(len(SHAPES), TURNS).mean(axis=1)

    print(f"{args.results}, seed {args.seed}: the encoder's designs for {', '.join(SHAPES)} over {TURNS} turns")
    true = by_shape(problem.chamfers(laid, goals)["chamfer"])
    print("  true Chamfer (the leash)                    " + " ".join(f"{v:8.5f}" for v in true))
    for name, surrogate in (("window MLP (the paper's)", window), ("bidirectional GRU", gru)):
        val_mse = float(np.mean((predict(surrogate, val.theta) - val.u) ** 2))
        predicted = predict(surrogate, theta)
        error = by_shape(((predicted - laid) ** 2).reshape(len(goals), -1).mean(1))
        chamfer = by_shape(problem.chamfers(predicted, goals)["chamfer"])
        print(f"  {name:<26} validation MSE {val_mse:.3g}")
        print("    predicted Chamfer                         " + " ".join(f"{v:8.5f}" for v in chamfer))
        print("    squared error at the designs (1e-5)       " + " ".join(f"{v * 1e5:8.2f}" for v in error))


if __name__ == "__main__":
    main()
