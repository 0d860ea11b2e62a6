"""Signal handling and clean shutdown shared by the executables (rclpy imported lazily)."""

import contextlib
import re
import signal
import types


class _SigintGuard:
    """Python-level SIGINT handler under rclpy's: Ctrl-C only lets rclpy shut the context down
    (spin then ends with ExternalShutdownException), instead of a KeyboardInterrupt landing at
    an arbitrary line (half-way through building an rclpy Task, or inside ``destroy_node`` when
    ``ros2 launch`` forwards a second SIGINT). Shutdown is bounded (the physics worker is not
    waited for), so a repeated Ctrl-C has nothing to interrupt: it is only counted."""

    def __init__(self):
        self.count = 0

    def __call__(self, signum, frame):
        self.count += 1


def ignore_stop_signals() -> None:
    """From here on SIGINT and SIGTERM do nothing: the process is already shutting down.

    rclpy's handlers are uninstalled first (public API), else rclpy would later restore the
    default SIGTERM action, and a SIGTERM in the last instants would end the process with -15.
    """
    try:
        from rclpy.signals import uninstall_signal_handlers
        uninstall_signal_handlers()
    except Exception:  # not installed (another context), or rclpy already finalized
        pass
    for sig in (signal.SIGINT, signal.SIGTERM):
        signal.signal(sig, signal.SIG_IGN)


def install_sigint_guard() -> None:
    """Install :class:`_SigintGuard` as the Python SIGINT handler; call before ``rclpy.init``."""
    signal.signal(signal.SIGINT, _SigintGuard())


class RosArgumentsError(ValueError):
    """``rclpy.init`` refused the command line; the message is one line naming what."""


def _one_line(exc: BaseException) -> str:
    """rcl's error text without its source locations (``, at /project/src/...c:271``)."""
    if type(exc).__name__ == "UnknownROSArgsError":
        unknown = re.findall(r"'([^']*)'", str(exc)) or [str(exc)]
        return f"unknown ROS argument(s): {' '.join(unknown)}"
    text = re.sub(r",? at [^,]*?:\d+", "", " ".join(str(exc).split()))
    return text.replace("failed to initialize rcl: ", "")


@contextlib.contextmanager
def ros_session(args=None):
    """``rclpy.init`` … clean stop, shared by the executables: yields a holder for the node
    (``holder.node``, set it) and an executor to spin it with (``holder.executor``).

    SIGINT/SIGTERM end the body quietly (``KeyboardInterrupt``, ``ExternalShutdownException``,
    or any error raised because a signal shut the context down mid-callback); on exit further
    signals are ignored, the node is destroyed and rclpy shut down, so repeated signals cannot
    break the shutdown. Errors while rclpy is still running propagate.
    """
    import rclpy
    from rclpy.executors import ExternalShutdownException

    install_sigint_guard()  # before rclpy.init, which chains its handler to this one
    try:
        rclpy.init(args=args)
    except Exception as exc:  # UnknownROSArgsError, RCLError (a params file rcl cannot read)
        raise RosArgumentsError(_one_line(exc)) from None
    holder = types.SimpleNamespace(node=None, executor=None)
    try:
        # built at once (rclpy.spin_once & co use this global one too): an executor built after
        # a signal shut the context down fails half-way and its __del__ prints a traceback
        holder.executor = rclpy.get_global_executor()
        yield holder
    except (KeyboardInterrupt, ExternalShutdownException):
        pass
    except Exception:
        if rclpy.ok():
            raise
    finally:
        ignore_stop_signals()
        if holder.node is not None:
            holder.node.destroy_node()
        if holder.executor is not None:
            holder.executor.shutdown(timeout_sec=0)
        rclpy.try_shutdown()
