"""What one full garbage collection costs a running node, before and after node_main.settle_heap.

    python bench/bench_gc.py [--repeats 5]

Each node is built in a fresh interpreter as its executable builds it (the controller and the
simulator with their loop threads, and a bare rclpy node for comparison); then `gc.collect()` is
timed `--repeats` times, `node_main.settle_heap()` is called, and the collection is timed again.
A full collection stops every thread of the process (the GIL is held throughout), so its length
is how long the node's loop stands still when one comes due. Prints figures only.
"""
from __future__ import annotations

import argparse
import json
import subprocess
import sys

_CHILD = """
import gc, json, sys, time
import rclpy
from cylarm_common import node_main
which, repeats = sys.argv[1], int(sys.argv[2])
rclpy.init(args=[])
if which == 'controller':
    from cylarm_controller_node.controller_node import ControllerNode
    node = ControllerNode(loop_thread=True)
elif which == 'simulator':
    from cylarm_sim_node.sim_node import SimNode
    node = SimNode(loop_thread=True)
else:
    from rclpy.node import Node
    node = Node('bare_rclpy_node')

def timed():
    out = []
    for _ in range(repeats):
        t0 = time.perf_counter()
        gc.collect()
        out.append(1e3 * (time.perf_counter() - t0))
    return out

tracked = len(gc.get_objects())
before = timed()
node_main.settle_heap()
after = timed()
print(json.dumps({'tracked': tracked, 'frozen': gc.get_freeze_count(),
                  'unfrozen': len(gc.get_objects()), 'before_ms': before, 'after_ms': after}))
node.destroy_node()
rclpy.shutdown()
"""


def main():
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument('--repeats', type=int, default=5)
    args = ap.parse_args()
    from cylarm_tuner.ros_processes import private_domain
    with private_domain():
        for which in ('controller', 'simulator', 'bare rclpy node'):
            out = subprocess.run([sys.executable, '-c', _CHILD, which, str(args.repeats)],
                                 capture_output=True, text=True, timeout=300, check=True)
            r = json.loads(out.stdout.strip().splitlines()[-1])
            b, a = sorted(r['before_ms']), sorted(r['after_ms'])
            print(f"{which}: {r['tracked']} tracked objects after start-up; one full collection "
                  f"median {b[len(b) // 2]:.1f} ms (range {b[0]:.1f}-{b[-1]:.1f}); after "
                  f"settle_heap ({r['frozen']} frozen, {r['unfrozen']} left) median "
                  f"{a[len(a) // 2]:.3f} ms (range {a[0]:.3f}-{a[-1]:.3f})", flush=True)


if __name__ == '__main__':
    main()
