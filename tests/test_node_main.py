"""node_main.run, the `main` of both node executables, beyond its exit statuses (those are in
test_faults_processes.py): what it does to the process before the node spins."""
from __future__ import annotations

import subprocess
import sys

# Runs node_main.run in a child interpreter (gc.freeze is process-wide: not in pytest's own) with
# a node whose first timer callback looks at the collector and shuts the context down.
_RUN = """
import gc, rclpy
from rclpy.node import Node
from cylarm_common import node_main
seen = {}
def make_node():
    node = Node('settle_probe')
    seen['tracked_when_built'] = any(o is node for o in gc.get_objects())
    def check():
        seen['tracked_when_spinning'] = any(o is node for o in gc.get_objects())
        seen['frozen'] = gc.get_freeze_count()
        rclpy.shutdown()
    node.create_timer(0.05, check)
    return node
rc = node_main.run(make_node, 'settle_probe', args=[])
print(rc, seen['tracked_when_built'], seen['tracked_when_spinning'], seen['frozen'])
"""


def test_start_up_objects_are_frozen_before_the_node_spins(ros_domain):
    """A full collection in the running node must not walk what start-up built: the node and
    everything alive at that point are in the permanent generation once it spins."""
    out = subprocess.run([sys.executable, '-c', _RUN], capture_output=True, text=True,
                         timeout=60)
    assert out.returncode == 0, out.stdout + out.stderr
    rc, built, spinning, frozen = out.stdout.split()
    assert rc == '0'
    assert built == 'True'  # the collector tracked the node before: the check below can fail
    assert spinning == 'False'
    assert int(frozen) > 10_000  # rclpy and numpy alone leave tens of thousands
