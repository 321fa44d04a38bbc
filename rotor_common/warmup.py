"""Compile every numba kernel (simulator, FVS) into its on-disk cache (run by ``make install``).

A fresh install otherwise pays the compilation (several seconds) on the first frame of the
first run; afterwards every process loads the kernels from the cache.
"""

from __future__ import annotations

import sys
import time


def main() -> int:
    t0 = time.perf_counter()
    import numpy as np

    from fvs_node.fvs import full_vector_spectrum
    from rub_sim_node.model import RotorParams, SpeedProfile
    from rub_sim_node.simulator import Simulator, sweep

    block = Simulator(RotorParams(), SpeedProfile.constant(1500.0)).run(0.2)
    sweep(RotorParams(), np.array([1500.0, 1600.0]), settle_s=0.01, keep_s=0.01)
    full_vector_spectrum(block['shaft_x'], block['shaft_y'], block.fs, 25.0)
    print(f'numba kernels (simulator, FVS) compiled and cached in {time.perf_counter() - t0:.1f} s')
    return 0


if __name__ == '__main__':
    sys.exit(main())
