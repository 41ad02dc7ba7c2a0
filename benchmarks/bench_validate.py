"""Time ``facadex.citymodel.validate.validate`` on a tile of N LOD3 boxes (default 300).

Usage: ``python benchmarks/bench_validate.py [N]`` from the repository root. Prints wall and
CPU seconds (median of 3) for the schema and geometric checks together; the test suite
(tests/citymodel/test_validate.py::test_tile_of_boxes_validates) checks the same document
for errors, never for time.
"""

from __future__ import annotations

import statistics
import sys
import time
from pathlib import Path

sys.path.insert(0, str(Path(__file__).resolve().parents[1]))  # the tests package: the box document

from tests.citymodel.test_validate import tile_of_boxes  # noqa: E402

from facadex.citymodel.validate import validate  # noqa: E402


def main(argv: list[str]) -> int:
    n = int(argv[1]) if len(argv) > 1 else 300
    doc = tile_of_boxes(n)
    wall, cpu, errors = [], [], []
    for _ in range(3):
        t, tc = time.perf_counter(), time.process_time()
        errors = validate(doc)
        wall.append(time.perf_counter() - t)
        cpu.append(time.process_time() - tc)
    print(f"validate: {n} LOD3 boxes, {len(errors)} error(s); wall {statistics.median(wall):.2f} s, "
          f"CPU {statistics.median(cpu):.2f} s (median of 3)")
    return 0


if __name__ == "__main__":
    sys.exit(main(sys.argv))
