"""Helpers for tests that run the real executables as separate processes.

* :func:`ros_env`: the environment of one isolated test (its own
  ``ROS_DOMAIN_ID``, localhost discovery, logs in the test's tmp dir).
* :class:`Proc`: one executable, its output in a file, stopped with SIGINT
  (then SIGTERM, then SIGKILL) and its exit code returned.
* :class:`Probe`: an rclpy node of the test itself, in its own context and
  domain, to watch topics, publish, call services and set parameters.  Every
  wait is on a condition with a timeout; nothing sleeps a fixed time.
"""
from __future__ import annotations

import os
import subprocess
import sys
import time
from pathlib import Path

import rclpy
from rclpy.context import Context
from rclpy.executors import SingleThreadedExecutor
from rclpy.experimental import EventsExecutor
from rclpy.node import Node
from rclpy.parameter import Parameter
from rcl_interfaces.srv import SetParameters

from walker_dp_controller.demo import stop_process

BIN = Path(sys.executable).parent


def exe(name: str) -> str:
    """Path of a project executable in the venv's bin dir (``make venv`` links them)."""
    path = BIN / name
    if not path.exists():
        raise FileNotFoundError(f"{path} is missing; run `make venv`")
    return str(path)


def ros_env(domain_id: int, log_dir, extra: dict | None = None) -> dict:
    """Environment for child processes of one test."""
    env = dict(os.environ)
    env.update({
        "ROS_DOMAIN_ID": str(domain_id),
        "ROS_AUTOMATIC_DISCOVERY_RANGE": "LOCALHOST",
        "ROS_LOG_DIR": str(log_dir),
        "AMENT_PREFIX_PATH": os.environ.get("AMENT_PREFIX_PATH") or sys.prefix,
        "PYTHONUNBUFFERED": "1",
        "RCUTILS_COLORIZED_OUTPUT": "0",
    })
    env.pop("ROS_LOCALHOST_ONLY", None)
    env.update(extra or {})
    return env


class Proc:
    """A child process with its stdout and stderr in ``log_path``."""

    def __init__(self, argv, env: dict, log_path, cwd=None):
        self.argv = [str(a) for a in argv]
        self.log_path = Path(log_path)
        self._log = open(self.log_path, "wb")
        self.popen = subprocess.Popen(self.argv, env=env, cwd=cwd, stdout=self._log,
                                      stderr=subprocess.STDOUT, start_new_session=True)

    @property
    def returncode(self):
        return self.popen.poll()

    def alive(self) -> bool:
        return self.popen.poll() is None

    def output(self) -> str:
        if not self._log.closed:
            self._log.flush()
        return self.log_path.read_text(errors="replace")

    def wait_exit(self, timeout: float) -> int:
        return self.popen.wait(timeout=timeout)

    def stop(self, timeout: float = 10.0) -> int:
        """SIGINT, then SIGTERM, then SIGKILL; returns the exit code (negative: killed by signal)."""
        rc = stop_process(self.popen, timeout)
        self._log.close()
        return rc

    def __enter__(self):
        return self

    def __exit__(self, *exc):
        if self.popen.poll() is None:
            self.stop()
        elif not self._log.closed:
            self._log.close()


class Probe:
    """The test's own rclpy node, in a private context on ``domain_id``."""

    def __init__(self, domain_id: int, name: str = "probe", events: bool = False):
        """``events``: spin an EventsExecutor, which keeps up with a 1 kHz topic at 5x lockstep (the
        SingleThreadedExecutor falls tens of seconds behind); off by default: the perturbation tests
        lost their status and perturbations messages with it once in a full run."""
        os.environ["ROS_AUTOMATIC_DISCOVERY_RANGE"] = "LOCALHOST"
        self.context = Context()
        rclpy.init(context=self.context, domain_id=domain_id)
        self.node = Node(name, context=self.context)
        self.executor = (EventsExecutor if events else SingleThreadedExecutor)(context=self.context)
        self.executor.add_node(self.node)

    def collect(self, msg_type, topic: str, qos) -> list:
        """Subscribe and return the list that received messages are appended to."""
        box: list = []
        self.node.create_subscription(msg_type, topic, box.append, qos)
        return box

    def collect_raw(self, msg_type, topic: str, qos) -> tuple:
        """Subscribe without deserialising; returns (list that gets the bytes, subscription).

        For 1 kHz topics: destroy the subscription (``node.destroy_subscription``)
        once enough has arrived, so that it does not crowd out the probe's
        other subscriptions for the rest of the test.
        """
        box: list = []
        sub = self.node.create_subscription(msg_type, topic, box.append, qos, raw=True)
        return box, sub

    def spin_for(self, seconds: float) -> None:
        end = time.monotonic() + seconds
        while time.monotonic() < end:
            self.executor.spin_once(timeout_sec=min(0.05, max(0.0, end - time.monotonic())))

    def wait_for(self, predicate, timeout: float, what: str, procs=()):
        """Spin until ``predicate()`` is truthy and return it; fail with ``what`` on timeout.

        If one of ``procs`` exits meanwhile, fail at once with its output.
        """
        end = time.monotonic() + timeout
        while True:
            value = predicate()
            if value:
                return value
            for p in procs:
                if not p.alive():
                    raise AssertionError(f"{Path(p.argv[0]).name} exited with {p.returncode} while "
                                         f"waiting for {what}:\n{p.output()[-3000:]}")
            if time.monotonic() > end:
                raise AssertionError(f"timed out after {timeout} s waiting for {what}")
            self.executor.spin_once(timeout_sec=0.02)

    def call(self, srv_type, name: str, request, timeout: float = 10.0):
        client = self.node.create_client(srv_type, name)
        self.wait_for(lambda: client.service_is_ready(), timeout, f"service {name}")
        future = client.call_async(request)
        self.wait_for(future.done, timeout, f"response of {name}")
        return future.result()

    def set_parameters(self, node_name: str, params: dict, timeout: float = 10.0) -> list:
        """Set parameters of another node through its parameter service; returns the results."""
        req = SetParameters.Request(parameters=[Parameter(k, value=v).to_parameter_msg()
                                                for k, v in params.items()])
        return self.call(SetParameters, f"{node_name}/set_parameters", req, timeout).results

    def close(self) -> None:
        self.executor.shutdown(timeout_sec=1.0)
        self.node.destroy_node()
        rclpy.try_shutdown(context=self.context)

    def __enter__(self):
        return self

    def __exit__(self, *exc):
        self.close()


def stamp_ns(msg) -> int:
    return msg.header.stamp.sec * 1_000_000_000 + msg.header.stamp.nanosec


def joint(msg, name: str, field: str = "position") -> float:
    """One entry of a JointState by joint name."""
    return float(getattr(msg, field)[list(msg.name).index(name)])


def status_values(msg) -> dict:
    return {kv.key: kv.value for kv in msg.values}


def raw_stamp_ns(data: bytes) -> int:
    """header.stamp (ns) of a serialised message that starts with a std_msgs/Header."""
    import struct
    sec, nsec = struct.unpack_from("<iI", data, 4)
    return sec * 1_000_000_000 + nsec


def deserialize_all(raw: list, msg_type) -> list:
    from rclpy.serialization import deserialize_message
    return [deserialize_message(bytes(b), msg_type) for b in raw]
