"""rclpy's start and end, shared by the executables (`sim_node`, `replay`, `tilt`)."""
import contextlib

import rclpy
from rclpy.executors import ExternalShutdownException

# What a SIGINT or SIGTERM raises in a spin or a publish; `is_shutdown_signal` tells which it was.
SHUTDOWN_ERRORS = (KeyboardInterrupt, ExternalShutdownException, RuntimeError)


@contextlib.contextmanager
def ros_initialised(args=None):
    """rclpy initialised for the block and shut down after it, whatever ends it: the `with
    rclpy.init():` of later rclpy releases (Jazzy's rclpy 7 returns nothing from `rclpy.init`)."""
    rclpy.init(args=args)
    try:
        yield
    finally:
        rclpy.try_shutdown()


def is_shutdown_signal(error):
    """Whether `error` (one of SHUTDOWN_ERRORS) is a signal ending the process: a KeyboardInterrupt,
    rclpy's ExternalShutdownException, or rcl's RuntimeError once a signal has shut the context down
    (raised when the executor builds its wait set or a publisher publishes meanwhile)."""
    if isinstance(error, RuntimeError) and not isinstance(error, ExternalShutdownException):
        return not rclpy.ok()
    return True
