"""A bare echo node: answers every /joint_states with a zero /effort_controller/commands.

The floor the controller's latency is compared against in bench/bench_ros.py.
"""
import rclpy
from rclpy.executors import ExternalShutdownException
from rclpy.node import Node
from sensor_msgs.msg import JointState
from std_msgs.msg import Float64MultiArray

from cylarm_common.interface import QOS


def main():
    rclpy.init()
    node = Node('bench_echo')
    pub = node.create_publisher(Float64MultiArray, '/effort_controller/commands', QOS)
    reply = Float64MultiArray(data=[0.0, 0.0, 0.0])
    node.create_subscription(JointState, '/joint_states', lambda m: pub.publish(reply), QOS)
    try:
        rclpy.spin(node)
    except (KeyboardInterrupt, ExternalShutdownException):
        pass
    finally:
        node.destroy_node()
        rclpy.try_shutdown()


if __name__ == '__main__':
    main()
