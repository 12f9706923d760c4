"""The simulator node's schedule, as pure classes (no rclpy, no threads).

``walker_sim.sim_node`` owns the timing (the loop thread, the condition it
waits on, the clock) and the messages; the decisions are made here, so that
they are tested without ROS: the pacing deadlines (:class:`Pacer`), which
step_command answers a TOP (:class:`TopAnswers`), the start gate
(:class:`StartGate`), the status levels and texts and the stick figure's markers.
"""
from __future__ import annotations

MAX_LAG_NS = 100_000_000     # paced loop behind by more than this: re-anchor (and warn)

#: the node's states (``status`` key ``state``) -> diagnostic level: ok, warn or error
LEVEL = {"walking": "ok", "stopping": "ok", "balancing": "ok", "standing": "warn",
         "waiting": "warn", "stopped": "warn", "fallen": "error"}
#: the status message of each state (``fallen`` adds the reason and the step)
MESSAGE = {"walking": "walking", "stopping": "last step before standing",
           "balancing": "standing on the 1 ms standing law (send a start command to walk)",
           "standing": "waiting for command (standing)",
           "waiting": "waiting for command", "stopped": "simulator stopped",
           "fallen": "fallen; call ~/reset"}


def status_message(state: str, fall_reason: str, step: int) -> str:
    """The ``status`` message text of ``state``."""
    if state == "fallen":
        return f"fallen ({fall_reason}) at step {step}; call ~/reset"
    return MESSAGE[state]


class Pacer:
    """Wall deadlines (monotonic ns) of sim-time boundaries at ``factor`` x real time.

    The schedule is anchored at the first boundary asked for (``restart``
    drops the anchor: the next boundary is due at once).
    """

    def __init__(self, max_lag_ns: int = MAX_LAG_NS):
        self.max_lag_ns = max_lag_ns
        self.anchor: tuple | None = None     # (wall ns, node sim ns)

    def restart(self) -> None:
        self.anchor = None

    def deadline(self, now_ns: int, node_ns: int, factor: float) -> tuple:
        """(due wall ns, behind ns) of boundary ``node_ns``; ``behind`` > 0 when the schedule
        was more than ``max_lag_ns`` behind and restarted from now."""
        if self.anchor is None:
            self.anchor = (now_ns, node_ns)
        wall0, node0 = self.anchor
        due = wall0 + int((node_ns - node0) / factor)
        behind = now_ns - due
        if behind > self.max_lag_ns:
            self.anchor = (now_ns, node_ns)
            return now_ns, behind
        return due, 0


#: :meth:`TopAnswers.vet` of an answer to an earlier TOP (harmless, counted, not a warning)
STALE = "stale"


class TopAnswers:
    """The latest TOP, the command that answered it, and the command counters."""

    def __init__(self):
        self.top_ns = 0                 # node sim time of the latest TOP
        self.top_wall_ns = 0            # wall time it was published
        self.answered = False           # the latest TOP has its command
        self.waiting_warned = False     # the paced loop warned that its command is late
        self.last_good = None           # set_action arguments of the last applied command
        self.applied = self.rejected = self.timeouts = self.late = self.stale = 0
        self.latency_us = -1            # wall time from publishing a TOP to its command
        self.last_rejection = ""

    def new_top(self, top_ns: int, wall_ns: int) -> None:
        """A TOP went out: it waits for its command."""
        self.top_ns, self.top_wall_ns = top_ns, wall_ns
        self.answered = False
        self.waiting_warned = False

    def vet(self, cmd, step: int, base_ns: int, fallen: bool, can_stand: bool, have_law: bool):
        """None if the well-formed ``cmd`` answers the latest TOP (``step``); else :data:`STALE`
        or the reason it is refused."""
        if fallen:
            return "step_command ignored: the walker has fallen; call ~/reset"
        if base_ns <= cmd.stamp_ns < self.top_ns:
            # an answer to an earlier TOP (late, or a late-joining controller answering
            # the latched history of top)
            self.stale += 1
            return STALE
        if cmd.stamp_ns != self.top_ns:
            return (f"step_command ignored: stamp {cmd.stamp_ns * 1e-9:.6f} s answers no TOP "
                    f"(latest TOP: step {step} at {self.top_ns * 1e-9:.6f} s)")
        if cmd.step_index is not None and cmd.step_index != step:
            return (f"step_command ignored: step_index {cmd.step_index} does not match the TOP "
                    f"at that stamp (step {step})")
        if self.answered:
            return f"step_command ignored: TOP {step} was already answered"
        if cmd.stand and not can_stand:
            return ("stand step_command ignored: stopping and standing is only available for "
                    "the planar walker")
        if cmd.stand and not have_law:
            return "stand step_command ignored: no stand_law received yet"
        return None

    def accept(self, action: tuple, wall_ns: int, late: bool) -> None:
        """The command with ``action`` was applied at ``wall_ns`` (``late``: after the sim moved on)."""
        self.last_good = action
        self.answered = True
        self.applied += 1
        self.latency_us = (wall_ns - self.top_wall_ns) // 1000
        if late:
            self.late += 1

    def reject(self, reason: str) -> None:
        self.rejected += 1
        self.last_rejection = reason

    def time_out(self):
        """No command in time: counted; returns the last good action to apply (None: none yet)."""
        self.timeouts += 1
        if self.last_good is not None:
            self.answered = True
        return self.last_good

    def counters(self) -> dict:
        """The command counters, as the ``status`` keys."""
        return {"commands_applied": self.applied, "commands_late": self.late,
                "commands_stale": self.stale, "commands_rejected": self.rejected,
                "command_timeouts": self.timeouts, "command_latency_us": self.latency_us,
                "last_rejection": self.last_rejection}


class StartGate:
    """Publish nothing until ``wait_for`` other nodes subscribe to every topic (a recorder)."""

    def __init__(self, wait_for: int, log_period_s: float = 5.0):
        self.wait_for = wait_for
        self.log_period_s = log_period_s
        self._next_log = 0.0

    def poll(self, subscribers: list, now_s: float) -> str | None:
        """``start`` once enough ``subscribers``; else ``log`` (say what it waits for, every
        ``log_period_s``) or None."""
        if len(subscribers) >= self.wait_for:
            return "start"
        if now_s >= self._next_log:
            self._next_log = now_s + self.log_period_s
            return "log"
        return None


#: The stick figure's markers: (id, namespace, kind, rgb, scale m, stick_figure key);
#: kind is a visualization_msgs/Marker type name.  The torso marker only for a walker with one.
MARKERS = (
    (0, "stance_leg", "LINE_STRIP", (0.85, 0.1, 0.1), 0.03, "stance"),
    (1, "swing_leg", "LINE_STRIP", (0.1, 0.3, 0.85), 0.03, "swing"),
    (2, "hip", "SPHERE", (0.2, 0.2, 0.2), 0.12, "hip"),
    (3, "ground", "LINE_STRIP", (0.4, 0.4, 0.4), 0.01, "ground"),
    (4, "ground_ticks", "LINE_LIST", (0.4, 0.4, 0.4), 0.01, "ticks"),
    (5, "torso", "LINE_STRIP", (0.1, 0.6, 0.2), 0.04, "torso"),
)


def markers_for(torso: bool) -> tuple:
    """The :data:`MARKERS` of a walker (with or without a torso)."""
    return MARKERS if torso else MARKERS[:5]
