"""Send missions as a user does, one new ``ros2 topic pub --once`` process each, count answers.

``python -m tests.bringup.mission_delivery --count 50`` starts ``quad serve`` (or joins a graph
already serving on ``--domain``), listens on ``/quad/status``, sends ``--count`` missions back to
back in the README's form, each from a new process (the real ``ros2`` CLI where it is on PATH
and ``--sender ros2``, else :mod:`tests.bringup.ros2_topic_pub`, which mirrors it), and prints
how many were answered, matched to their request by the answer's ``request_sha256`` (or, with
``--match goal``, by the accepted goal: answers of a graph that does not carry digests).

Every third request is malformed (so the answers are a mix of "accepted" and "rejected").
"""

from __future__ import annotations

import argparse
import hashlib
import json
import os
import re
import shutil
import signal
import subprocess
import sys
import tempfile
import threading
import time
from collections import defaultdict
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any

REPO = Path(__file__).resolve().parents[2]
STATUS = "/quad/status"


def request_text(i: int, mixed: bool = True) -> str:
    """The YAML of request ``i``: a distinct goal; if ``mixed``, every third is invalid."""
    horizon = 900 if mixed and i % 3 == 2 else 6
    return f"{{goal: [{1.0 + 0.01 * i:.2f}, 0.0, 1.0], horizon: {horizon}}}"


def sha256_hex(text: str) -> str:
    return hashlib.sha256(text.encode("utf-8")).hexdigest()


#: The README's flags. ``--keep-alive 1``: ros2cli's default 0.1 s ends the sender before a
#: busy planner has matched it, and then the sample is gone (the ``--keep-alive 0.1`` runs in
#: the README's "Sending missions"); a later extra argument overrides it.
README_FLAGS = ("--once", "--keep-alive", "1")


def sender_argv(text: str, sender: str, topic: str = "/quad/mission") -> list[str]:
    """The README's command line for ``text`` on ``topic`` (``data`` quoted in YAML single
    quotes)."""
    values = "{data: '" + text.replace("'", "''") + "'}"
    tail = [*README_FLAGS, topic, "std_msgs/msg/String", values]
    if sender == "ros2":
        return ["ros2", "topic", "pub", *tail]
    return [sys.executable, "-m", "tests.bringup.ros2_topic_pub", *tail]


@dataclass
class Tally:
    """Answers per request: by digest (or by goal), and every status event seen."""

    events: list[dict[str, Any]] = field(default_factory=list)
    lock: threading.Lock = field(default_factory=threading.Lock)

    def add(self, event: dict[str, Any]) -> None:
        with self.lock:
            self.events.append(event)

    def answers(self, texts: list[str], match: str) -> dict[int, int]:
        """Request index -> number of accepted/rejected answers that name it."""
        out: dict[int, int] = defaultdict(int)
        by_digest = {sha256_hex(t)[:16]: i for i, t in enumerate(texts)}
        by_goal = {round(1.0 + 0.01 * i, 2): i for i in range(len(texts))}
        with self.lock:
            events = list(self.events)
        for e in events:
            if e.get("event") not in ("accepted", "rejected"):
                continue
            if match == "digest":
                i = by_digest.get(str(e.get("request_sha256", "")))
            else:
                goal = e.get("goal")
                i = by_goal.get(round(float(goal[0]), 2)) if goal else None
            if i is not None:
                out[i] += 1
        return out


class StatusListener:
    """A ``/quad/status`` subscription in a private context on ``domain_id``, spun in a thread."""

    def __init__(self, domain_id: int, tally: Tally) -> None:
        import rclpy
        from rclpy.executors import SingleThreadedExecutor
        from std_msgs.msg import String

        from quad_msgs_py import convert

        self._rclpy = rclpy
        self._context = rclpy.Context()
        rclpy.init(context=self._context, domain_id=domain_id)
        self.node = rclpy.create_node("mission_delivery_listener", context=self._context)
        self.node.create_subscription(
            String, STATUS, lambda m: tally.add(json.loads(m.data)), convert.QOS_EVENTS
        )
        self._executor = SingleThreadedExecutor(context=self._context)
        self._executor.add_node(self.node)
        self._stop = False
        self._thread = threading.Thread(target=self._spin, daemon=True)
        self._thread.start()

    def _spin(self) -> None:
        while not self._stop:
            self._executor.spin_once(timeout_sec=0.05)

    def publishers(self) -> int:
        return self.node.count_publishers(STATUS)

    def close(self) -> None:
        self._stop = True
        self._thread.join(timeout=5)
        self._executor.shutdown()
        self.node.destroy_node()
        self._rclpy.try_shutdown(context=self._context)


#: The output readers of the serves started here, by pid.
_DRAINERS: dict[int, threading.Thread] = {}


def start_serve(
    bag: Path, log: Any = None, domain_id: int | None = None, extra: tuple[str, ...] = ()
) -> tuple[subprocess.Popen[str], int]:
    """``quad serve`` (recording to ``bag``) as a subprocess once it serves; and its domain
    (``domain_id``, else the caller's ``ROS_DOMAIN_ID``). ``log`` gets every output line, from
    start-up to exit (:func:`stop_serve` waits for the last ones); ``extra``: more options of
    ``quad serve`` (``--replan``)."""
    cmd = [sys.executable, "-m", "quad_bringup.cli", "serve", "--profile", "tuned", *extra]
    if domain_id is not None:
        cmd += ["--domain", str(domain_id)]
    cmd += ["--bag", str(bag)]
    serve = subprocess.Popen(
        cmd,
        stdout=subprocess.PIPE,
        stderr=subprocess.STDOUT,
        text=True,
        cwd=REPO,
        env={**os.environ, "PYTHONUNBUFFERED": "1"},
    )
    assert serve.stdout is not None
    domain = None
    try:
        for line in serve.stdout:
            if log is not None:
                log(line.rstrip())
            found = re.search(r"domain (\d+)", line)
            if found and domain is None:
                domain = int(found.group(1))
            if "serving" in line:
                break
        if domain is None:
            raise RuntimeError("quad serve did not say which domain it serves")
    except BaseException:  # never leave a graph running behind a failed start
        serve.kill()
        raise RuntimeError(f"quad serve did not start: {serve.communicate()[0][-2000:]}") from None

    # keep draining its output so it never blocks on a full pipe
    def drain() -> None:
        assert serve.stdout is not None
        for line in serve.stdout:
            if log is not None:
                log(line.rstrip())

    _DRAINERS[serve.pid] = threading.Thread(target=drain, daemon=True)
    _DRAINERS[serve.pid].start()
    return serve, domain


def stop_serve(serve: subprocess.Popen[str]) -> int:
    """SIGINT (SIGKILL after 60 s); its exit code, once its output has been read to the end."""
    serve.send_signal(signal.SIGINT)
    try:
        code = serve.wait(timeout=60)
    except subprocess.TimeoutExpired:
        serve.kill()
        code = serve.wait()
    drainer = _DRAINERS.pop(serve.pid, None)
    if drainer is not None:
        drainer.join(timeout=10)
    return code


@dataclass(frozen=True)
class Delivery:
    texts: list[str]
    answers: dict[int, int]
    sender_codes: list[int]
    send_wall_s: float
    events: list[dict[str, Any]]
    #: requests unanswered after the first pass and sent again (``deliver(resend=True)``)
    resent: list[int] = field(default_factory=list)

    @property
    def answered(self) -> int:
        return sum(1 for i in range(len(self.texts)) if self.answers.get(i, 0) >= 1)

    @property
    def duplicated(self) -> int:
        return sum(1 for n in self.answers.values() if n > 1)


def deliver(
    domain_id: int,
    count: int,
    *,
    sender: str = "mirror",
    match: str = "digest",
    settle_s: float = 5.0,
    extra_args: tuple[str, ...] = (),
    mixed: bool = True,
    parallel: int = 1,
    resend: bool = False,
) -> Delivery:
    """Send ``count`` requests back to back, each from a new process, and count the answers.

    ``parallel`` > 1 starts the senders in waves of that many processes at once (one new
    process per request still; more discovery traffic at a time, less wall time).
    ``resend``: a request still unanswered ``settle_s`` after the last send is sent once
    more, as a user who sees no answer on ``/quad/status`` does (listed in ``resent``).
    """
    tally = Tally()
    listener = StatusListener(domain_id, tally)
    env = {**os.environ, "ROS_DOMAIN_ID": str(domain_id)}
    env.setdefault("ROS_AUTOMATIC_DISCOVERY_RANGE", "LOCALHOST")
    texts = [request_text(i, mixed) for i in range(count)]
    codes: list[int] = []
    resent: list[int] = []
    try:
        deadline = time.monotonic() + 20.0
        while listener.publishers() < 1 and time.monotonic() < deadline:
            time.sleep(0.05)
        time.sleep(0.5)  # the listener's subscription matched the status publishers

        def send(batch: list[str]) -> list[int]:
            out: list[int] = []
            for start in range(0, len(batch), parallel):
                wave = [
                    subprocess.Popen(
                        sender_argv(text, sender) + list(extra_args),
                        cwd=REPO,
                        env=env,
                        stdout=subprocess.DEVNULL,
                        stderr=subprocess.DEVNULL,
                    )
                    for text in batch[start : start + parallel]
                ]
                out.extend(proc.wait(timeout=60) for proc in wave)
            return out

        def settle() -> None:
            deadline = time.monotonic() + settle_s
            while time.monotonic() < deadline:
                if len(tally.answers(texts, match)) == count:
                    break
                time.sleep(0.1)
            time.sleep(0.5)  # a late duplicate would show up here

        t0 = time.monotonic()
        codes = send(texts)
        send_wall_s = time.monotonic() - t0
        settle()
        answered = tally.answers(texts, match)
        resent = [i for i in range(count) if answered.get(i, 0) == 0] if resend else []
        if resent:
            codes += send([texts[i] for i in resent])
            settle()
    finally:
        listener.close()
    answers = dict(tally.answers(texts, match))
    return Delivery(texts, answers, codes, send_wall_s, tally.events, resent)


def main(argv: list[str] | None = None) -> int:
    p = argparse.ArgumentParser(prog="python -m tests.bringup.mission_delivery")
    p.add_argument("--count", type=int, default=50)
    p.add_argument("--domain", type=int, default=None, help="join a graph serving there")
    p.add_argument("--sender", choices=("mirror", "ros2"), default="mirror")
    p.add_argument("--match", choices=("digest", "goal"), default="digest")
    p.add_argument("--all-valid", action="store_true", help="no malformed requests")
    p.add_argument("--parallel", type=int, default=1, help="senders started at once")
    p.add_argument("extra", nargs="*", help="extra sender arguments, after --")
    args = p.parse_args(argv)
    if args.sender == "ros2" and shutil.which("ros2") is None:
        print("no ros2 on PATH", file=sys.stderr)
        return 2
    serve = None
    domain = args.domain
    started = time.monotonic()
    if domain is None:
        bag = Path(tempfile.mkdtemp(prefix="mission-delivery-")) / "bag"
        serve, domain = start_serve(bag)
        print(f"quad serve on domain {domain}, bag {bag}", file=sys.stderr)
    try:
        result = deliver(
            domain,
            args.count,
            sender=args.sender,
            match=args.match,
            extra_args=tuple(args.extra),
            mixed=not args.all_valid,
            parallel=args.parallel,
        )
    finally:
        if serve is not None:
            stop_serve(serve)
    missed = [i for i in range(args.count) if result.answers.get(i, 0) == 0]
    print(
        json.dumps(
            {
                "count": args.count,
                "answered": result.answered,
                "duplicated": result.duplicated,
                "missed": missed,
                "sender_exit_codes": sorted(set(result.sender_codes)),
                "send_wall_s": round(result.send_wall_s, 1),
                "per_request_s": round(result.send_wall_s / max(1, args.count), 2),
                "total_wall_s": round(time.monotonic() - started, 1),
            }
        )
    )
    return 0 if result.answered == args.count and not result.duplicated else 1


if __name__ == "__main__":
    raise SystemExit(main())
