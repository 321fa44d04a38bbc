"""Console-script entry points of the numerical nodes.

They set numpy's BLAS to one thread *before* numpy is imported (your own setting wins).  The
matrices here are small (9 x 1024 at most), so BLAS worker threads never help, and waking them
for each frame costs latency: fvs_node's p99 per-frame latency at the rig rate fell from about
12 ms to under 5 ms on the 2-core test machine (``bench/bench_fvs.py``).
"""

from __future__ import annotations

import os


def single_threaded_blas() -> None:
    """Default OpenBLAS/MKL to one thread unless the environment says otherwise."""
    for var in ('OPENBLAS_NUM_THREADS', 'MKL_NUM_THREADS'):
        os.environ.setdefault(var, '1')


def fvs_node() -> int:
    single_threaded_blas()
    from fvs_node.node import main

    return main()


def rub_sim_node() -> int:
    single_threaded_blas()
    from rub_sim_node.node import main

    return main()


def sensor_bridge() -> int:
    single_threaded_blas()
    from sensor_bridge.node import main

    return main()


def diagnosis_node() -> int:
    single_threaded_blas()
    from diagnosis_node.node import main

    return main()
