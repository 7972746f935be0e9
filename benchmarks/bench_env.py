"""Env policy steps/s beside the raw physics limit of the same model (prints figures; not a test).

    python benchmarks/bench_env.py --envs 64 256 1024 --json benchmarks/results/env_bench.json

Same as `astrostab bench` (kept for scripts that call it by this name); what is measured:
src/astrostab/bench/__init__.py and benchmarks/README.md.
"""

from __future__ import annotations

import sys

from astrostab.cli import main

if __name__ == "__main__":
    sys.exit(main(["bench", *sys.argv[1:]]))
