"""Run a Dask LocalCluster on this machine until killed, writing its scheduler address to a file.

    python scripts/dask_local_cluster.py ADDRESS_FILE [--workers 2]

Each worker is a process with one thread (simulators are single-threaded); pass the address to
``amorsyn generate|reproduce ... --scheduler ADDRESS``.
"""

from __future__ import annotations

import argparse
import time
from pathlib import Path


def main() -> None:
    from distributed import LocalCluster

    from amorsyn.data.files import atomic_write_text

    parser = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter)
    parser.add_argument("address_file", type=Path)
    parser.add_argument("--workers", type=int, default=2)
    args = parser.parse_args()
    with LocalCluster(n_workers=args.workers, threads_per_worker=1, processes=True, dashboard_address=None) as cluster:
        atomic_write_text(args.address_file, cluster.scheduler_address)
        print(f"Dask LocalCluster with {args.workers} workers at {cluster.scheduler_address}", flush=True)
        while True:
            time.sleep(60)


if __name__ == "__main__":  # the guard lets the spawned worker processes import this file
    main()
