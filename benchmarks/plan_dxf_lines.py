"""Time and memory of ``amorsyn plan`` on a DXF of many LINE segments, as CAD tools export splines.

Run from the repository root:

    python benchmarks/plan_dxf_lines.py [--segments 100000] [--loops 20]

Writes (not timed) a DXF in millimetres whose ``--segments`` LINE entities join into ``--loops``
closed loops (circles of radius 15 to 22 mm on a 5 x 4 grid, each cut into equal segments), in a
shuffled order and each segment drawn in a random direction, as an export does not keep them in
order. Then plans it with the default profile (generic-marlin) and prints, each on one line:

* the seconds of reading the DXF and joining its segments alone, and of the whole job (reading,
  joining, checks, ordering, the encoder, laying every fiber, G-code, plan.json; no figures);
* the process's peak resident memory (``ru_maxrss``) after the job, the imports of PyTorch and
  the model included;
* the paths planned, and the same timings for a DXF of a tenth of the segments measured in the
  same run, with the ratio (near 10 for a near-linear join; a quadratic one gives about 100).
"""

from __future__ import annotations

import os

for _var in ("OMP_NUM_THREADS", "OPENBLAS_NUM_THREADS", "MKL_NUM_THREADS"):
    os.environ.setdefault(_var, "1")

import argparse  # noqa: E402
import resource  # noqa: E402
import tempfile  # noqa: E402
import time  # noqa: E402
from pathlib import Path  # noqa: E402

import numpy as np  # noqa: E402
import torch  # noqa: E402

from amorsyn.applications.printing.drawings import load_drawing  # noqa: E402
from amorsyn.applications.printing.job import plan_job  # noqa: E402


def write_dxf(path: Path, segments: int, loops: int, seed: int = 0) -> None:
    import ezdxf

    rng = np.random.default_rng(seed)
    doc = ezdxf.new()
    doc.header["$INSUNITS"] = 4
    msp = doc.modelspace()
    per_loop = segments // loops
    lines = []
    for k in range(loops):
        centre = np.array([30 + 40 * (k % 5), 40 + 45 * (k // 5)])
        t = np.linspace(0, 2 * np.pi, per_loop + 1)
        ring = centre + (15 + k % 8) * np.stack([np.cos(t), np.sin(t)], axis=1)
        ring[-1] = ring[0]
        lines += [(ring[i], ring[i + 1]) if rng.random() < 0.5 else (ring[i + 1], ring[i]) for i in range(per_loop)]
    for i in rng.permutation(len(lines)):
        a, b = lines[i]
        msp.add_line(tuple(a), tuple(b))
    doc.saveas(path)


def timed(path: Path, out: Path) -> tuple[float, float, dict]:
    t0 = time.perf_counter()
    read = load_drawing(path)
    t_read = time.perf_counter() - t0
    assert len(read.paths) >= 1
    t0 = time.perf_counter()
    summary = plan_job(path, out, figures=False)
    return t_read, time.perf_counter() - t0, summary


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--segments", type=int, default=100_000)
    parser.add_argument("--loops", type=int, default=20)
    args = parser.parse_args()
    torch.set_num_threads(1)
    with tempfile.TemporaryDirectory() as tmp:
        big, small = Path(tmp) / "lines.dxf", Path(tmp) / "lines-tenth.dxf"
        write_dxf(big, args.segments, args.loops)
        write_dxf(small, args.segments // 10, args.loops)
        timed(small, Path(tmp) / "warm-up")  # imports and the model's loading, paid once
        small_read, small_job, _ = timed(small, Path(tmp) / "small")
        read, job, summary = timed(big, Path(tmp) / "big")
        peak_mb = resource.getrusage(resource.RUSAGE_SELF).ru_maxrss / 1024
        print(f"{args.segments} LINE segments: read and joined in {read:.2f} s; whole job {job:.2f} s")
        print(f"peak resident memory {peak_mb:.0f} MB (the process, PyTorch and the model included)")
        print(f"paths planned {summary['job']['n_paths']} of {args.loops} loops, skipped {summary['job']['n_skipped']}")
        print(
            f"{args.segments // 10} segments in the same run: read {small_read:.2f} s, job {small_job:.2f} s; "
            f"ratio 10x segments: read {read / small_read:.1f}x, job {job / small_job:.1f}x"
        )


if __name__ == "__main__":
    main()
