"""A realtime ``quad serve`` under CPU load: how late commands come and how the vehicle holds.

``python -m tests.bringup.realtime_hold [--burners N] [--seconds S]`` starts ``quad serve``
(realtime, private domain) beside N busy-loop processes, sends the obstacle mission with
``quad send`` after 3 s, lets it fly S more seconds, stops, and reads the bag. Prints one JSON
object: the largest tilt on the pad (before the plan starts) and over the run, how many
commands the sim's clock had passed when they were recorded (later than 20 ms; the latest),
and the pace: sim seconds per wall second of ``/clock`` as a listener here receives it
(least squares over the run after the first command).

Run it on two commits to compare the realtime pacing (``realtime_command_wait_s`` in
``config/sim.yaml``: 0 flies the newest command at once, the ZOH of before).
"""

from __future__ import annotations

import argparse
import json
import math
import os
import signal
import subprocess
import sys
import tempfile
import threading
import time
from pathlib import Path
from typing import Any

import numpy as np


class _ClockListener:
    """(wall, sim) of every /clock this process receives, on its own executor thread."""

    def __init__(self, domain_id: int) -> None:
        import rclpy
        from rclpy.executors import SingleThreadedExecutor
        from rosgraph_msgs.msg import Clock

        self.samples: list[tuple[float, float]] = []
        self.context = rclpy.Context()
        rclpy.init(context=self.context, domain_id=domain_id)
        self.node = rclpy.create_node("pace_listener", context=self.context)
        self.node.create_subscription(Clock, "/clock", self._on_clock, 10)
        self.executor = SingleThreadedExecutor(context=self.context)
        self.executor.add_node(self.node)
        self.thread = threading.Thread(target=self.executor.spin, daemon=True)
        self.thread.start()

    def _on_clock(self, msg: Any) -> None:
        self.samples.append((time.monotonic(), msg.clock.sec + msg.clock.nanosec * 1e-9))

    def pace(self) -> float:
        data = np.array([s for s in self.samples if s[1] > 0.0])
        return float(np.polyfit(data[:, 0], data[:, 1], 1)[0])

    def close(self) -> None:
        import rclpy

        self.executor.shutdown()
        self.node.destroy_node()
        rclpy.try_shutdown(context=self.context)


def _fly(bag: Path, burners: int, seconds: float) -> float:
    """Fly; the pace (sim s per wall s)."""
    from quad_bringup.domain import acquire_domain

    burn = [subprocess.Popen([sys.executable, "-c", "while True: pass"]) for _ in range(burners)]
    lock = acquire_domain()
    env = {
        **os.environ,
        "PYTHONUNBUFFERED": "1",
        "ROS_AUTOMATIC_DISCOVERY_RANGE": "LOCALHOST",
        "ROS_DOMAIN_ID": str(lock.domain_id),
    }
    cli = [sys.executable, "-m", "quad_bringup.cli"]
    serve = subprocess.Popen(
        [*cli, "serve", "--bag", str(bag)],
        stdout=subprocess.PIPE,
        stderr=subprocess.STDOUT,
        text=True,
        env=env,
    )
    try:
        assert serve.stdout is not None
        for line in serve.stdout:
            if "serving" in line:
                break
        threading.Thread(target=serve.stdout.read, daemon=True).start()
        os.environ["ROS_AUTOMATIC_DISCOVERY_RANGE"] = "LOCALHOST"
        listener = _ClockListener(lock.domain_id)
        time.sleep(3.0)
        subprocess.run(
            [*cli, "send", "name: obstacle"], check=True, env=env, capture_output=True, timeout=60
        )
        time.sleep(seconds)
        pace = listener.pace()
        listener.close()
        return pace
    finally:
        serve.send_signal(signal.SIGINT)
        serve.wait(timeout=60)
        for b in burn:
            b.kill()
        lock.release()


def _read(bag: Path) -> dict[str, Any]:
    from nav_msgs.msg import Odometry
    from rclpy.serialization import deserialize_message
    from rosbags.highlevel import AnyReader

    from quad_msgs_py import decode

    tilts: list[tuple[float, float]] = []
    late: list[float] = []
    clock_s = 0.0
    start_s = math.inf
    with AnyReader([bag]) as reader:
        wanted = {"/quad/state", "/quad/actuator_cmd", "/clock", "/quad/status"}
        conns = [c for c in reader.connections if c.topic in wanted]
        for conn, _t, raw in reader.messages(connections=conns):
            if conn.topic == "/quad/state":
                state = decode.state_from_msg(deserialize_message(raw, Odometry))
                tilts.append((state.stamp_s, math.hypot(*state.euler_rad[:2])))
                continue
            msg = reader.deserialize(raw, conn.msgtype)
            if conn.topic == "/clock":
                clock_s = decode.time_from_msg(msg.clock)
            elif conn.topic == "/quad/actuator_cmd":
                late.append(clock_s - decode.time_from_msg(msg.header.stamp))
            else:
                event = json.loads(msg.data)
                if event.get("event") == "planned":
                    start_s = min(start_s, float(event["start_stamp_s"]))
    tilt = np.array(tilts)
    lateness = np.array(late)
    return {
        "plan_start_s": start_s,
        "pad_max_tilt_rad": float(tilt[tilt[:, 0] < start_s, 1].max()),
        "max_tilt_rad": float(tilt[:, 1].max()),
        "commands": int(lateness.size),
        "commands_late_over_20ms": int((lateness > 0.02).sum()),
        "latest_s": float(lateness.max()),
        "sim_s": float(tilt[-1, 0]),
    }


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--burners", type=int, default=2)
    parser.add_argument("--seconds", type=float, default=25.0)
    args = parser.parse_args()
    with tempfile.TemporaryDirectory() as tmp:
        bag = Path(tmp) / "bag"
        pace = _fly(bag, args.burners, args.seconds)
        print(
            json.dumps({"burners": args.burners, "sim_s_per_wall_s": round(pace, 4), **_read(bag)})
        )


if __name__ == "__main__":
    main()
