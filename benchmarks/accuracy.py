"""Accuracy benchmark (issue 3, item 4): the table in docs/accuracy.md.

Renders the fixed, seeded set of streets, reconstructs each with every (detector, camera
model, pose noise) and scores it against the truth LOD3 (facadex.apps.accuracy).

    .venv/bin/python benchmarks/accuracy.py --out /tmp/facadex-accuracy          # full (~15 min)
    .venv/bin/python benchmarks/accuracy.py --quick --out /tmp/facadex-accuracy-q # 1–2 min

The same as ``facadex benchmark accuracy [--quick] [--out DIR]``.
"""

from __future__ import annotations

import sys

from facadex.cli.benchmark import accuracy

if __name__ == "__main__":
    sys.exit(accuracy.main(prog_name="benchmarks/accuracy.py"))
