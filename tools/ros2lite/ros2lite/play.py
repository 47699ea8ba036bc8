"""`ros2 bag play`: republishes a bag's recorded CDR bytes with rosbag2 Jazzy's options and timing.

The bag (a folder with metadata.yaml, or one .mcap file) is read with the `mcap` library and
nothing is decoded: each message goes out as the raw bytes it was recorded with
(`Publisher.publish(bytes)`). Topics, types and the recorded publishers' QoS come from
metadata.yaml when the folder has one (as rosbag2's reader does), otherwise from the MCAP
channels' `offered_qos_profiles` metadata (`bag_metadata.open_bag`). Each topic is offered
rosbag2's QoS for its recorded offers, or its `--qos-profile-overrides-path` entry (`play_qos`).

Timing follows rosbag2's player clock: it starts at the bag's starting time (plus
`--start-offset`) when playback starts, runs at `--rate` on the monotonic clock, and each message
is published when the clock reaches its recorded log time, each one scheduled from the same
origin so that no sleep error accumulates. `--clock` publishes that clock on /clock on a wall
timer; `--loop` jumps it back to the start after the last message.

As rosbag2's, it starts publishing at once, so a subscriber that only creates its subscription
once it sees the player's topics (`ros2 topic echo`, `ros2 bag record`, both polling the graph)
loses the first volatile messages; and it waits for reliable subscribers to acknowledge the
last messages with `--wait-for-all-acked TIMEOUT` (milliseconds, 0 for ever; each publisher,
as rosbag2's). Without it, unlike rosbag2, it still waits up to EXIT_ACKS_MS per reliable
publisher, quietly: a player that exits with samples in flight loses them, and a recorder
would miss a run's final state (seen: the last of 8 messages). One extension:
`--wait-for-subscribers SECONDS` waits, before the first message, until every topic it plays
has a matched subscription and every subscription the graph shows on it is matched, at most
that long (`--delay`, rosbag2's own answer, only sleeps).

SIGINT and SIGTERM stop playback ("Stopping playback.", as rosbag2) and the verb returns 0,
which is what ros2bag's play verb does too: it swallows the KeyboardInterrupt.
"""

from __future__ import annotations

import argparse
import re
import signal
import time
from collections.abc import Callable, Generator
from contextlib import closing
from types import FrameType
from typing import Any

import yaml
from mcap.exceptions import McapError
from mcap.reader import make_reader
from rclpy.duration import Duration
from rclpy.expand_topic_name import expand_topic_name
from rclpy.node import Node
from rclpy.publisher import Publisher
from rclpy.qos import InvalidQoSProfileException, QoSProfile, QoSReliabilityPolicy

from . import graph
from .bag_log import log
from .bag_metadata import Bag, add_reader_arguments, open_bag
from .play_qos import PLAYER, offer_for_topic, qos_overrides

NODE_NAME = PLAYER
TICK_S = 0.05  # longest sleep between checks for a stop request
EXIT_ACKS_MS = 1000  # the quiet wait for acknowledgements at the end, without --wait-for-all-acked
CLOCK_TOPIC = "/clock"


def _log(level: str, text: str) -> None:
    """A line to stderr in rclcpp's console format, as rosbag2's player logs."""
    log(level, text, NODE_NAME)


# --- argument types (ros2bag's validators, with their error texts) ----------------------------


def check_positive_float(value: str) -> float:
    try:
        number = float(value)
    except ValueError:
        raise argparse.ArgumentTypeError(f"{value} is not the valid type (float)") from None
    if number <= 0.0:
        raise argparse.ArgumentTypeError(f"{value} is not in the valid range (> 0.0)")
    return number


def _not_negative(kind: type) -> Callable[[str], Any]:
    """rosbag2's check_not_negative_int / _float: its type and range errors."""

    def check(value: str) -> Any:
        try:
            number = kind(value)
        except ValueError:
            raise argparse.ArgumentTypeError(
                f"{value} is not the valid type ({kind.__name__})"
            ) from None
        if number < 0:
            raise argparse.ArgumentTypeError(f"Value {value} is less than zero.")
        return number

    return check


check_not_negative_float = _not_negative(float)
check_not_negative_int = _not_negative(int)


def positive_float(arg: str) -> float:
    """play.py's own validator: a ValueError, so argparse says `invalid positive_float value`."""
    value = float(arg)
    if value <= 0:
        raise ValueError(f"Value {value} is less than or equal to zero.")
    return value


# --- the messages ---------------------------------------------------------------------------


def _messages(
    bag: Bag, topics: set[str], start: int | None
) -> Generator[tuple[str, int, bytes], None, None]:
    """(topic, log time, CDR bytes) in log-time order, file after file as rosbag2 reads them."""
    if not topics:
        return
    for path in bag.files:
        with path.open("rb") as handle:
            reader = make_reader(handle)
            try:
                for _, channel, message in reader.iter_messages(
                    topics=sorted(topics), start_time=start, log_time_order=True
                ):
                    yield channel.topic, message.log_time, message.data
            except McapError as e:
                _log("ERROR", f"Failed to play: {path}: {e}")


# --- playback ------------------------------------------------------------------------------


def allow_topic(name: str, args: argparse.Namespace, wanted: list[str]) -> bool:
    """rosbag2's allow_topic: exclusions first, then --topics or a full --regex match."""
    if args.clock and name == CLOCK_TOPIC:
        return False
    if args.exclude_regex and re.fullmatch(args.exclude_regex, name):
        return False
    if not wanted and not args.regex:
        return True
    if name in wanted:
        return True
    return bool(args.regex) and re.fullmatch(args.regex, name) is not None


def _expand(node: Node, topic: str) -> str:
    try:
        return expand_topic_name(topic, node.get_name(), node.get_namespace())
    except ValueError:
        return topic


class Player:
    """Publishers for the selected topics, the player clock and the stop flag."""

    def __init__(
        self,
        node: Node,
        bag: Bag,
        args: argparse.Namespace,
        overrides: dict[str, QoSProfile],
    ) -> None:
        self.node, self.bag, self.args = node, bag, args
        self.rate: float = args.rate
        self.stopped = False
        self.publishers: dict[str, Publisher] = {}
        self.clock_publisher: Publisher | None = None
        self.clock_period = 1.0 / args.clock if args.clock else 0.0
        self.next_clock = 0.0
        wanted = [_expand(node, t) for t in args.topics]
        _log("INFO", f"Set rate to {self.rate:g}")
        if args.clock:
            from rosgraph_msgs.msg import Clock

            self.clock_msg = Clock()
            clock_qos = QoSProfile(depth=1, reliability=QoSReliabilityPolicy.BEST_EFFORT)
            self.clock_publisher = node.create_publisher(Clock, CLOCK_TOPIC, clock_qos)
        for topic in bag.topics.values():
            if not allow_topic(topic.name, args, wanted):
                continue
            qos = offer_for_topic(topic.name, topic.offers, overrides)
            try:
                cls = graph.message_class(topic.type)
                self.publishers[topic.name] = node.create_publisher(cls, topic.name, qos)
            except Exception as e:  # rosbag2 warns and plays the other topics
                _log("WARN", f"Ignoring a topic '{topic.name}', reason: {e}.")
        unacked = [
            name
            for name, pub in self.publishers.items()
            if pub.qos_profile.reliability == QoSReliabilityPolicy.BEST_EFFORT
        ]
        if args.wait_for_all_acked >= 0 and unacked:
            _log(
                "WARN",
                "--wait-for-all-acked is invalid for the below topics since reliability of QOS "
                "is BestEffort.\n" + ", ".join(unacked),
            )

    # clock

    def _publish_clock(self, now_ns: int) -> None:
        """/clock at its wall-clock period, showing the player time `now_ns`."""
        if self.clock_publisher is None or time.monotonic() < self.next_clock:
            return
        self.clock_msg.clock.sec, self.clock_msg.clock.nanosec = divmod(now_ns, 1_000_000_000)
        self.clock_publisher.publish(self.clock_msg)
        self.next_clock = max(self.next_clock + self.clock_period, time.monotonic())

    def _wait(self, seconds: float, player_time: Callable[[], int]) -> None:
        """Sleeps `seconds` in short steps, publishing /clock, until done or stopped."""
        end = time.monotonic() + seconds
        while not self.stopped and (left := end - time.monotonic()) > 0:
            self._publish_clock(player_time())
            step = min(left, TICK_S)
            if self.clock_publisher is not None:
                step = min(step, max(self.next_clock - time.monotonic(), 0.0))
            time.sleep(step)

    # phases

    def wait_for_subscribers(self, start_ns: int, timeout_s: float) -> None:
        """`--wait-for-subscribers`: until every topic has subscriptions, all matched, at most
        `timeout_s` (0: not at all, as rosbag2)."""
        deadline = time.monotonic() + timeout_s
        while not self.stopped and timeout_s > 0:
            unmatched = [
                topic
                for topic, pub in self.publishers.items()
                if not 0 < pub.get_subscription_count() >= self.node.count_subscribers(topic)
            ]
            if not unmatched:
                return
            if time.monotonic() >= deadline:
                _log(
                    "WARN",
                    f"No subscription matched within {timeout_s:g} s on: " + ", ".join(unmatched),
                )
                return
            self._wait(0.02, lambda: start_ns)

    def play_once(self, start_ns: int) -> int:
        """One pass through the bag, from the player clock's origin `start_ns`; the number of
        messages published."""
        origin, published = time.monotonic_ns(), 0

        def player_time() -> int:
            return start_ns + int((time.monotonic_ns() - origin) * self.rate)

        for topic, log_time, data in _messages(self.bag, set(self.publishers), start_ns):
            due_ns = origin + (log_time - start_ns) / self.rate
            if (wait_s := (due_ns - time.monotonic_ns()) / 1e9) > 0:
                self._wait(wait_s, player_time)
            if self.stopped:
                break
            self._publish_clock(player_time())
            self.publishers[topic].publish(data)
            published += 1
        return published

    def wait_for_acks(self, timeout_ms: int, quiet: bool = False) -> None:
        """`--wait-for-all-acked`: each reliable publisher's last messages acknowledged by all
        its subscribers, up to `timeout_ms` each (0: for ever; negative: no wait), rosbag2's
        error line for each that times out (none when `quiet`). In short waits, so that a stop
        cuts it short."""
        if timeout_ms < 0:
            return
        for topic, pub in self.publishers.items():
            if pub.qos_profile.reliability != QoSReliabilityPolicy.RELIABLE:
                continue
            deadline = time.monotonic() + timeout_ms / 1000.0
            while not self.stopped:
                left = TICK_S if timeout_ms == 0 else min(deadline - time.monotonic(), TICK_S)
                if pub.wait_for_all_acked(Duration(nanoseconds=int(max(left, 0.0) * 1e9))):
                    break
                if timeout_ms and time.monotonic() >= deadline:
                    if quiet:
                        break
                    _log(
                        "ERROR",
                        "Timed out while waiting for all published messages to be acknowledged "
                        f"for topic {topic}",
                    )
                    break

    def run(self) -> None:
        start_ns = self.bag.starting_time
        if start_ns is None:  # metadata without it: the first message's time
            with closing(_messages(self.bag, set(self.publishers), None)) as messages:
                start_ns = next((t for _, t, _ in messages), 0)
        start_ns += int(self.args.start_offset * 1e9)
        self.wait_for_subscribers(start_ns, self.args.wait_for_subscribers)
        _log("INFO", "Playback until timestamp: -1")
        while not self.stopped:
            if self.args.delay > 0:
                _log("INFO", f"Sleep {int(self.args.delay * 1e9)} ns")
                self._wait(self.args.delay, lambda: start_ns)
            if self.play_once(start_ns) == 0 and self.args.loop:
                self._wait(TICK_S, lambda: start_ns)  # nothing to play: no busy loop
            if not self.args.loop:
                break
        if self.stopped:
            _log("INFO", "Stopping playback.")
        elif self.args.wait_for_all_acked >= 0:
            self.wait_for_acks(self.args.wait_for_all_acked)
        else:  # exiting with samples in flight loses the last ones (a bag's final state)
            self.wait_for_acks(EXIT_ACKS_MS, quiet=True)


def _play(args: argparse.Namespace) -> int:
    overrides: dict[str, QoSProfile] = {}
    if args.qos_profile_overrides_path:
        with args.qos_profile_overrides_path as handle:
            data = yaml.safe_load(handle)
        try:
            overrides = qos_overrides(data)
        except (InvalidQoSProfileException, ValueError) as e:
            raise RuntimeError(f"[ERROR] [ros2bag]: {e}") from None
    bag = open_bag(args.bag_path)
    player: Player | None = None

    def request_stop(signum: int, frame: FrameType | None) -> None:
        if player is not None:
            player.stopped = True
        else:
            raise KeyboardInterrupt

    signal.signal(signal.SIGINT, request_stop)
    signal.signal(signal.SIGTERM, request_stop)
    with graph.cli_node(NODE_NAME, signal_handlers=False) as node:
        player = Player(node, bag, args, overrides)
        player.run()
    return 0


# --- parser --------------------------------------------------------------------------------


def add_parser(verbs: Any) -> None:
    """`ros2 bag play`, with ros2bag's option names, help texts and defaults."""
    p = verbs.add_parser("play", help="Play back ROS data from a bag")
    add_reader_arguments(p)
    p.add_argument(
        "--read-ahead-queue-size",
        type=int,
        default=1000,
        help="size of message queue rosbag tries to hold in memory to help deterministic "
        "playback. Larger size will result in larger memory needs but might prevent delay of "
        "message playback.",
    )
    p.add_argument(
        "-r",
        "--rate",
        type=check_positive_float,
        default=1.0,
        help="rate at which to play back messages. Valid range > 0.0.",
    )
    p.add_argument(
        "--topics",
        type=str,
        default=[],
        metavar="topic",
        nargs="+",
        help="Space-delimited list of topics to play.",
    )
    p.add_argument(
        "-e",
        "--regex",
        default="",
        help="Play only topics and services matches with regular expression.",
    )
    p.add_argument(
        "-x",
        "--exclude-regex",
        default="",
        help="regular expressions to exclude topics and services from replay.",
    )
    p.add_argument(
        "--qos-profile-overrides-path",
        type=argparse.FileType("r"),
        help="Path to a yaml file defining overrides of the QoS profile for specific topics.",
    )
    p.add_argument(
        "-l",
        "--loop",
        action="store_true",
        help="enables loop playback when playing a bagfile: it starts back at the beginning on "
        "reaching the end and plays indefinitely.",
    )
    p.add_argument(
        "--clock",
        type=positive_float,
        nargs="?",
        const=40,
        default=0,
        help="Publish to /clock at a specific frequency in Hz, to act as a ROS Time Source. "
        "Value must be positive. Defaults to not publishing.If specified, /clock topic in the "
        "bag file is excluded to publish.",
    )
    p.add_argument(
        "-d",
        "--delay",
        type=positive_float,
        default=0.0,
        help="Sleep duration before play (each loop), in seconds. Negative durations invalid.",
    )
    p.add_argument(
        "--disable-keyboard-controls",
        action="store_true",
        help="disables keyboard controls for playback",
    )
    p.add_argument(
        "--start-offset",
        type=check_not_negative_float,
        default=0.0,
        help="Start the playback player this many seconds into the bag file.",
    )
    p.add_argument(
        "--wait-for-all-acked",
        type=check_not_negative_int,
        default=-1,
        metavar="TIMEOUT",
        help="Wait until all published messages are acknowledged by all subscribers or until "
        "the timeout elapses in millisecond before play is terminated. Especially for the case "
        "of sending message with big size in a short time. Negative timeout is invalid. 0 means "
        "wait forever until all published messages are acknowledged by all subscribers. Note "
        "that this option is valid only if the publisher's QOS profile is RELIABLE.",
    )
    p.add_argument(
        "--wait-for-subscribers",
        type=check_not_negative_float,
        default=0.0,
        metavar="SECONDS",
        help="(ros2lite, not rosbag2) Before the first message, wait up to SECONDS until every "
        "topic played has a matched subscription and every subscription the graph shows on it "
        "is matched. Default 0: start at once, as rosbag2.",
    )
    p.set_defaults(handler=_play)
