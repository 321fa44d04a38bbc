"""Compile every numba kernel (simulator, FVS, diagnosis) into its on-disk cache (run by ``make install``).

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
    spec = full_vector_spectrum(block['shaft_x'], block['shaft_y'], block.fs, 25.0)
    from diagnosis_node.indicators import Geometry, frame_indicators

    frame_indicators(spec.table(), block['shaft_x'], block['shaft_y'], orbit=True,
                     geometry=Geometry(1e-4, (0.0, 0.0)))
    geometry_plate = Geometry(stator_centre_m=(0.0, 0.0), rub_mode='plate', plate_clearance_m=1e-4)
    frame_indicators(spec.table(), block['shaft_x'], block['shaft_y'], orbit=True, geometry=geometry_plate)
    print(f'numba kernels (simulator, FVS, diagnosis) compiled and cached in {time.perf_counter() - t0:.1f} s')
    return 0


if __name__ == '__main__':
    sys.exit(main())
