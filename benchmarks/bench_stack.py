"""Speed figures of the simulator and the navigation stack, side by side with ir-sim (same as `appl bench`).

    python benchmarks/bench_stack.py            # 6 BARN worlds x 20 simulated seconds
    python benchmarks/bench_stack.py --quick    # 2 worlds x 10 s
"""

import argparse

from appl.bench import run_bench

if __name__ == "__main__":
    ap = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter)
    ap.add_argument("--quick", action="store_true")
    ap.add_argument("--barn", default=None, help="BARN folder (default: $APPL_BARN_DIR or ../shared/barn)")
    ap.add_argument("--no-peer", action="store_true", help="skip ir-sim")
    a = ap.parse_args()
    run_bench(quick=a.quick, barn_root=a.barn, peer=not a.no_peer)
