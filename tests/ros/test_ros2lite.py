"""The `ros2` command of pip-only installs (tools/ros2lite), run as users run it.

Real processes over Fast DDS on a private domain: a publisher (ros2lite_peer.py) on one side and
`$VENV/bin/ros2` on the other. Output formats are checked byte for byte where ros2cli's are
known, and bags are read back with the independent mcap library.
"""

from __future__ import annotations

import contextlib
import json
import os
import re
import signal
import subprocess
import sys
import time
from collections import Counter
from collections.abc import Callable
from pathlib import Path

import pytest
import yaml
from ament_index_python.packages import get_package_share_directory
from cli_process import AT_ONCE, ROOT, ROS2, STEP_TIMEOUT_S, Process, ros2, ros2_each
from msg_samples import message_to_dict, sample_message, spsp_message_types
from ros2lite import graph
from ros2lite.yaml_format import echo_text, message_to_yaml
from std_msgs.msg import Float32MultiArray, MultiArrayDimension, MultiArrayLayout

PEER = Path(__file__).with_name("ros2lite_peer.py")


def peer(spawn: Callable[..., Process], *args: str) -> Process:
    process = spawn(sys.executable, str(PEER), *args)
    process.wait_for_line(lambda line: line.strip() == "ready")
    return process


# --- YAML, without DDS -----------------------------------------------------------------------


def small_message() -> Float32MultiArray:
    dim = MultiArrayDimension(label="rows", size=2, stride=6)
    return Float32MultiArray(
        layout=MultiArrayLayout(dim=[dim], data_offset=0), data=[0.5, 1.25, 0.1, -2.0]
    )


ECHO_DEFAULT = """\
layout:
  dim:
  - label: rows
    size: 2
    stride: 6
  data_offset: 0
data:
- 0.5
- 1.25
- 0.10000000149011612
- -2.0
---
"""

ECHO_NO_ARR = """\
layout:
  dim: '<sequence type: std_msgs/msg/MultiArrayDimension, length: 1>'
  data_offset: 0
data: '<sequence type: float, length: 4>'
---
"""

ECHO_TRUNCATED = """\
layout:
  dim:
  - label: ro...
    size: 2
    stride: 6
  data_offset: 0
data:
- 0.5
- 1.25
- '...'
---
"""

ECHO_NO_STR_FLOW = """\
layout:
  dim: [{label: '<string length: <4>>', size: 2, stride: 6}]
  data_offset: 0
data: [0.5, 1.25, 0.10000000149011612, -2.0]
---
"""


def test_echo_text_is_ros2cli_yaml_byte_for_byte() -> None:
    msg = small_message()
    assert echo_text(msg) == ECHO_DEFAULT
    assert echo_text(msg, no_arr=True) == ECHO_NO_ARR
    assert echo_text(msg, truncate_length=2) == ECHO_TRUNCATED
    assert echo_text(msg, no_str=True, flow_style=True) == ECHO_NO_STR_FLOW


def test_echo_field_selects_like_ros2cli() -> None:
    msg = small_message()
    assert echo_text(msg, field=["layout"]) == (
        "dim:\n- label: rows\n  size: 2\n  stride: 6\ndata_offset: 0\n---\n"
    )
    # not a message: ros2cli prints the value's str()
    assert echo_text(msg, field=["data"]) == (
        "array('f', [0.5, 1.25, 0.10000000149011612, -2.0])\n---\n"
    )
    assert echo_text(msg, field=["layout", "dim"]) == (
        "[std_msgs.msg.MultiArrayDimension(label='rows', size=2, stride=6)]\n---\n"
    )
    with pytest.raises(RuntimeError, match=r"Invalid field 'layout\.nope'"):
        echo_text(msg, field=["layout", "nope"])


def test_every_spsp_type_parses_back_to_its_values() -> None:
    """Field order and values come from the classes, so new fields show up by themselves."""
    for name, cls in spsp_message_types().items():
        sample = sample_message(cls)
        text = message_to_yaml(sample)
        assert yaml.safe_load(text) == message_to_dict(sample), name
        assert list(yaml.safe_load(text)) == list(cls.get_fields_and_field_types()), name


# --- topic echo / list / hz --------------------------------------------------------------------


TRIES = 20
LISTINGS = 10  # each listing of the six-robot swarm (20 until the suite passed 15 minutes)


def test_echo_once_on_a_transient_local_topic_returns_every_time(
    ros_env: dict[str, str], spawn: Callable[..., Process]
) -> None:
    """Transient local publisher: only QoS adapted to it gets the one message it sent, so echo
    must see the publisher before it subscribes (or subscribe again once it does)."""
    from spsp_msgs.msg import SemanticVector

    topic = "/ros2lite_test/semantic"
    peer(spawn, "latched", topic)
    expected = message_to_dict(sample_message(SemanticVector))
    typed = ("spsp_msgs/msg/SemanticVector",)  # both ways of asking: with and without a type
    commands = [
        ("topic", "echo", "--once", topic, *(typed if i % 2 else ())) for i in range(TRIES)
    ]
    for i, done in enumerate(ros2_each(ros_env, commands, timeout=60)):
        assert done.returncode == 0, (i, done.stderr)
        assert done.stdout.endswith("\n---\n"), (i, done.stdout)  # no warning line first
        assert done.stdout.count("---\n") == 1
        assert yaml.safe_load(done.stdout[: -len("---\n")]) == expected, i


def test_echo_takes_the_qos_of_a_publisher_that_starts_later(
    ros_env: dict[str, str], spawn: Callable[..., Process]
) -> None:
    """With no publisher seen, echo subscribes with its preset (best effort, volatile); a
    transient-local publisher found later gets a subscription that matches it."""
    topic = "/ros2lite_test/late"
    echo = spawn(
        str(ROS2), "topic", "echo", "--spin-time", "0.1", topic, "spsp_msgs/msg/SemanticVector"
    )
    time.sleep(0.1 + graph.SETTLE_S + 1.5)  # echo has subscribed with its preset by now
    peer(spawn, "latched", topic)
    echo.wait_for_line(lambda line: line == "---\n")
    time.sleep(1.0)  # the old subscription is gone from the graph
    reader = peer(spawn, "readers", topic)
    assert reader.wait_for_line(lambda line: True) == "reliable transient_local\n"


def test_echo_csv_prints_rosidl_s_comma_separated_fields(
    ros_env: dict[str, str], spawn: Callable[..., Process]
) -> None:
    from spsp_msgs.msg import SemanticVector

    def flat(value: object) -> str:  # every leaf in field order, depth first, as str()
        if isinstance(value, dict):
            return ",".join(flat(v) for v in value.values())
        if isinstance(value, list):
            return ",".join(flat(v) for v in value)
        return str(value)

    peer(spawn, "latched", "/ros2lite_test/csv")
    done = ros2(ros_env, "topic", "echo", "--once", "--csv", "--no-daemon", "/ros2lite_test/csv")
    assert done.returncode == 0, done.stderr
    assert done.stdout == flat(message_to_dict(sample_message(SemanticVector))) + "\n"


def test_topic_list_shows_a_published_topic_with_its_type(
    ros_env: dict[str, str], spawn: Callable[..., Process]
) -> None:
    peer(spawn, "latched", "/ros2lite_test/listed")
    done = ros2(ros_env, "topic", "list", "-t", "-s", "--no-daemon")
    assert done.returncode == 0, done.stderr
    assert "/ros2lite_test/listed [spsp_msgs/msg/SemanticVector]" in done.stdout.splitlines()
    plain = ros2(ros_env, "topic", "list", "--spin-time", "2")
    assert all(" [" not in line for line in plain.stdout.splitlines())


def swarm_topics(robots: int) -> set[str]:
    """Every topic a simulated swarm has, from the project's one list of topic names."""
    from spsp_ros import topics

    per_robot = {
        topics.robot_topic(i, t) for i in range(robots) for t in (topics.SEMANTIC, topics.COMMAND)
    }
    swarm = {topics.STATES, topics.ENTITIES, topics.EPISODE, topics.MARKERS, topics.CLOCK}
    return per_robot | swarm | {"/parameter_events", "/rosout"}


def swarm_nodes(robots: int) -> set[str]:
    """The nodes of `ros2 run spsp_bringup swarm` (one process per robot)."""
    return {f"/robot_{i}/policy" for i in range(robots)} | {"/sim", "/swarm_launcher"}


def test_listings_see_all_of_a_six_robot_swarm_every_time(
    ros_env: dict[str, str], spawn: Callable[..., Process]
) -> None:
    """topic list, param list and topic info (issue 35: param list printed nothing, topic info
    wrong counts, under load), LISTINGS times each through the daemon the first one starts, and
    the last two AT_ONCE times each with --no-daemon."""
    robots = 6
    weights = ROOT / "weights" / f"transfer-food-{robots}.safetensors"
    swarm = spawn(
        str(ROS2),
        "run",
        "spsp_bringup",
        "swarm",
        "--robots",
        str(robots),
        "--weights",
        str(weights),
        "--episodes",
        "0",
        "--mode",
        "realtime",
    )
    swarm.wait_for_line(lambda line: line.startswith("episode 1:"), timeout=90)
    topics, nodes = swarm_topics(robots), swarm_nodes(robots)
    # the sim publishes the states; every policy node takes them
    info = (
        f"Type: spsp_msgs/msg/RobotStateArray\nPublisher count: 1\nSubscription count: {robots}\n"
    )

    def missing(expected: set[str], found: set[str]) -> str:
        return f"missed {sorted(expected - found)}" if expected - found else ""

    checks: dict[tuple[str, ...], Callable[[str], str]] = {
        ("topic", "list"): lambda out: missing(topics, set(out.split())),
        ("param", "list"): lambda out: missing(nodes, set(re.findall(r"^(/\S*):$", out, re.M))),
        ("topic", "info", "/swarm/states"): lambda out: "" if out == info else f"printed {out!r}",
    }
    for daemon_or_not, tries in (((), LISTINGS), (("--no-daemon",), AT_ONCE)):
        for verb, check in checks.items():
            if daemon_or_not and verb == ("topic", "list"):
                continue  # its own node's settle rule, unchanged (the other two are new there)
            command = (*verb, *daemon_or_not)
            # 60 s guards against a hang only: a listing without the daemon settles within 7 s
            # of its start, but with both cores taken (a test under artificial load beside it,
            # under `-n`) one took 30 s
            for i, done in enumerate(ros2_each(ros_env, [command] * tries, timeout=60)):
                assert done.returncode == 0, done.stderr
                wrong = check(done.stdout)
                assert not wrong, f"{' '.join(command)}: {i + 1} of {tries}: {wrong}"
    # Ctrl-C (kill -INT of `ros2 run`, passed on to the launcher) is a clean stop: no
    # traceback, every child stopped (ros_env fails the test on a leftover), exit 0 and so no
    # `[ros2run]: Process exited with failure` line (it once ended 130, or 1 on a traceback)
    code, out, err = swarm.stop(signal.SIGINT, timeout=60)
    assert "Traceback" not in err and "[ros2run]" not in out, (out[-2000:], err[-3000:])
    assert code == 0 and "swarm: stopping" in err, (code, err[-3000:])


def test_hz_reports_the_rate_and_exits_cleanly_on_ctrl_c(
    spawn: Callable[..., Process],
) -> None:
    peer(spawn, "rate", "/ros2lite_test/ticks", "20")
    hz = spawn(str(ROS2), "topic", "hz", "/ros2lite_test/ticks", "--window", "10")
    line = hz.wait_for_line(lambda s: s.startswith("average rate: "))
    rate = float(line.split(": ")[1])
    assert 5.0 < rate < 40.0, line
    stats = hz.wait_for_line(lambda s: True)
    assert re.fullmatch(
        r"\tmin: \d+\.\d{3}s max: \d+\.\d{3}s std dev: \d+\.\d{5}s window: \d+\n", stats
    ), stats
    code, _, stderr = hz.stop(signal.SIGINT)
    assert code == signal.SIGINT, stderr  # ros2cli's main returns signal.SIGINT on Ctrl-C
    assert "Traceback" not in stderr


# --- bag record / info -------------------------------------------------------------------------


def installed_hash(type_name: str) -> str:
    package, _, name = type_name.split("/")
    path = Path(get_package_share_directory(package)) / "msg" / f"{name}.json"
    hashes = json.loads(path.read_text())["type_hashes"]
    return next(h["hash_string"] for h in hashes if h["type_name"] == type_name)


@pytest.mark.parametrize("stop_signal", [signal.SIGINT, signal.SIGTERM], ids=["int", "term"])
def test_record_writes_every_message_and_info_lists_it(
    ros_env: dict[str, str],
    spawn: Callable[..., Process],
    tmp_path: Path,
    stop_signal: int,
) -> None:
    from mcap.reader import make_reader
    from mcap_ros2.decoder import DecoderFactory

    bag = tmp_path / "bag"
    topic_a, topic_b, n_a, n_b = "/ros2lite_test/vectors", "/ros2lite_test/text", 40, 25
    recorder = spawn(str(ROS2), "bag", "record", "-o", str(bag), topic_a, topic_b)
    publisher = peer(spawn, "counts", topic_a, str(n_a), topic_b, str(n_b))
    publisher.wait_for_line(lambda line: line.strip() == "done")
    code, _, stderr = recorder.stop(stop_signal)
    assert code == 0, stderr
    assert f"Recording to '{bag}'" in stderr
    assert f"Subscribed to topic '{topic_a}'" in stderr

    counts: Counter[str] = Counter()
    ticks, texts, delays = set(), set(), []
    with (bag / "bag_0.mcap").open("rb") as handle:  # rosbag2's file name: <folder>_0.mcap
        reader = make_reader(handle, decoder_factories=[DecoderFactory()])
        assert reader.get_header().profile == "ros2"
        for _, channel, message, decoded in reader.iter_decoded_messages():
            counts[channel.topic] += 1
            delays.append(message.log_time - message.publish_time)
            if channel.topic == topic_a:
                ticks.add(decoded.tick)
            else:
                texts.add(decoded.data)
        handle.seek(0)
        summary = make_reader(handle).get_summary()
        records = {m.name: m.metadata for m in make_reader(handle).iter_metadata()}
    assert counts == {topic_a: n_a, topic_b: n_b}
    assert ticks == set(range(n_a))
    assert texts == {f"message {i}" for i in range(n_b)}
    # log time = receive time, publish time = the sender's stamp: apart, and in that order
    assert all(0 < d < 5_000_000_000 for d in delays), delays[:5]
    assert summary is not None
    for channel in summary.channels.values():
        schema = summary.schemas[channel.schema_id]
        assert channel.metadata["topic_type_hash"] == installed_hash(schema.name)
        offered = yaml.safe_load(channel.metadata["offered_qos_profiles"])
        assert [q["reliability"] for q in offered] == ["reliable"]
        assert schema.encoding == "ros2msg"
    serialized = yaml.safe_load(records["rosbag2"]["serialized_metadata"])
    assert serialized["message_count"] == n_a + n_b

    meta = yaml.safe_load((bag / "metadata.yaml").read_text())["rosbag2_bagfile_information"]
    assert meta["storage_identifier"] == "mcap"
    assert meta["ros_distro"] == ros_env["ROS_DISTRO"] == "jazzy"
    assert meta["relative_file_paths"] == ["bag_0.mcap"]
    for entry in meta["topics_with_message_count"]:
        topic = entry["topic_metadata"]
        assert topic["type_description_hash"] == installed_hash(topic["type"])
        assert [q["reliability"] for q in topic["offered_qos_profiles"]] == ["reliable"]

    info = ros2(ros_env, "bag", "info", str(bag))
    assert info.returncode == 0, info.stderr
    assert "\nStorage id:        mcap\n" in info.stdout
    assert "\nROS Distro:        jazzy\n" in info.stdout
    assert f"\nMessages:          {n_a + n_b}\n" in info.stdout
    for topic, type_name, n in [
        (topic_a, "spsp_msgs/msg/SemanticVector", n_a),
        (topic_b, "std_msgs/msg/String", n_b),
    ]:
        line = f"Topic: {topic} | Type: {type_name} | Count: {n} | Serialization Format: cdr"
        assert line in info.stdout


START_NS = 1_775_520_123_000_000_042  # Apr  7 2026 00:02:03 UTC, and 42 ns
DURATION_NS = 3_045_000_000


def known_bag(folder: Path) -> None:
    """A bag of two String messages, 3.045 s apart, written by ros2lite's own writer."""
    from rclpy.qos import QoSProfile
    from rclpy.serialization import serialize_message
    from ros2lite.bag_writer import BagWriter, TypeRegistry
    from std_msgs.msg import String

    types = TypeRegistry()
    types.ensure("std_msgs/msg/String")
    writer = BagWriter(folder)
    writer.add_topic("/chatter", "std_msgs/msg/String", types.store, [QoSProfile(depth=10)])
    for stamp in (START_NS, START_NS + DURATION_NS):
        writer.write("/chatter", serialize_message(String(data="hi")), stamp, stamp - 1000)
    writer.close()


def expected_info(files: str, size: int) -> str:
    """rosbag2 Jazzy's text for `known_bag`, written out by hand (format_bag_metadata.cpp)."""
    kib = f"{size / 1024:.1f} KiB"
    return (
        "\n"
        f"Files:             {files}\n"
        f"Bag size:          {kib}\n"
        "Storage id:        mcap\n"
        "ROS Distro:        jazzy\n"
        "Duration:          3.045000000s\n"
        "Start:             Apr  7 2026 00:02:03.000000042 (1775520123.000000042)\n"
        "End:               Apr  7 2026 00:02:06.045000042 (1775520126.045000042)\n"
        "Messages:          2\n"
        "Topic information: Topic: /chatter | Type: std_msgs/msg/String | Count: 2 | "
        "Serialization Format: cdr\n"
        "Service:           0\n"
        "Service information: \n"
    )


def test_bag_info_prints_jazzy_s_text_for_a_folder_and_for_its_mcap_file(
    ros_env: dict[str, str], tmp_path: Path
) -> None:
    bag = tmp_path / "known"
    known_bag(bag)
    env = dict(ros_env, TZ="UTC")
    folder_size = sum(f.stat().st_size for f in bag.iterdir())  # rosbag2: the whole folder
    info = ros2(env, "bag", "info", str(bag))
    assert info.returncode == 0, info.stderr
    assert info.stdout == expected_info("known_0.mcap", folder_size)

    mcap_file = bag / "known_0.mcap"  # rosbag2 reads a lone file's own records
    info = ros2(env, "bag", "info", str(mcap_file))
    assert info.returncode == 0, info.stderr
    assert info.stdout == expected_info(str(mcap_file), mcap_file.stat().st_size)

    names = ros2(env, "bag", "info", "-t", str(bag))
    assert names.stdout == "/chatter\n"


def test_bag_info_refuses_missing_and_non_bag_paths(
    ros_env: dict[str, str], tmp_path: Path
) -> None:
    missing = ros2(ros_env, "bag", "info", str(tmp_path / "nope"))
    assert missing.returncode == 2  # ros2bag's argparse check
    assert missing.stderr.strip().endswith(f"Bag path '{tmp_path / 'nope'}' does not exist!")
    empty = ros2(ros_env, "bag", "info", str(tmp_path))
    assert empty.returncode == 1
    assert empty.stderr.strip() == f"Could not find metadata in bag directory {tmp_path}"
    junk = tmp_path / "junk.mcap"
    junk.write_bytes(b"not an mcap file")
    bad = ros2(ros_env, "bag", "info", str(junk))
    assert bad.returncode == 1
    assert bad.stderr.startswith(f"No plugin detected that could open file {junk}")


def test_record_refuses_an_existing_output_folder(ros_env: dict[str, str], tmp_path: Path) -> None:
    done = ros2(ros_env, "bag", "record", "-o", str(tmp_path), "/x")
    assert done.returncode == 1
    assert f"Output folder '{tmp_path}' already exists." in done.stderr


# --- run and the hand-over -----------------------------------------------------------------


def test_run_unknown_package_fails_clearly(ros_env: dict[str, str]) -> None:
    done = ros2(ros_env, "run", "no_such_package", "some_node")
    assert done.returncode != 0
    assert done.stderr.strip() == "Package 'no_such_package' not found"


# `trap`: prints each SIGINT as it comes (a Python handler runs at once, even in a sleep: two
# signals a millisecond apart print twice), then exits 0 half a second after the first
FAKE_EXECUTABLE = """#!/bin/bash
TRAP='
import signal, sys, time
got = []
signal.signal(signal.SIGINT, lambda *_: (print("got INT", flush=True), got.append(1)))
print("trapping", flush=True)
while not got:
    time.sleep(0.01)
time.sleep(0.5)
'
case "$1" in
  exit) exit "$2" ;;
  kill) kill -"$2" $$ ;;
  trap) exec python3 -c "$TRAP" ;;
  *) echo "ran with: $*" ;;
esac
"""


def fake_package(prefix: Path, package: str, executable: str) -> None:
    """An ament prefix holding one package whose executable echoes its arguments."""
    index = prefix / "share" / "ament_index" / "resource_index" / "packages"
    index.mkdir(parents=True)
    (index / package).touch()
    script = prefix / "lib" / package / executable
    script.parent.mkdir(parents=True)
    script.write_text(FAKE_EXECUTABLE)
    script.chmod(0o755)


def test_run_runs_the_package_executable_as_a_child_as_ros2run_does(
    ros_env: dict[str, str], tmp_path: Path
) -> None:
    fake_package(tmp_path, "fake_pkg", "hello")
    env = dict(ros_env, AMENT_PREFIX_PATH=f"{tmp_path}{os.pathsep}{ros_env['AMENT_PREFIX_PATH']}")
    done = ros2(env, "run", "fake_pkg", "hello", "--ros-args", "-p", "a:=1")
    assert done.returncode == 0, done.stderr
    assert done.stdout == "ran with: --ros-args -p a:=1\n"
    missing = ros2(env, "run", "fake_pkg", "nope")
    assert missing.returncode != 0
    assert missing.stderr.strip() == "No executable found"
    failing = ros2(env, "run", "fake_pkg", "hello", "exit", "3")
    assert failing.returncode == 3
    assert failing.stdout.endswith("[ros2run]: Process exited with failure 3\n")
    killed = ros2(env, "run", "fake_pkg", "hello", "kill", "TERM")
    assert killed.returncode == 256 - signal.SIGTERM  # sys.exit(-15), as ros2run returns it
    assert killed.stdout.endswith("[ros2run]: Terminated\n")


def test_run_passes_signals_to_its_child(ros_env: dict[str, str], tmp_path: Path) -> None:
    """Off a terminal, a SIGINT to `ros2 run`'s pid (ros2run would keep it) or to its group
    reaches the child. Twice would show as two lines when the child runs between the two
    deliveries; on a busy machine the kernel merges them, so a double is not always caught."""
    fake_package(tmp_path, "fake_pkg", "hello")
    env = dict(ros_env, AMENT_PREFIX_PATH=f"{tmp_path}{os.pathsep}{ros_env['AMENT_PREFIX_PATH']}")
    for to_group in (False, True):
        argv = [str(ROS2), "run", "fake_pkg", "hello", "trap"]
        run = subprocess.Popen(
            argv, env=env, stdout=subprocess.PIPE, text=True, start_new_session=True
        )
        assert run.stdout is not None
        assert run.stdout.readline() == "trapping\n"
        if to_group:  # a launcher's killpg, or Ctrl-C in a terminal
            os.killpg(run.pid, signal.SIGINT)
        else:  # kill -INT <pid of ros2 run>: ros2run would keep the node running
            run.send_signal(signal.SIGINT)
        out, _ = run.communicate(timeout=STEP_TIMEOUT_S)
        assert run.returncode == 0
        assert out == "got INT\n", (to_group, out)


def test_run_on_a_terminal_lets_ctrl_c_reach_the_child_once(
    ros_env: dict[str, str], tmp_path: Path
) -> None:
    """On a terminal the child shares `ros2 run`'s group (as with ros2run): the terminal's
    Ctrl-C reaches it directly (not ignored: `ros2 run` ignores it, the child must not inherit
    that), and `ros2 run` does not pass it on a second time (see above on catching doubles)."""
    import fcntl
    import pty
    import termios

    fake_package(tmp_path, "fake_pkg", "hello")
    env = dict(ros_env, AMENT_PREFIX_PATH=f"{tmp_path}{os.pathsep}{ros_env['AMENT_PREFIX_PATH']}")
    master, slave = pty.openpty()

    def controlling_terminal() -> None:  # a new session whose terminal is the pty
        fcntl.ioctl(0, termios.TIOCSCTTY, 0)

    run = subprocess.Popen(
        [str(ROS2), "run", "fake_pkg", "hello", "trap"],
        env=env,
        stdin=slave,
        stdout=slave,
        stderr=slave,
        start_new_session=True,
        preexec_fn=controlling_terminal,
    )
    os.close(slave)
    seen = b""
    deadline = time.monotonic() + STEP_TIMEOUT_S
    while b"trapping" not in seen and time.monotonic() < deadline:
        seen += os.read(master, 1024)
    os.write(master, b"\x03")  # Ctrl-C, as the terminal's line discipline turns it into SIGINT
    assert run.wait(timeout=STEP_TIMEOUT_S) == 0
    with contextlib.suppress(OSError):  # the pty reads EIO once every writer has gone
        while chunk := os.read(master, 1024):
            seen += chunk
    os.close(master)
    assert seen.count(b"got INT") == 1, seen


def test_a_real_ros2_on_path_takes_over(ros_env: dict[str, str], tmp_path: Path) -> None:
    real = tmp_path / "bin" / "ros2"
    real.parent.mkdir()
    real.write_text('#!/bin/sh\necho "real ros2: $*"\n')
    real.chmod(0o755)
    env = dict(ros_env, PATH=f"{ros_env['PATH']}{os.pathsep}{real.parent}")
    done = ros2(env, "topic", "list", "-t")
    assert done.returncode == 0, done.stderr
    assert done.stdout == "real ros2: topic list -t\n"
    env["ROS2LITE_NO_HANDOVER"] = "1"
    assert ros2(env, "run", "no_such_package", "x").stderr.strip().startswith("Package")


def test_an_importable_ros2cli_takes_over(ros_env: dict[str, str], tmp_path: Path) -> None:
    package = tmp_path / "ros2cli"
    package.mkdir()
    (package / "__init__.py").touch()
    (package / "cli.py").write_text(
        "import sys\n\ndef main():\n    print('ros2cli main:', sys.argv)\n    return 0\n"
    )
    env = dict(ros_env, PYTHONPATH=f"{tmp_path}{os.pathsep}{ros_env.get('PYTHONPATH', '')}")
    done = ros2(env, "bag", "info", "x")
    assert done.returncode == 0, done.stderr
    assert done.stdout == "ros2cli main: ['ros2', 'bag', 'info', 'x']\n"
