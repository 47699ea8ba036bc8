"""`ros2 bag play` (tools/ros2lite/ros2lite/play.py) against real recorders over Fast DDS.

The far end of every replay is ros2lite's own `ros2 bag record` (or `ros2 topic echo`), and
every bag is read back with the independent mcap library. A live recording is replayed and
recorded again (same CDR bytes, same QoS); the timing, filter, loop and /clock tests play a bag
this file writes with mcap itself, one .mcap file with no metadata.yaml. The player starts at
once, as rosbag2's, and a recorder or echo subscribes only once it sees the player's topics
(2-3 s on a loaded 2-core machine): plays with one pass ros2lite's `--wait-for-subscribers`
(the replay test, which needs every message, also rosbag2's `--wait-for-all-acked`); the
others still allow for the first messages missing.
"""

from __future__ import annotations

import re
import signal
import subprocess
import sys
from collections.abc import Callable
from pathlib import Path

import pytest
import yaml
from cli_process import ROS2, STEP_TIMEOUT_S, Process
from mcap.reader import make_reader
from mcap.writer import Writer
from rclpy.serialization import deserialize_message, serialize_message
from ros2lite import play_qos
from ros2lite.__main__ import build_parser
from rosgraph_msgs.msg import Clock
from std_msgs.msg import String

PEER = Path(__file__).with_name("ros2lite_peer.py")
DELAY = "1.5"  # seconds of --delay (the /clock test: /clock is published during it)
# ros2lite's --wait-for-subscribers: every played topic's subscriptions matched, at most 20 s
WAIT = ("--wait-for-subscribers", "20")

RELIABLE_VOLATILE = {"reliability": "reliable", "durability": "volatile"}


def recorder(spawn: Callable[..., Process], bag: Path, *topics: str) -> Process:
    process = spawn(str(ROS2), "bag", "record", "-o", str(bag), *topics)
    process.wait_for("err", lambda line: "Listening for topics..." in line)
    return process


def play_bag(env: dict[str, str], *args: str) -> subprocess.CompletedProcess:
    done = subprocess.run(
        [str(ROS2), "bag", "play", *args],
        env=env,
        capture_output=True,
        text=True,
        timeout=STEP_TIMEOUT_S,
    )
    assert done.returncode == 0, done.stderr
    assert done.stdout == "", "play's stdout must stay clean"
    assert "Traceback" not in done.stderr
    return done


# --- bags ------------------------------------------------------------------------------------


def mcap_file(bag: Path) -> Path:
    """The one MCAP file of a bag folder (its name is the writer's business)."""
    files = sorted(bag.glob("*.mcap"))
    assert len(files) == 1, files
    return files[0]


def read_bag(path: Path) -> tuple[dict[str, list[tuple[int, bytes]]], dict[str, list[dict]]]:
    """Per topic, (log time, CDR bytes) in log-time order, and the recorded offered QoS."""
    messages: dict[str, list[tuple[int, bytes]]] = {}
    with path.open("rb") as handle:
        reader = make_reader(handle)
        summary = reader.get_summary()
        assert summary is not None
        offers = {
            c.topic: yaml.safe_load(c.metadata["offered_qos_profiles"])
            for c in summary.channels.values()
        }
        for _, channel, message in reader.iter_messages(log_time_order=True):
            messages.setdefault(channel.topic, []).append((message.log_time, message.data))
    return messages, offers


def qos_yaml(reliability: str, durability: str) -> str:
    """offered_qos_profiles as rosbag2's MCAP channels hold it: one publisher's profile."""
    infinite = {"sec": 9223372036, "nsec": 854775807}
    return yaml.safe_dump(
        [
            {
                "history": "keep_last",
                "depth": 10,
                "reliability": reliability,
                "durability": durability,
                "deadline": infinite,
                "lifespan": infinite,
                "liveliness": "automatic",
                "liveliness_lease_duration": infinite,
                "avoid_ros_namespace_conventions": False,
            }
        ]
    )


T0 = 1_700_000_000_000_000_000
TICKS, TICK_NS = 16, 100_000_000  # /t/tick: 1.5 s of messages


def write_bag(path: Path, ticks: int = TICKS, tick_ns: int = TICK_NS) -> Path:
    """A single-file bag: /t/tick and /t/other (std_msgs/String) and a bogus /clock (1 s)."""
    with path.open("wb") as handle:
        writer = Writer(handle)
        writer.start(profile="ros2", library="test_bag_play")
        channels = {}
        for topic, type_name in [
            ("/t/tick", "std_msgs/msg/String"),
            ("/t/other", "std_msgs/msg/String"),
            ("/clock", "rosgraph_msgs/msg/Clock"),
        ]:
            schema = writer.register_schema(type_name, "ros2msg", b"")
            metadata = {"offered_qos_profiles": qos_yaml("reliable", "volatile")}
            channels[topic] = writer.register_channel(topic, "cdr", schema, metadata)
        for i in range(ticks):
            t = T0 + i * tick_ns
            records = [
                ("/t/tick", String(data=f"tick {i}")),
                ("/t/other", String(data=f"other {i}")),
                ("/clock", Clock()),
            ]
            for topic, msg in records:
                if topic == "/clock":
                    msg.clock.sec = 1
                writer.add_message(channels[topic], t, serialize_message(msg), t)
        writer.finish()
    return path


def tick_numbers(messages: list[tuple[int, bytes]]) -> list[int]:
    return [int(deserialize_message(data, String).data.split()[1]) for _, data in messages]


def tick_period_s(messages: list[tuple[int, bytes]]) -> float:
    """Receive-time seconds per recorded tick, from the first and last received ones (robust to
    a first message lost to a slow subscription)."""
    numbers = tick_numbers(messages)
    assert numbers == sorted(numbers) and len(numbers) >= 4, numbers
    return (messages[-1][0] - messages[0][0]) / 1e9 / (numbers[-1] - numbers[0])


# --- QoS and filters, without DDS ------------------------------------------------------------


def test_offer_follows_rosbag2s_adapt_offer_to_recorded_offers() -> None:
    from rclpy.qos import QoSDurabilityPolicy, QoSHistoryPolicy, QoSReliabilityPolicy

    latched = play_qos.parse_offers(qos_yaml("reliable", "transient_local"))
    qos = play_qos.offer_for_topic("/x", latched + latched, {})
    assert (qos.reliability, qos.durability) == (
        QoSReliabilityPolicy.RELIABLE,
        QoSDurabilityPolicy.TRANSIENT_LOCAL,
    )
    assert (qos.history, qos.depth) == (QoSHistoryPolicy.KEEP_LAST, 10)
    # version 8 bags: enums as integers (2 = best effort, volatile)
    old = play_qos.parse_offers(
        [{"history": 3, "depth": 0, "reliability": 2, "durability": 2, "liveliness": 1}]
    )
    assert old[0].reliability == QoSReliabilityPolicy.BEST_EFFORT
    mixed = play_qos.offer_for_topic("/x", latched + old, {})  # mixed offers: rclcpp's default
    assert (mixed.reliability, mixed.durability) == (
        QoSReliabilityPolicy.RELIABLE,
        QoSDurabilityPolicy.VOLATILE,
    )
    overrides = play_qos.qos_overrides({"/x": {"reliability": "best_effort", "depth": 3}})
    assert play_qos.offer_for_topic("/x", latched, overrides).depth == 3
    with pytest.raises(ValueError, match="Unexpected key `speed`"):
        play_qos.qos_overrides({"/x": {"speed": 1}})


# --- record, play, record again --------------------------------------------------------------


def test_record_play_record_gives_the_same_messages_and_qos(
    ros_env: dict[str, str], spawn: Callable[..., Process], tmp_path: Path
) -> None:
    vectors, text, latched = "/play_test/vectors", "/play_test/text", "/play_test/latched"
    topics = (vectors, text, latched)
    first, second = tmp_path / "first", tmp_path / "second"

    rec = spawn(str(ROS2), "bag", "record", "-o", str(first), *topics)
    peers = [
        spawn(sys.executable, str(PEER), "latched", latched),
        spawn(sys.executable, str(PEER), "counts", vectors, "30", text, "20"),
    ]
    peers[1].wait_for("out", lambda line: line.strip() == "done")
    rec.wait_for("err", lambda line: f"Subscribed to topic '{latched}'" in line)
    assert rec.stop()[0] == 0
    for peer in peers:  # gone before the replay, so that only the player publishes
        code, _, stderr = peer.stop()
        assert code == 0, (peer.popen.args, stderr)
    recorded, recorded_offers = read_bag(mcap_file(first))
    assert {t: len(m) for t, m in recorded.items()} == {vectors: 30, text: 20, latched: 1}

    rec = recorder(spawn, second, *topics)
    done = play_bag(ros_env, str(first), *WAIT, "--wait-for-all-acked", "5000")
    assert "[rosbag2_player]: Set rate to 1\n" in done.stderr
    code, _, stderr = rec.stop()
    assert code == 0, stderr
    replayed, replayed_offers = read_bag(mcap_file(second))

    for topic in topics:
        assert [d for _, d in replayed.get(topic, [])] == [d for _, d in recorded[topic]], topic
        offered = [{k: o[k] for k in RELIABLE_VOLATILE} for o in replayed_offers[topic]]
        original = {k: recorded_offers[topic][0][k] for k in RELIABLE_VOLATILE}
        assert offered == [original], topic  # one publisher, the player, with the bag's QoS
    assert replayed_offers[latched][0]["durability"] == "transient_local"
    assert replayed_offers[vectors][0]["durability"] == "volatile"


# --- timing and filters ----------------------------------------------------------------------


def test_rate_2_plays_in_about_half_the_time(
    ros_env: dict[str, str], spawn: Callable[..., Process], tmp_path: Path
) -> None:
    bag = write_bag(tmp_path / "ticks.mcap")
    out = tmp_path / "out"
    rec = recorder(spawn, out, "/t/tick")
    for rate in ("1", "2"):
        done = play_bag(ros_env, str(bag), "-r", rate, *WAIT, "--topics", "/t/tick")
        assert f"[rosbag2_player]: Set rate to {rate}\n" in done.stderr
    assert rec.stop()[0] == 0
    received = read_bag(mcap_file(out))[0]["/t/tick"]
    numbers = tick_numbers(received)
    second = next(i for i in range(1, len(numbers)) if numbers[i] < numbers[i - 1])
    periods = [tick_period_s(received[:second]), tick_period_s(received[second:])]
    assert 0.07 < periods[0] < 0.14, periods  # 0.1 s in the bag
    assert 0.35 < periods[1] / periods[0] < 0.7, periods


def test_topics_plays_only_those_and_clock_publishes_the_bag_time(
    ros_env: dict[str, str], spawn: Callable[..., Process], tmp_path: Path
) -> None:
    """--topics names the bag's own /clock too, which --clock still leaves out."""
    bag = write_bag(tmp_path / "ticks.mcap", ticks=8)
    out = tmp_path / "out"
    rec = recorder(spawn, out, "/t/tick", "/t/other", "/clock")
    # t/tick: a relative name, expanded to /t/tick
    play_bag(
        ros_env, str(bag), "--clock", "20", *WAIT, "-d", DELAY, "--topics", "t/tick", "/clock"
    )
    assert rec.stop()[0] == 0
    messages, _ = read_bag(mcap_file(out))
    assert sorted(messages) == ["/clock", "/t/tick"]
    ticks = tick_numbers(messages["/t/tick"])
    assert ticks == list(range(ticks[0], 8)), ticks  # maybe not the first: a slow subscription
    times = [
        (c := deserialize_message(d, Clock).clock).sec * 1_000_000_000 + c.nanosec
        for _, d in messages["/clock"]
    ]
    end = T0 + 7 * TICK_NS
    assert len(times) >= 5, times  # 20 Hz over the 0.7 s of ticks, and the delay's
    assert all(T0 <= t <= end + 50_000_000 for t in times), times  # the bag's own /clock: 1 s
    assert times == sorted(times)
    assert times[-1] - times[0] > 3 * TICK_NS


def test_loop_repeats_until_sigint(spawn: Callable[..., Process], tmp_path: Path) -> None:
    bag = write_bag(tmp_path / "short.mcap", ticks=4)
    echo = spawn(str(ROS2), "topic", "echo", "/t/tick")
    player = spawn(str(ROS2), "bag", "play", str(bag), "--loop", "--topics", "/t/tick")
    echo.wait_for("out", lambda line: line == "data: tick 3\n", count=3)
    code, stdout, stderr = player.stop(signal.SIGINT)
    assert code == 0, stderr
    assert stdout == ""
    assert "[rosbag2_player]: Stopping playback.\n" in stderr
    assert "Traceback" not in stderr


PLAYER_LINE = re.compile(r"\[(\w+)\] \[(\d+\.\d+)\] \[rosbag2_player\]: (.*)")


def player_lines(stderr: str) -> list[tuple[str, float, str]]:
    """The player's console lines: (level, time, text)."""
    found = (PLAYER_LINE.fullmatch(line) for line in stderr.splitlines())
    return [(m[1], float(m[2]), m[3]) for m in found if m]


def waited_s(stderr: str) -> float:
    """From the player's start (its rate line) to its playback (rosbag2's until line)."""
    times = {text: t for _, t, text in player_lines(stderr)}
    return times["Playback until timestamp: -1"] - times["Set rate to 1"]


def test_play_starts_at_once_and_wait_for_subscribers_waits_for_a_match(
    ros_env: dict[str, str], spawn: Callable[..., Process], tmp_path: Path
) -> None:
    """rosbag2 starts at once (ros2lite once waited 1-3 s for subscribers first); ros2lite's
    --wait-for-subscribers waits for them, at most its time: then even a subscriber that only
    subscribes once it sees the topic (echo) gets the first message."""
    bag = write_bag(tmp_path / "ticks.mcap", ticks=4)
    at_once = play_bag(ros_env, str(bag))
    # the old wait was 1 s at least; what is left is making publishers, well under that even
    # on a loaded machine (not a speed target: whether it waits)
    assert waited_s(at_once.stderr) < 0.9, at_once.stderr
    nobody = play_bag(ros_env, str(bag), "--wait-for-subscribers", "1", "--topics", "/t/tick")
    assert waited_s(nobody.stderr) >= 1.0, nobody.stderr
    assert "No subscription matched within 1 s on: /t/tick" in nobody.stderr

    echo = spawn(str(ROS2), "topic", "echo", "/t/tick")
    play_bag(ros_env, str(bag), *WAIT, "--topics", "/t/tick")
    echo.wait_for("out", lambda line: line == "data: tick 3\n")
    data = [line for line in echo.lines["out"] if line.startswith("data: ")]
    assert data[0] == "data: tick 0\n", echo.lines


def test_wait_for_all_acked_waits_as_rosbag2_and_says_what_timed_out(
    spawn: Callable[..., Process], tmp_path: Path, capsys: pytest.CaptureFixture
) -> None:
    """rosbag2's --wait-for-all-acked TIMEOUT (ms): each reliable publisher's messages
    acknowledged, or its error line; a warning for best-effort topics; TIMEOUT >= 0."""
    parser = build_parser()
    assert parser.parse_args(["bag", "play", str(tmp_path)]).wait_for_all_acked == -1
    args = parser.parse_args(["bag", "play", str(tmp_path), "--wait-for-all-acked", "0"])
    assert args.wait_for_all_acked == 0
    with pytest.raises(SystemExit) as refused:
        parser.parse_args(["bag", "play", str(tmp_path), "--wait-for-all-acked", "-1"])
    assert refused.value.code == 2
    assert "argument --wait-for-all-acked: Value -1 is less than zero." in capsys.readouterr().err

    bag = write_bag(tmp_path / "ticks.mcap", ticks=8)
    overrides = tmp_path / "qos.yaml"
    overrides.write_text("/t/other: {reliability: best_effort, history: keep_last, depth: 10}\n")
    echo, _ = (spawn(str(ROS2), "topic", "echo", topic) for topic in ("/t/tick", "/t/other"))
    argv = [str(ROS2), "bag", "play", str(bag), *WAIT, "--wait-for-all-acked", "300"]
    argv += ["--topics", "/t/tick", "/t/other", "--qos-profile-overrides-path", str(overrides)]
    player = spawn(*argv)
    player.wait_for("err", lambda line: "Playback until timestamp: -1" in line, timeout=40)
    echo.popen.send_signal(signal.SIGSTOP)  # a reliable reader that acknowledges nothing more
    try:
        code, _, stderr = player.finish()
    finally:
        echo.popen.send_signal(signal.SIGCONT)
    assert code == 0, stderr
    lines = player_lines(stderr)
    assert (
        "WARN",
        "--wait-for-all-acked is invalid for the below topics since reliability "
        "of QOS is BestEffort.",
    ) in [(level, text) for level, _, text in lines], stderr
    assert "\n/t/other\n" in stderr
    error = "Timed out while waiting for all published messages to be acknowledged for topic"
    assert [text for level, _, text in lines if level == "ERROR"] == [f"{error} /t/tick"]


# --- errors ----------------------------------------------------------------------------------


def test_a_missing_path_or_a_folder_that_is_not_a_bag_fails_in_one_line(
    ros_env: dict[str, str], tmp_path: Path
) -> None:
    missing, not_mcap = tmp_path / "nope", tmp_path / "notes.txt"
    not_mcap.write_text("hello\n")
    runs = {
        path: subprocess.Popen(
            [str(ROS2), "bag", "play", str(path)],
            env=ros_env,
            stdout=subprocess.PIPE,
            stderr=subprocess.PIPE,
            text=True,
        )
        for path in (missing, tmp_path, not_mcap)
    }
    results = {
        path: (run.communicate(timeout=STEP_TIMEOUT_S), run.returncode)
        for path, run in runs.items()
    }
    (_, stderr), code = results.pop(missing)
    assert code == 2  # argparse's, as ros2bag's check_path_exists
    assert stderr.splitlines()[-1] == (
        f"ros2 bag play: error: argument bag_path: Bag path '{missing}' does not exist!"
    )
    for path, ((stdout, stderr), code) in results.items():
        assert code == 1, stderr
        assert stdout == ""
        assert len(stderr.splitlines()) == 1, stderr
        assert "No storage could be initialized from the inputs" in stderr
        assert f"'{path}'" in stderr
