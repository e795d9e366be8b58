"""What a Foxglove client sees of a live flight, drawn with the report's matplotlib plotting.

``python -m quad_analysis.live_view [MISSION] --out docs/figures/watching_a_flight.png``

No browser renders the Foxglove app on the build machines, so the README's "Watching a
flight" picture is made this way: the mission is flown (``quad run MISSION --foxglove``), a
WebSocket client (:class:`quad_bag.foxglove_client.FoxgloveClient`) subscribes to every
channel the live bridge advertises, and what it received (CDR, decoded with rosbags' Jazzy
types) is drawn in the layout of ``docs/viewers/quad.foxglove-layout.json``: the 3D scene
(planned path, obstacle and goal markers, the ``world -> base_link`` frame from ``/tf``),
position, attitude and rotor speeds vs sim time, and the status events.
"""

from __future__ import annotations

import argparse
import json
import socket
import subprocess
import sys
from collections.abc import Sequence
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any

import numpy as np
from matplotlib.figure import Figure

from quad_analysis.figures import FLOWN, GOAL, OBSTACLE, REFERENCE, save
from quad_bag.foxglove_client import FoxgloveClient
from quad_msgs_py import attitude, topics

__all__ = ["LiveCapture", "capture_flight", "live_view_figure", "main"]

_AXIS_COLOURS = ("tab:red", "tab:green", "tab:blue")


@dataclass
class LiveCapture:
    """Decoded messages per topic, in arrival order: (log time [ns], message)."""

    messages: dict[str, list[tuple[int, Any]]] = field(default_factory=dict)
    advertised: dict[str, str] = field(default_factory=dict)

    def of(self, topic: str) -> list[Any]:
        return [m for _, m in self.messages.get(topic, [])]


def _free_port() -> int:
    with socket.socket() as s:
        s.bind(("127.0.0.1", 0))
        return int(s.getsockname()[1])


def capture_flight(mission: str, extra: Sequence[str] = ()) -> tuple[LiveCapture, str]:
    """Fly ``mission`` with a live bridge, record what a client receives; (capture, run output)."""
    from rosbags.typesys import Stores, get_typestore

    store = get_typestore(Stores.ROS2_JAZZY)
    port = _free_port()
    cmd = [sys.executable, "-m", "quad_bringup.cli", "run", mission, "--foxglove"]
    cmd += [f"127.0.0.1:{port}", *extra]
    proc = subprocess.Popen(cmd, stdout=subprocess.PIPE, stderr=subprocess.STDOUT)
    out = LiveCapture()
    try:
        with FoxgloveClient(f"ws://127.0.0.1:{port}", max_queue=None).connect(120.0) as client:
            client.wait_for_topics([topics.STATE, "/tf", topics.MARKERS], timeout_s=120.0)
            out.advertised = {t: c.schema_name for t, c in client.channels.items()}
            client.subscribe(sorted(client.channels))
            while proc.poll() is None and not client.closed:
                for topic, frame in client.recv_frames(0.5):
                    msg = store.deserialize_cdr(frame.payload, out.advertised[topic])
                    out.messages.setdefault(topic, []).append((frame.log_time_ns, msg))
    finally:
        text = proc.communicate(timeout=120)[0].decode(errors="replace")
    return out, text


def _stamp_s(header: Any) -> float:
    return float(header.stamp.sec) + 1e-9 * float(header.stamp.nanosec)


def _draw_marker(ax: Any, marker: Any) -> None:
    p, s = marker.pose.position, marker.scale
    if marker.type == 2:  # SPHERE
        u, v = np.mgrid[0 : 2 * np.pi : 24j, 0 : np.pi : 12j]
        colour = GOAL if marker.ns == "goal" else OBSTACLE
        ax.plot_wireframe(
            p.x + 0.5 * s.x * np.cos(u) * np.sin(v),
            p.y + 0.5 * s.y * np.sin(u) * np.sin(v),
            p.z + 0.5 * s.z * np.cos(v),
            color=colour,
            lw=0.5,
            alpha=0.6,
        )
    elif marker.type == 3:  # CYLINDER, its axis along z
        th, z = np.mgrid[0 : 2 * np.pi : 32j, -0.5:0.5:6j]
        ax.plot_wireframe(
            p.x + 0.5 * s.x * np.cos(th),
            p.y + 0.5 * s.y * np.sin(th),
            p.z + s.z * z,
            color=OBSTACLE,
            lw=0.5,
            alpha=0.6,
        )


def _draw_frame(ax: Any, transform: Any, size_m: float) -> None:
    t, q = transform.translation, transform.rotation
    rot = attitude.rotation_from_quaternion([q.x, q.y, q.z, q.w])
    for axis in range(3):
        tip = size_m * rot[:, axis]
        ax.plot(
            [t.x, t.x + tip[0]],
            [t.y, t.y + tip[1]],
            [t.z, t.z + tip[2]],
            color=_AXIS_COLOURS[axis],
            lw=1.2,
        )


def live_view_figure(cap: LiveCapture, title: str, frames_shown: int = 12) -> Figure:
    """The layout's panels, drawn from a capture of the live bridge."""
    fig = Figure(figsize=(14.0, 8.0), dpi=100)
    grid = fig.add_gridspec(
        4,
        2,
        width_ratios=(1.2, 1.0),
        hspace=0.6,
        wspace=0.08,
        left=0.0,
        right=0.98,
        top=0.95,
        bottom=0.06,
    )
    ax3: Any = fig.add_subplot(grid[:, 0], projection="3d")
    states = cap.of(topics.STATE)
    t_s = np.array([_stamp_s(m.header) for m in states])
    pos = np.array(
        [[m.pose.pose.position.x, m.pose.pose.position.y, m.pose.pose.position.z] for m in states]
    )
    quat = [m.pose.pose.orientation for m in states]
    euler_deg = np.degrees(
        np.array([attitude.euler_from_quaternion([q.x, q.y, q.z, q.w]) for q in quat])
    )
    ax3.plot(pos[:, 0], pos[:, 1], pos[:, 2], color=FLOWN, lw=2.2, label="/quad/state (flown)")
    paths = cap.of(topics.PLANNED_PATH)
    if paths:  # on top of the flown path, which follows it within centimetres
        ref = np.array(
            [[p.pose.position.x, p.pose.position.y, p.pose.position.z] for p in paths[-1].poses]
        )
        ax3.plot(
            ref[:, 0],
            ref[:, 1],
            ref[:, 2],
            color=REFERENCE,
            ls="--",
            lw=1.2,
            label="/quad/planned_path",
        )
    for array in cap.of(topics.MARKERS)[-1:]:
        for marker in array.markers:
            _draw_marker(ax3, marker)
    tfs = [m.transforms[0] for m in cap.of("/tf")]
    span = float(np.max(np.ptp(pos, axis=0))) if len(pos) else 1.0
    for k in np.linspace(0, len(tfs) - 1, min(frames_shown, len(tfs))).astype(int):
        _draw_frame(ax3, tfs[k].transform, 0.08 * max(span, 1.0))
    ax3.plot([], [], color=_AXIS_COLOURS[0], label="/tf world -> base_link (x, y, z axes)")
    lo, hi = pos.min(axis=0), pos.max(axis=0)
    centre, half = (lo + hi) / 2.0, max(float(np.max(hi - lo)) * 0.6, 1.0)
    ax3.set_xlim(centre[0] - half, centre[0] + half)
    ax3.set_ylim(centre[1] - half, centre[1] + half)
    ax3.set_zlim(centre[2] - half, centre[2] + half)
    ax3.set_box_aspect((1.0, 1.0, 1.0))
    ax3.set_xlabel("x, east [m]")
    ax3.set_ylabel("y, north [m]")
    ax3.set_zlabel("z, up [m]")
    ax3.view_init(elev=22.0, azim=-60.0)
    ax3.legend(loc="upper left", fontsize=8)
    ax3.set_title(title, fontsize=10)

    def panel(row: int, label: str) -> Any:
        ax = fig.add_subplot(grid[row, 1])
        ax.set_title(label, fontsize=9)
        ax.grid(alpha=0.3)
        ax.tick_params(labelsize=8)
        return ax

    ax = panel(0, "Position [m], world frame (/quad/state)")
    for i, name in enumerate("xyz"):
        ax.plot(t_s, pos[:, i], lw=1.2, label=name)
    ax.legend(fontsize=7, loc="best")
    ax = panel(1, "Attitude [deg] (roll, pitch, yaw of the state's quaternion)")
    for i, name in enumerate(("roll", "pitch", "yaw")):
        ax.plot(t_s, euler_deg[:, i], lw=1.2, label=name)
    ax.legend(fontsize=7, loc="best")
    ax = panel(2, "Commanded rotor speeds [rad/s] (/quad/actuator_cmd)")
    cmds = cap.of(topics.ACTUATOR_CMD)
    if cmds:
        tc = [_stamp_s(m.header) for m in cmds]
        speeds = np.array([list(m.velocity) for m in cmds])
        for i, name in enumerate(topics.ROTOR_NAMES):
            ax.plot(tc, speeds[:, i], lw=1.0, label=name)
        ax.legend(fontsize=6, loc="best", ncol=2)
    ax.set_xlabel("sim time [s]", fontsize=8)
    ax = fig.add_subplot(grid[3, 1])
    ax.axis("off")
    ax.set_title("Status (/quad/status)", fontsize=9)
    lines = []
    for msg in cap.of(topics.STATUS)[-6:]:
        try:
            event = json.loads(msg.data)
            lines.append(
                f"{event.get('stamp_s', 0.0):6.2f} s  {event.get('source', '')}: "
                f"{event.get('event', '')} {event.get('reason', '')}"[:90]
            )
        except ValueError:
            lines.append(msg.data[:90])
    ax.text(0.0, 1.0, "\n".join(lines), va="top", family="monospace", fontsize=7)
    counts = ", ".join(f"{t} {len(v)}" for t, v in sorted(cap.messages.items()))
    fig.text(0.01, 0.005, f"received by a Foxglove WebSocket client: {counts}", fontsize=7)
    return fig


def main(argv: Sequence[str] | None = None) -> int:
    parser = argparse.ArgumentParser(prog="python -m quad_analysis.live_view", description=__doc__)
    parser.add_argument("mission", nargs="?", default="obstacle")
    parser.add_argument("--out", type=Path, default=Path("watching_a_flight.png"))
    args, extra = parser.parse_known_args(list(sys.argv[1:] if argv is None else argv))
    cap, text = capture_flight(args.mission, extra)
    if not cap.of(topics.STATE):
        print(text[-3000:], file=sys.stderr)
        return 1
    title = f"quad run {args.mission} --foxglove: the live view, as a client received it"
    save(live_view_figure(cap, title), args.out)
    print(
        f"wrote {args.out}: " + ", ".join(f"{t}={len(v)}" for t, v in sorted(cap.messages.items()))
    )
    return 0


if __name__ == "__main__":
    sys.exit(main())
