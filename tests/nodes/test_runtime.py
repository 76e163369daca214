"""The life of a node process (nidm_ros.nodes.runtime)."""

import subprocess
import sys
import textwrap

from tests.nodes.helpers import node_environment

QUICK_NODE = textwrap.dedent("""
    import gc
    from rclpy.node import Node
    from rclpy.task import Future
    from nidm_ros.nodes.runtime import run_node

    frozen = []

    class Quick(Node):
        def __init__(self):
            super().__init__('quick')
            self.finished = Future()
            self.create_timer(0.01, self.done)

        def done(self):
            frozen.append(gc.get_freeze_count())
            self.finished.set_result(True)

    code = run_node('quick', Quick, None, ())
    print(code, frozen[0])
""")


def test_a_running_node_has_what_starting_made_frozen_out_of_the_garbage_collector():
    # a full collection over everything the imports made takes about 0.1 s on this machine: a stall between scenes
    done = subprocess.run([sys.executable, '-c', QUICK_NODE], env=node_environment(), capture_output=True, text=True,
                          timeout=120)
    assert done.returncode == 0, done.stderr
    code, frozen = done.stdout.split()
    assert code == '0'
    assert int(frozen) > 20_000  # rclpy and numpy alone make more than that
