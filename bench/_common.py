"""Shared benchmark helpers: environment, repeats, medians, JSON results under bench/results/."""

from __future__ import annotations

import json
import os
import platform
import statistics
import sys
import time
from pathlib import Path
from typing import Any, Callable

RESULTS = Path(__file__).resolve().parent / 'results'
os.environ.setdefault('ROS_AUTOMATIC_DISCOVERY_RANGE', 'LOCALHOST')
os.environ.setdefault('ROS_DOMAIN_ID', str(150 + os.getpid() % 50))


def per_call_us(fn: Callable[[], Any], number: int, repeat: int = 7) -> list[float]:
    """Microseconds per call of ``fn``, one figure per repeat."""
    out = []
    for _ in range(repeat):
        t0 = time.perf_counter()
        for _ in range(number):
            fn()
        out.append((time.perf_counter() - t0) / number * 1e6)
    return out


def median(values: list[float]) -> float:
    return float(statistics.median(values))


def write_result(name: str, payload: dict[str, Any]) -> Path:
    """Write ``bench/results/<name>.json`` with machine context."""
    RESULTS.mkdir(parents=True, exist_ok=True)
    payload = {
        'benchmark': name,
        'date': time.strftime('%Y-%m-%dT%H:%M:%S%z'),
        'python': sys.version.split()[0],
        'machine': platform.machine(),
        'cpus': os.cpu_count(),
        **payload,
    }
    path = RESULTS / f'{name}.json'
    path.write_text(json.dumps(payload, indent=2) + '\n')
    print(f'-> {path.relative_to(RESULTS.parent.parent)}')
    return path
