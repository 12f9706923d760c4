"""ROS helpers every walker node shares: the topics' QoS, parameter declaration,
the start gate's subscriber check, the SIGINT/SIGTERM flag and the
spin-until-shutdown ``main``.

It sits below both packages (``walker_sim`` and ``walker_dp_controller`` import
it; it imports neither), so that no simulator module depends on the controller.

Signals: rclpy's own handlers shut the context down from inside the signal,
under a callback that may be publishing ("publisher's context is invalid"),
and before a node could publish its final status.  So :func:`init` installs
handlers that only set a :class:`ShutdownFlag`, and :func:`run_node` spins
the executor in short slices that check it.  (An exception raised from a signal
handler could land inside the executor's conversion of a message to Python
and surface as a RuntimeError instead.)
"""
from __future__ import annotations

import signal
import sys
import threading

import rclpy
from rcl_interfaces.msg import FloatingPointRange, IntegerRange, ParameterDescriptor, ParameterType
from rclpy.executors import ExternalShutdownException
from rclpy.node import Node
from rclpy.qos import DurabilityPolicy, HistoryPolicy, QoSProfile, ReliabilityPolicy
from rclpy.signals import SignalHandlerOptions

from .ros_msgs import TOPIC_QOS

#: s of one executor slice: how quickly a signal is noticed
SPIN_SLICE_S = 0.1
#: the name ROS reports for a node it has not learnt the name of yet
UNKNOWN_NODE = "_NODE_NAME_UNKNOWN_"


def qos_profile(topic: str, depth: int | None = None) -> QoSProfile:
    """The QoS of a walker topic (see ``ros_msgs.TOPIC_QOS``); ``depth`` overrides the history."""
    d, latched = TOPIC_QOS[topic]
    return QoSProfile(history=HistoryPolicy.KEEP_LAST, depth=depth or d,
                      reliability=ReliabilityPolicy.RELIABLE,
                      durability=DurabilityPolicy.TRANSIENT_LOCAL if latched
                      else DurabilityPolicy.VOLATILE)


_PARAMETER_TYPE = {str: ParameterType.PARAMETER_STRING, int: ParameterType.PARAMETER_INTEGER,
                   float: ParameterType.PARAMETER_DOUBLE}


def declare(node: Node, name: str, default, description: str, lo=None, hi=None, *,
            read_only: bool = False, choices=None):
    """Declare parameter ``name`` with its descriptor and return its value.

    The type is ``default``'s (str, int or float); ``lo`` and ``hi`` bound a
    number (an integer range of step 1, a floating-point range of step 0),
    ``choices`` are the allowed strings, stated as ``one of: ...``.  rclpy
    enforces the type, the range and ``read_only``.
    """
    desc = ParameterDescriptor(type=_PARAMETER_TYPE[type(default)], description=description,
                               read_only=read_only)
    if choices is not None:
        desc.additional_constraints = "one of: " + ", ".join(choices)
    if isinstance(default, int) and lo is not None:
        desc.integer_range = [IntegerRange(from_value=lo, to_value=hi, step=1)]
    elif lo is not None:
        desc.floating_point_range = [FloatingPointRange(from_value=float(lo), to_value=float(hi),
                                                        step=0.0)]
    return node.declare_parameter(name, default, desc).value


def subscribed_to_all(node: Node, publishers) -> list:
    """Names of the other nodes that subscribe to the topics of all ``publishers``.

    A publisher that no subscription has matched yet means none; nodes whose
    name is not known yet do not count.  (A node appears here once this
    node's participant has discovered its subscriptions, which is when the
    publishers match them.)
    """
    if not all(pub.get_subscription_count() > 0 for pub in publishers):
        return []
    common = set.intersection(*({(i.node_namespace, i.node_name) for i in
                                 node.get_subscriptions_info_by_topic(pub.topic_name)
                                 if i.node_name != UNKNOWN_NODE} for pub in publishers))
    common.discard((node.get_namespace(), node.get_name()))
    return [ns.rstrip("/") + "/" + name for ns, name in sorted(common)]


class ShutdownFlag(threading.Event):
    """Set by SIGINT/SIGTERM once :meth:`install` ran; only a flag, checked between slices."""

    signum: int | None = None     # the signal that set it, if one did

    def install(self, signums=(signal.SIGINT, signal.SIGTERM)) -> "ShutdownFlag":
        """Make each of ``signums`` set this flag (main thread only); returns self."""
        for s in signums:
            signal.signal(s, self._on_signal)
        return self

    def _on_signal(self, signum, _frame) -> None:
        self.signum = signum
        self.set()


def init(args=None) -> ShutdownFlag:
    """``rclpy.init`` without rclpy's signal handlers; SIGINT/SIGTERM set the returned flag."""
    rclpy.init(args=args, signal_handler_options=SignalHandlerOptions.NO)
    return ShutdownFlag().install()


def run_node(make_node, logger_name: str, *, args=None, errors=(), error_rc: int = 2,
             describe=str, switch_interval: float | None = None) -> int:
    """Run one node until SIGINT/SIGTERM: the ``main`` of the walker nodes.

    ``make_node()`` builds the node.  A node with ``start()`` has it called
    before spinning and ``stop()`` after (in ``finally``); a node whose
    ``failed`` attribute turns true ends the spin with exit status 1.  An
    exception of a type in ``errors`` raised while building or running is
    logged as ``cannot start: <describe(e)>`` and gives ``error_rc``.
    KeyboardInterrupt and ExternalShutdownException end the run quietly
    (status 0).  ``switch_interval`` (s), if given, is set with
    ``sys.setswitchinterval`` first.  The node spins on an EventsExecutor
    (about half the callback latency of the SingleThreadedExecutor; its
    ``spin()`` never returns on Jazzy) in :data:`SPIN_SLICE_S` slices.
    """
    if switch_interval is not None:
        sys.setswitchinterval(switch_interval)
    flag = init(args)
    node = None
    rc = 0
    try:
        node = make_node()
        from rclpy.experimental import EventsExecutor
        executor = EventsExecutor()
        executor.add_node(node)
        if hasattr(node, "start"):
            node.start()
        while rclpy.ok() and not flag.is_set() and not getattr(node, "failed", False):
            executor.spin_once(timeout_sec=SPIN_SLICE_S)
        if getattr(node, "failed", False):
            rc = 1
    except (KeyboardInterrupt, ExternalShutdownException):
        pass
    except tuple(errors) as e:
        rclpy.logging.get_logger(logger_name).error(f"cannot start: {describe(e)}")
        rc = error_rc
    finally:
        if node is not None:
            if hasattr(node, "stop"):
                try:
                    node.stop()
                except KeyboardInterrupt:
                    pass
            node.destroy_node()
        rclpy.try_shutdown()
    return rc
