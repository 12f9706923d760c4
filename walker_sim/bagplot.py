"""Fig. 6-style plot of a recorded run, straight from a (possibly damaged) bag.

Top panel: the actual TOP pitch rate at each step and the desired TOP pitch
rate against sim time; bottom panel: the step angle and ankle torque commanded
at each TOP.  The topics are those of ``docs/ros_interface.md``
(:mod:`walker_sim.ros_msgs`); the first joint name found wins:

================  ================  ===============================================
quantity          topic             where in the message
================  ================  ===============================================
TOP pitch rate    ``top``           JointState ``velocity`` of ``stance_pitch``
                                    (else ``stance``; else the first joint), rad/s
desired TOP rate  ``active_policy`` JSON key ``top_pitch_rate`` (the active policy's
                                    equilibrium), rad/s; else a ``step_command`` /
                                    ``top`` joint ``desired_top_pitch_rate`` or a
                                    ``status`` key ``desired_top_pitch_rate``
step angle        ``step_command``  ``position`` of ``hip_pitch`` (else
                                    ``step_angle``; else the first joint), rad
ankle torque      ``step_command``  ``effort`` of ``stance_pitch`` (else
                                    ``ankle_torque``, ``ankle``), N m
torso target      ``step_command``  ``position`` of ``torso_pitch``, rad (walker with a
                                    torso: a third panel)
TOP torso angle   ``top``           ``position`` of ``torso_pitch``, rad
roll at TOP       ``top``           ``position`` / ``velocity`` of ``stance_roll``, rad,
                                    rad/s (walker with roll: a third panel)
step roll         ``step_command``  ``position`` of ``hip_roll``, rad
time              ``top``,          ``header.stamp`` (sim time); a new
                  ``step_command``  ``active_policy`` starts at the stamp of the
                                    first ``step_command`` received after it (the
                                    switch takes effect at the next TOP); ``status``
                                    is placed by its receive time
================  ================  ===============================================
"""
from __future__ import annotations

import bisect
import json
from pathlib import Path

import matplotlib

matplotlib.use("Agg")
import matplotlib.pyplot as plt  # noqa: E402
import numpy as np  # noqa: E402

from walker_sim.bag import BagReader, BagUnreadableError, message_definition  # noqa: E402

TOP_RATE_JOINTS = ("stance_pitch", "stance")
DESIRED_JOINTS = ("desired_top_pitch_rate",)
DESIRED_KEYS = ("desired_top_pitch_rate",)
POLICY_KEY = "top_pitch_rate"          # in the active_policy JSON
STEP_ANGLE_JOINTS = ("hip_pitch", "step_angle")
ANKLE_TORQUE_JOINTS = ("stance_pitch", "ankle_torque", "ankle")
TORSO_JOINTS = ("torso_pitch",)


def _topic(namespace: str, name: str) -> str:
    ns = namespace.strip("/")
    return f"/{ns}/{name}" if ns else f"/{name}"


def _decoder(info):
    from mcap.records import Schema
    from mcap_ros2.decoder import DecoderFactory

    d = info.definition or message_definition(info.type_name)
    return DecoderFactory().decoder_for(
        "cdr", Schema(id=info.channel_id, name=d.type_name, encoding=d.encoding,
                      data=d.text.encode("utf-8")))


def _joint(msg, names, fields, fallback: int | None):
    """Value of the first joint in ``names`` from the first non-empty array in ``fields``."""
    joints = list(msg.name)
    index = next((joints.index(n) for n in names if n in joints), fallback)
    if index is None:
        return None
    for f in fields:
        arr = getattr(msg, f)
        if len(arr) > index:
            return float(arr[index])
    return None


def _stamp(msg) -> float:
    s = msg.header.stamp
    return s.sec + s.nanosec * 1e-9


def _desired(rows: dict, topic: dict, tops: list, cmds: list, to_sim) -> tuple:
    """[(sim time, desired TOP pitch rate)] and where they came from (see the module table)."""
    out = []
    # a new policy answers the next TOP: it starts at the first command received after it
    answers = sorted((c[0], c[1]) for c in cmds) or sorted((t[0], t[1]) for t in tops)
    logs = [a[0] for a in answers]
    for log, msg in rows[topic["active_policy"]]:
        try:
            rate = float(json.loads(msg.data)[POLICY_KEY])
        except (ValueError, KeyError, TypeError):
            continue
        k = bisect.bisect_left(logs, log)
        out.append((answers[k][1] if k < len(answers) else to_sim(log), rate))
    if out:
        return out, f"{topic['active_policy']} {POLICY_KEY}"
    for label, series in ((topic["step_command"], [(c[1], c[4]) for c in cmds]),
                          (topic["top"], [(t[1], t[3]) for t in tops])):
        out = [(t, v) for t, v in series if v is not None]
        if out:
            return out, f"{label} joint {DESIRED_JOINTS[0]}"
    for log, st in rows[topic["status"]]:
        kv = {k.key: k.value for k in st.values}
        for key in DESIRED_KEYS:
            try:
                out.append((to_sim(log), float(kv[key])))
            except (KeyError, ValueError):
                continue
    return out, (f"{topic['status']} key {DESIRED_KEYS[0]}" if out else None)


def plot_bag(bag_dir, out_png, namespace: str = "") -> dict:
    """Draw the Fig. 6-style figure of the run in ``bag_dir`` to ``out_png``.

    ``namespace``: the walker's namespace (``"/w1"``) whose ``top``,
    ``step_command``, ``active_policy`` and ``status`` topics to use.
    Returns a summary dict: ``png``, ``counts`` (messages read per topic), ``steps``, ``commands``,
    ``t_start_s``/``t_end_s``/``duration_s`` (sim time), ``desired_source``,
    ``series`` (the plotted values),
    ``complete``, ``lost_messages``, ``lost_per_topic``, ``unreadable_bytes``,
    ``damage`` (what was lost, in words) and ``warnings``.  Raises
    :class:`BagUnreadableError` if nothing in the bag can be read.
    """
    reader = BagReader(bag_dir)
    topics = reader.topics()
    if not topics:
        raise BagUnreadableError(f"nothing could be read from {bag_dir}:\n{reader.report.describe()}")
    topic = {n: _topic(namespace, n) for n in ("top", "step_command", "status", "active_policy")}
    top_t, step_t = topic["top"], topic["step_command"]
    decoders = {t: _decoder(topics[t]) for t in topic.values() if t in topics}
    rows = {t: [] for t in topic.values()}
    for m in reader.messages(list(decoders)):
        rows[m.topic].append((m.log_time_ns, decoders[m.topic](m.data)))
    report = reader.report
    warnings = []

    tops = [(log, _stamp(msg), _joint(msg, TOP_RATE_JOINTS, ("velocity", "position"), 0),
             _joint(msg, DESIRED_JOINTS, ("velocity", "position"), None)) for log, msg in rows[top_t]]
    cmds = [(log, _stamp(msg), _joint(msg, STEP_ANGLE_JOINTS, ("position",), 0),
             _joint(msg, ANKLE_TORQUE_JOINTS, ("effort", "position"), 1),
             _joint(msg, DESIRED_JOINTS, ("velocity", "position"), None)) for log, msg in rows[step_t]]
    # the walker with a torso: torso angle at each TOP and the commanded torso target
    top_torso = [_joint(msg, TORSO_JOINTS, ("position",), None) for _log, msg in rows[top_t]]
    cmd_torso = [_joint(msg, TORSO_JOINTS, ("position",), None) for _log, msg in rows[step_t]]
    has_torso = any(v is not None for v in top_torso)
    top_roll = [(_joint(msg, ("stance_roll",), ("position",), None),
                 _joint(msg, ("stance_roll",), ("velocity",), None)) for _log, msg in rows[top_t]]
    cmd_roll = [_joint(msg, ("hip_roll",), ("position",), None) for _log, msg in rows[step_t]]
    has_roll = any(v[0] is not None for v in top_roll)
    # sim time of a receive time, from the stamped messages (the others carry no stamp)
    stamped = sorted([(r[0], r[1]) for r in tops] + [(r[0], r[1]) for r in cmds])
    if stamped and all(s == 0.0 for _l, s in stamped):
        warnings.append("header stamps are all zero: time axis is receive time")
        stamped = []
    if stamped:
        logs = np.array([s[0] for s in stamped], dtype=float)
        sims = np.array([s[1] for s in stamped])

        def to_sim(log):
            return float(np.interp(log, logs, sims))
    else:
        first = min([r[0] for rs in rows.values() for r in rs] or [0])

        def to_sim(log):
            return (log - first) * 1e-9
        tops = [(lg, to_sim(lg), *rest) for lg, _s, *rest in tops]
        cmds = [(lg, to_sim(lg), *rest) for lg, _s, *rest in cmds]

    desired, source = _desired(rows, topic, tops, cmds, to_sim)
    if not tops:
        warnings.append(f"no {top_t} messages: no actual TOP pitch rate to plot")
    if not cmds:
        warnings.append(f"no {step_t} messages: no step angle / ankle torque to plot")
    if not desired:
        warnings.append("no desired TOP pitch rate found (see walker_sim.bagplot for the fields read)")

    if has_torso or has_roll:
        fig, (a1, a2, a3) = plt.subplots(3, 1, figsize=(8, 8), sharex=True)
    else:
        fig, (a1, a2) = plt.subplots(2, 1, figsize=(8, 6), sharex=True)
    times = [t[1] for t in tops] + [c[1] for c in cmds]
    if desired:
        d = sorted(desired)
        d.append((max(times + [d[-1][0]]), d[-1][1]))   # the last policy holds to the end
        a1.step([x[0] for x in d], [x[1] for x in d], "k--", where="post", label="desired")
    if tops:
        a1.plot([t[1] for t in tops], [t[2] for t in tops], "r-", marker=".", label="actual")
    a1.set_ylabel("TOP pitch rate (rad/s)")
    a1.grid(alpha=0.3)
    title = f"TOP pitch rate and commands from bag {Path(reader.bag_dir).name}" + (f" ({namespace})" if namespace else "")
    if not report.ok:
        lost = report.lost_messages
        title += ("\nbag damaged" if report.complete
                  else "\nbag incomplete (recorder killed or file cut)")
        title += (f", {lost} messages lost" if lost else "") + ": plotted what was readable"
    a1.set_title(title, fontsize=10)
    if cmds:
        t_cmd = [c[1] for c in cmds]
        a2.step(t_cmd, [c[2] for c in cmds], "r--", where="post", label="step angle (rad)")
        a2.step(t_cmd, [c[3] for c in cmds], "b-", where="post", label="ankle torque (N m)")
    a2.set_ylabel("command")
    a2.grid(alpha=0.3)
    axes = (a1, a2)
    if has_torso or has_roll:   # third panel: the extra coordinate at each TOP and its command
        axes = (a1, a2, a3)
        if has_torso:
            at_top = [("torso angle at TOP (rad)", "g-",
                       [(t[1], v) for t, v in zip(tops, top_torso) if v is not None])]
            command, label, ylabel = cmd_torso, "torso target (rad)", "torso (rad)"
        else:
            tr = [(t[1], r, rr) for t, (r, rr) in zip(tops, top_roll) if r is not None]
            at_top = [("roll at TOP (rad)", "g-", [(x[0], x[1]) for x in tr]),
                      ("roll rate at TOP (rad/s)", "m-", [(x[0], x[2]) for x in tr])]
            command, label, ylabel = cmd_roll, "lateral placement step_roll (rad)", "roll"
        for name, style, pts in at_top:
            a3.plot([x[0] for x in pts], [x[1] for x in pts], style, marker=".", label=name)
        cp = [(c[1], v) for c, v in zip(cmds, command) if v is not None]
        if cp:
            a3.step([x[0] for x in cp], [x[1] for x in cp], "k--", where="post", label=label)
        a3.set_ylabel(ylabel)
        a3.grid(alpha=0.3)
    axes[-1].set_xlabel("sim time (s)")
    for dmg in report.damage:   # shade what the damaged chunks covered
        if dmg.start_ns is not None and dmg.end_ns is not None:
            for a in axes:
                a.axvspan(to_sim(dmg.start_ns), to_sim(dmg.end_ns), color="0.85", zorder=0)
    for a in axes:
        if a.get_legend_handles_labels()[0]:
            a.legend(loc="lower right", fontsize=8)
    fig.tight_layout()
    out = Path(out_png)
    out.parent.mkdir(parents=True, exist_ok=True)
    fig.savefig(out, dpi=110)
    plt.close(fig)

    return {
        "png": str(out),
        "bag": str(reader.bag_dir),
        "namespace": namespace,
        "counts": dict(report.per_topic),
        "steps": len(tops),
        "commands": len(cmds),
        "t_start_s": min(times) if times else None,
        "t_end_s": max(times) if times else None,
        "duration_s": (max(times) - min(times)) if times else 0.0,
        "desired_source": source,
        "series": {   # what was plotted (sim time s, rad/s, rad, N m)
            "top_time_s": [t[1] for t in tops], "top_pitch_rate": [t[2] for t in tops],
            "command_time_s": [c[1] for c in cmds], "step_angle": [c[2] for c in cmds],
            "ankle_torque": [c[3] for c in cmds],
            "top_torso_angle": [v for v in top_torso if v is not None] if has_torso else [],
            "torso_target": [v for v in cmd_torso if v is not None] if has_torso else [],
            "top_roll": [r for r, _rr in top_roll if r is not None] if has_roll else [],
            "step_roll": [v for v in cmd_roll if v is not None] if has_roll else [],
            "desired_time_s": [d[0] for d in sorted(desired)],
            "desired_top_pitch_rate": [d[1] for d in sorted(desired)],
        },
        "complete": report.complete,
        "ok": report.ok,
        "lost_messages": report.lost_messages,
        "lost_per_topic": {t: n for t, n in report.lost_per_topic.items() if n},
        "unreadable_bytes": report.unreadable_bytes,
        "damage": [d.describe() for d in report.damage],
        "report": report.describe(),
        "warnings": warnings,
    }
