"""The `ros2` command of pip-only installs (tools/ros2lite), run as users run it.

Real processes over Fast DDS on a private domain: a publisher (ros2lite_peer.py) on one side and
`$VENV/bin/ros2` on the other. Output formats are checked byte for byte where ros2cli's are
known, and bags are read back with the independent mcap library.
"""

from __future__ import annotations

import json
import os
import queue
import re
import signal
import subprocess
import sys
import threading
import time
from collections import Counter
from collections.abc import Callable, Iterator
from pathlib import Path

import pytest
import yaml
from ament_index_python.packages import get_package_share_directory
from msg_samples import message_to_dict, sample_message, spsp_message_types
from ros2lite.yaml_format import echo_text, message_to_yaml
from std_msgs.msg import Float32MultiArray, MultiArrayDimension, MultiArrayLayout

ROOT = Path(__file__).resolve().parents[2]
VENV = Path(os.environ.get("VIRTUAL_ENV", ROOT / ".venv"))
ROS2 = VENV / "bin" / "ros2"
PEER = Path(__file__).with_name("ros2lite_peer.py")
STEP_TIMEOUT_S = 25.0


@pytest.fixture(scope="module", autouse=True)
def _launcher() -> None:
    if not ROS2.exists():
        pytest.fail(f"run tools/bootstrap.sh first: no launcher at {ROS2}")


class Process:
    """A child process whose stdout lines are collected by a thread, to wait on them."""

    def __init__(self, args: list[str], env: dict[str, str]) -> None:
        self.popen = subprocess.Popen(
            args, env=env, stdout=subprocess.PIPE, stderr=subprocess.PIPE, text=True
        )
        self.lines: queue.Queue[str] = queue.Queue()
        self.seen: list[str] = []
        threading.Thread(target=self._read, daemon=True).start()

    def _read(self) -> None:
        assert self.popen.stdout is not None
        for line in self.popen.stdout:
            self.lines.put(line)

    def wait_for_line(self, match: Callable[[str], bool], timeout: float = STEP_TIMEOUT_S) -> str:
        """The first new stdout line that matches; fails the test after `timeout` seconds."""
        deadline = time.monotonic() + timeout
        while (left := deadline - time.monotonic()) > 0:
            try:
                line = self.lines.get(timeout=left)
            except queue.Empty:
                break
            self.seen.append(line)
            if match(line):
                return line
        pytest.fail(f"no matching line from {self.popen.args} in {timeout} s: {self.seen}")

    def stop(self, sig: int = signal.SIGINT, timeout: float = STEP_TIMEOUT_S) -> tuple[int, str]:
        """Sends `sig`, waits for the exit; returns (exit code, stderr)."""
        if self.popen.poll() is None:
            self.popen.send_signal(sig)
        try:
            self.popen.wait(timeout=timeout)
        except subprocess.TimeoutExpired:
            self.popen.kill()
            self.popen.wait()
        assert self.popen.stderr is not None
        return self.popen.returncode, self.popen.stderr.read()


@pytest.fixture
def spawn(ros_env: dict[str, str]) -> Iterator[Callable[..., Process]]:
    """Starts processes in the test's ROS environment; stops any still running at the end."""
    started: list[Process] = []

    def start(*args: str) -> Process:
        process = Process(list(args), ros_env)
        started.append(process)
        return process

    yield start
    for process in reversed(started):
        process.stop()


def peer(spawn: Callable[..., Process], *args: str) -> Process:
    process = spawn(sys.executable, str(PEER), *args)
    process.wait_for_line(lambda line: line.strip() == "ready")
    return process


def ros2(
    env: dict[str, str], *args: str, timeout: float = STEP_TIMEOUT_S
) -> subprocess.CompletedProcess:
    return subprocess.run(
        [str(ROS2), *args], env=env, capture_output=True, text=True, timeout=timeout
    )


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


def test_echo_once_prints_the_published_semantic_vector(
    ros_env: dict[str, str], spawn: Callable[..., Process]
) -> None:
    """Transient local publisher: only QoS adapted to it gets the one message it sent."""
    from spsp_msgs.msg import SemanticVector

    peer(spawn, "latched", "/ros2lite_test/semantic")
    done = ros2(ros_env, "topic", "echo", "--once", "/ros2lite_test/semantic")
    assert done.returncode == 0, done.stderr
    lines = done.stdout.splitlines(keepends=True)
    warning = "WARNING: topic [/ros2lite_test/semantic] does not appear to be published yet\n"
    if lines and lines[0] == warning:  # discovery took longer than the grace time
        lines = lines[1:]
    text = "".join(lines)
    assert text.endswith("\n---\n")
    assert text.count("---\n") == 1
    assert yaml.safe_load(text[: -len("---\n")]) == message_to_dict(sample_message(SemanticVector))


def test_topic_list_shows_a_published_topic_with_its_type(
    ros_env: dict[str, str], spawn: Callable[..., Process]
) -> None:
    peer(spawn, "latched", "/ros2lite_test/listed")
    expected = "/ros2lite_test/listed [spsp_msgs/msg/SemanticVector]"
    deadline = time.monotonic() + STEP_TIMEOUT_S
    outputs = []
    while time.monotonic() < deadline:  # a fresh process's discovery may miss it: ask again
        done = ros2(ros_env, "topic", "list", "-t")
        assert done.returncode == 0, done.stderr
        outputs.append(done.stdout)
        if expected in done.stdout.splitlines():
            break
    else:
        pytest.fail(f"{expected!r} never listed: {outputs}")
    plain = ros2(ros_env, "topic", "list", "--spin-time", "2")
    assert all(" [" not in line for line in plain.stdout.splitlines())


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
    code, stderr = hz.stop(signal.SIGINT)
    assert code == 0, stderr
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
    code, stderr = recorder.stop(stop_signal)
    assert code == 0, stderr
    assert f"Recording to '{bag}'" in stderr
    assert f"Subscribed to topic '{topic_a}'" in stderr

    counts: Counter[str] = Counter()
    ticks, texts = set(), set()
    with (bag / "bag.mcap").open("rb") as handle:
        reader = make_reader(handle, decoder_factories=[DecoderFactory()])
        for _, channel, _, decoded in reader.iter_decoded_messages():
            counts[channel.topic] += 1
            if channel.topic == topic_a:
                ticks.add(decoded.tick)
            else:
                texts.add(decoded.data)
    assert counts == {topic_a: n_a, topic_b: n_b}
    assert ticks == set(range(n_a))
    assert texts == {f"message {i}" for i in range(n_b)}

    meta = yaml.safe_load((bag / "metadata.yaml").read_text())["rosbag2_bagfile_information"]
    assert meta["storage_identifier"] == "mcap"
    for entry in meta["topics_with_message_count"]:
        topic = entry["topic_metadata"]
        assert topic["type_description_hash"] == installed_hash(topic["type"])
        assert [q["reliability"] for q in topic["offered_qos_profiles"]] == ["reliable"]

    info = ros2(ros_env, "bag", "info", str(bag))
    assert info.returncode == 0, info.stderr
    assert "\nStorage id:        mcap\n" in info.stdout
    assert f"\nMessages:          {n_a + n_b}\n" in info.stdout
    for topic, type_name, n in [
        (topic_a, "spsp_msgs/msg/SemanticVector", n_a),
        (topic_b, "std_msgs/msg/String", n_b),
    ]:
        line = f"Topic: {topic} | Type: {type_name} | Count: {n} | Serialization Format: cdr"
        assert line in info.stdout


def test_record_refuses_an_existing_output_folder(ros_env: dict[str, str], tmp_path: Path) -> None:
    done = ros2(ros_env, "bag", "record", "-o", str(tmp_path), "/x")
    assert done.returncode == 1
    assert f"Output folder '{tmp_path}' already exists." in done.stderr


# --- run and the hand-over -----------------------------------------------------------------


def test_run_unknown_package_fails_clearly(ros_env: dict[str, str]) -> None:
    done = ros2(ros_env, "run", "no_such_package", "some_node")
    assert done.returncode != 0
    assert done.stderr.strip() == "Package 'no_such_package' not found"


def fake_package(prefix: Path, package: str, executable: str) -> None:
    """An ament prefix holding one package whose executable echoes its arguments."""
    index = prefix / "share" / "ament_index" / "resource_index" / "packages"
    index.mkdir(parents=True)
    (index / package).touch()
    script = prefix / "lib" / package / executable
    script.parent.mkdir(parents=True)
    script.write_text('#!/bin/sh\necho "ran with: $*"\n')
    script.chmod(0o755)


def test_run_execs_the_package_executable_with_its_arguments(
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
