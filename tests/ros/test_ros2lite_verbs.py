"""ros2lite's `topic pub | info`, `node`, `interface` and `param` verbs, run as users run them.

Real processes over Fast DDS on a private domain: `$VENV/bin/ros2` on one side and, on the
other, another ros2lite command or PEER, a small rclpy node with parameters and endpoints of
known QoS. Texts are ros2cli's (ros2topic, ros2node, ros2param, ros2interface of Jazzy).
"""

from __future__ import annotations

import json
import re
import subprocess
import sys
import time
import types
from collections.abc import Callable
from pathlib import Path

import pytest
import yaml
from ament_index_python.packages import get_package_share_directory
from cli_process import ROS2, STEP_TIMEOUT_S, Process, ros2, ros2_each
from msg_samples import message_to_dict, sample_message, spsp_message_types
from ros2lite import graph
from ros2lite.__main__ import build_parser
from ros2lite.publish import set_message_fields

NODE = "/ros2lite_verbs/verbs_peer"
INFO_TOPIC = "/ros2lite_verbs/info"

# A node with parameters (gain refuses negative values), a publisher and two subscriptions
# of INFO_TOPIC.
PEER = """
import contextlib
import rclpy
from rcl_interfaces.msg import SetParametersResult
from rclpy.executors import ExternalShutdownException
from rclpy.qos import DurabilityPolicy, QoSProfile, ReliabilityPolicy
from std_msgs.msg import String

rclpy.init()
node = rclpy.create_node("verbs_peer", namespace="/ros2lite_verbs")
node.declare_parameter("gain", 1.5)
node.declare_parameter("label", "left")
node.declare_parameter("ids", [3, 1, 2])


def check(parameters):
    for p in parameters:
        if p.name == "gain" and p.value < 0:
            return SetParametersResult(successful=False, reason="gain must not be negative")
    return SetParametersResult(successful=True)


node.add_on_set_parameters_callback(check)
offered = QoSProfile(
    depth=7, reliability=ReliabilityPolicy.RELIABLE, durability=DurabilityPolicy.TRANSIENT_LOCAL
)
node.create_publisher(String, "/ros2lite_verbs/info", offered)
for _ in range(2):
    node.create_subscription(
        String, "/ros2lite_verbs/info", lambda m: None,
        QoSProfile(depth=3, reliability=ReliabilityPolicy.BEST_EFFORT),
    )
print("ready", flush=True)
with contextlib.suppress(KeyboardInterrupt, ExternalShutdownException):
    while rclpy.ok():  # not rclpy.spin: it can lose a SIGINT (tests/ros/spin.py)
        rclpy.spin_once(node, timeout_sec=0.1)
"""


@pytest.fixture
def peer(spawn: Callable[..., Process]) -> Process:
    process = spawn(sys.executable, "-c", PEER)
    process.wait_for_line(lambda line: line.strip() == "ready")
    return process


def ros2_all(env: dict[str, str], *commands: list[str]) -> list[subprocess.CompletedProcess]:
    """Several independent `ros2` commands at once: most of their time is discovery waits."""
    started = [
        subprocess.Popen(
            [str(ROS2), *c], env=env, stdout=subprocess.PIPE, stderr=subprocess.PIPE, text=True
        )
        for c in commands
    ]
    done = []
    for command, process in zip(commands, started, strict=True):
        try:
            out, err = process.communicate(timeout=STEP_TIMEOUT_S)
        except subprocess.TimeoutExpired:
            process.kill()
            out, err = process.communicate()
        done.append(subprocess.CompletedProcess(command, process.returncode, out, err))
    return done


def flow(values: object) -> str:
    """YAML on one line, as users type it after `ros2 topic pub`."""
    return yaml.safe_dump(values, default_flow_style=True, width=sys.maxsize).strip()


def installed_hash(type_name: str) -> str:
    package, _, name = type_name.split("/")
    path = Path(get_package_share_directory(package)) / "msg" / f"{name}.json"
    hashes = json.loads(path.read_text())["type_hashes"]
    return next(h["hash_string"] for h in hashes if h["type_name"] == type_name)


# --- commands without a verb ----------------------------------------------------------------


def commands_with_verbs() -> dict[str, list[str]]:
    """Each `ros2` command that has verbs (any added later too), with its verbs' names."""
    import argparse

    def verbs_of(parser: argparse.ArgumentParser) -> dict[str, argparse.ArgumentParser]:
        actions = [a for a in parser._actions if isinstance(a, argparse._SubParsersAction)]
        return dict(actions[0].choices) if actions else {}

    return {
        name: sorted(verbs_of(command))
        for name, command in verbs_of(build_parser()).items()
        if verbs_of(command)
    }


def test_a_command_without_its_verb_prints_its_help_and_exits_0(ros_env: dict[str, str]) -> None:
    """ros2cli's CommandExtension.main: bare `ros2` and `ros2 node` (and every command with
    verbs) print the help, whose "Commands:" list ends with the hint, and exit 0."""
    commands = commands_with_verbs()
    assert {"bag", "interface", "node", "param", "topic"} <= set(commands)
    done = ros2_each(ros_env, [[], *([name] for name in commands)])
    for prog, result in zip(["ros2", *(f"ros2 {n}" for n in commands)], done, strict=True):
        assert (result.returncode, result.stderr) == (0, ""), (prog, result)
        assert result.stdout.startswith(f"usage: {prog} [-h]"), (prog, result.stdout)
        assert result.stdout.endswith(
            f"\n\n  Call `{prog} <command> -h` for more detailed usage.\n"
        ), (prog, result.stdout)
    assert "\nCommands:\n  bag        Various rosbag related sub-commands\n" in done[0].stdout
    node = done[1 + list(commands).index("node")].stdout
    assert node.endswith(
        "\n\nVarious node related sub-commands\n\noptions:\n"
        "  -h, --help            show this help message and exit\n\n"
        "Commands:\n  info  Output information about a node\n"
        "  list  Output a list of available nodes\n\n"
        "  Call `ros2 node <command> -h` for more detailed usage.\n"
    ), node
    for name, verbs in commands.items():
        text = done[1 + list(commands).index(name)].stdout
        assert all(f"\n  {verb} " in text for verb in verbs), (name, text)


# --- topic pub -----------------------------------------------------------------------------


def test_set_message_fields_follows_rosidl_runtime_py() -> None:
    """Nested messages, sequences of messages, numbers converted by the field's type."""
    from builtin_interfaces.msg import Time
    from std_msgs.msg import Float32MultiArray

    from spsp_msgs.msg import EpisodeStatus, RobotStateArray

    msg = RobotStateArray()
    setters = set_message_fields(
        msg,
        {"tick": 3, "states": [{"id": 1, "position": {"x": 2}}, {"alive": True}]},
        expand_time_now=True,
    )
    assert setters == []
    assert [s.id for s in msg.states] == [1, 0]
    assert msg.states[0].position.x == 2.0 and isinstance(msg.states[0].position.x, float)
    assert msg.states[1].alive is True

    arrays = Float32MultiArray()
    set_message_fields(arrays, {"data": [1, 2.5], "layout": {"dim": [{"label": "a"}]}})
    assert list(arrays.data) == [1.0, 2.5]
    assert arrays.layout.dim[0].label == "a"

    status = EpisodeStatus()
    setters = set_message_fields(status, {"header": "auto"}, expand_header_auto=True)
    assert len(setters) == 1
    setters[0](Time(sec=7, nanosec=8))
    assert (status.header.stamp.sec, status.header.stamp.nanosec) == (7, 8)
    setters = set_message_fields(status, {"header": {"stamp": "now"}}, expand_time_now=True)
    assert len(setters) == 1

    with pytest.raises(AttributeError, match="'EpisodeStatus' object has no attribute 'nope'"):
        set_message_fields(EpisodeStatus(), {"nope": 1})
    with pytest.raises(TypeError, match="Value '5' is expected to be a dictionary but is a int"):
        set_message_fields(EpisodeStatus(), {"header": 5})
    with pytest.raises(ValueError):
        set_message_fields(EpisodeStatus(), {"episode": "many"})


# A volatile reader skips what a writer sent before the reader matched it, even if the writer
# had matched the reader already (pub --once waits for that): both ends keep it (transient local).
LATCHED = ["--qos-reliability", "reliable", "--qos-durability", "transient_local"]


def echo_once(spawn: Callable[..., Process], topic: str, type_name: str) -> Process:
    return spawn(str(ROS2), "topic", "echo", "--once", topic, type_name, *LATCHED)


def pub_once(spawn: Callable[..., Process], topic: str, type_name: str, values: str) -> Process:
    """`topic pub --once`, up long enough for echo to fetch the message."""
    args = ["--once", "--keep-alive", "3", *LATCHED, topic, type_name, values]
    return spawn(str(ROS2), "topic", "pub", *args)


def test_pub_once_prints_ros2cli_lines_and_echo_receives_it(
    ros_env: dict[str, str], spawn: Callable[..., Process]
) -> None:
    echo = spawn(str(ROS2), "topic", "echo", "--once", "/ros2lite_verbs/chatter")
    args = ["--once", "--keep-alive", "3", "--qos-durability", "transient_local"]
    args += ["/ros2lite_verbs/chatter", "std_msgs/msg/String", "data: hello"]
    done = ros2(ros_env, "topic", "pub", *args)
    assert done.returncode == 0, done.stderr
    lines = done.stdout.splitlines(keepends=True)
    while lines and lines[0] == "Waiting for at least 1 matching subscription(s)...\n":
        lines.pop(0)
    assert "".join(lines) == (
        "publisher: beginning loop\npublishing #1: std_msgs.msg.String(data='hello')\n\n"
    )
    code, rest, stderr = echo.finish()
    assert code == 0, stderr
    assert rest.endswith("data: hello\n---\n"), rest  # after echo's own warning, if any


def test_pub_round_trips_every_spsp_type_through_echo(
    ros_env: dict[str, str], spawn: Callable[..., Process]
) -> None:
    """Every field of every spsp_msgs type, from YAML on pub's command line to echo's YAML."""
    types = {f"spsp_msgs/msg/{name}": cls for name, cls in spsp_message_types().items()}
    topic = {name: "/ros2lite_verbs/" + name.rsplit("/", 1)[1] for name in types}
    echoes = {name: echo_once(spawn, topic[name], name) for name in types}
    publishers = {
        name: pub_once(spawn, topic[name], name, flow(message_to_dict(sample_message(cls))))
        for name, cls in types.items()
    }
    for name, cls in types.items():
        code, text, stderr = echoes[name].finish()
        assert code == 0, f"{name}: {stderr}"
        assert text.endswith("---\n") and text.count("---\n") == 1, f"{name}: {text}"
        assert yaml.safe_load(text[: -len("---\n")]) == message_to_dict(sample_message(cls)), name
        code, text, stderr = publishers[name].finish()
        assert code == 0, f"{name}: {stderr}"
        assert f"publishing #1: {name.replace('/', '.')}(" in text, name


def test_pub_stamps_now_and_auto_with_the_publish_time(
    ros_env: dict[str, str], spawn: Callable[..., Process]
) -> None:
    cases = {
        "spsp_msgs/msg/EpisodeStatus": "{header: auto, task: food}",
        "spsp_msgs/msg/RobotState": "{header: {stamp: now, frame_id: arena}, id: 4}",
    }
    echoes = {
        name: echo_once(spawn, f"/ros2lite_verbs/stamp{i}", name) for i, name in enumerate(cases)
    }
    before = time.time()
    for i, (name, values) in enumerate(cases.items()):
        pub_once(spawn, f"/ros2lite_verbs/stamp{i}", name, values)
    for name, echo in echoes.items():
        code, text, stderr = echo.finish()
        assert code == 0, f"{name}: {stderr}"
        received = yaml.safe_load(text[: -len("---\n")])
        stamp = received["header"]["stamp"]["sec"] + received["header"]["stamp"]["nanosec"] * 1e-9
        assert before - 1 < stamp < time.time() + 1, (name, received)
    assert received["header"]["frame_id"] == "arena" and received["id"] == 4


# Messages of services and actions, which rosidl_runtime_py's get_message (and so ros2cli's
# pub and echo) take as messages like any other
SERVICE_MESSAGES = {
    "rcl_interfaces/srv/SetParameters_Request": {
        "parameters": [{"name": "gain", "value": {"type": 3, "double_value": 2.5}}]
    },
    "rcl_interfaces/srv/SetParameters_Event": {
        "info": {"event_type": 2, "sequence_number": 7, "client_gid": list(range(16))},
        "response": [{"results": [{"successful": False, "reason": "no"}]}],
    },
}


def test_pub_and_echo_take_service_messages_as_get_message_does(
    spawn: Callable[..., Process],
) -> None:
    topics = {name: f"/ros2lite_verbs/srv{i}" for i, name in enumerate(SERVICE_MESSAGES)}
    echoes = {name: echo_once(spawn, topics[name], name) for name in SERVICE_MESSAGES}
    publishers = {
        name: pub_once(spawn, topics[name], name, flow(values))
        for name, values in SERVICE_MESSAGES.items()
    }
    for name, values in SERVICE_MESSAGES.items():
        code, text, stderr = publishers[name].finish()
        assert code == 0, f"{name}: {stderr}"
        assert f"publishing #1: {name.replace('/', '.')}(" in text, name
        code, text, stderr = echoes[name].finish()
        assert code == 0, f"{name}: {stderr}"
        expected = graph.message_class(name)()
        set_message_fields(expected, values)
        assert yaml.safe_load(text[: -len("---\n")]) == message_to_dict(expected), name


def test_message_class_finds_what_get_message_finds(monkeypatch: pytest.MonkeyPatch) -> None:
    """rosidl_runtime_py.utilities.get_message (Jazzy): `pkg/Name` is in pkg.msg, any module's
    class with SLOT_TYPES is a message, `X_FeedbackMessage` is the action's Impl one."""
    assert graph.message_class("std_msgs/String").__name__ == "String"
    for suffix in ("Request", "Response", "Event"):
        cls = graph.message_class(f"rcl_interfaces/srv/SetParameters_{suffix}")
        assert cls.__name__ == f"SetParameters_{suffix}"
    # an action package, as rosidl_generator_py lays it out (none is installed here)
    action = types.ModuleType("fake_actions.action")

    def message(name: str) -> type:
        return type(name, (), {"SLOT_TYPES": ()})

    class Fibonacci:
        Goal, Result, Feedback = message("Goal"), message("Result"), message("Feedback")

        class Impl:
            SendGoalService = type("SendGoalService", (), {})
            FeedbackMessage = message("FeedbackMessage")

    action.Fibonacci = Fibonacci
    for name in ("Goal", "Result", "Feedback", "SendGoal_Request", "GetResult_Response"):
        setattr(action, f"Fibonacci_{name}", message(f"Fibonacci_{name}"))
    monkeypatch.setitem(sys.modules, "fake_actions", types.ModuleType("fake_actions"))
    monkeypatch.setitem(sys.modules, "fake_actions.action", action)
    for name in ("Goal", "Result", "Feedback", "SendGoal_Request", "GetResult_Response"):
        assert graph.message_class(f"fake_actions/action/Fibonacci_{name}") is getattr(
            action, f"Fibonacci_{name}"
        )
    found = graph.message_class("fake_actions/action/Fibonacci_FeedbackMessage")
    assert found is Fibonacci.Impl.FeedbackMessage
    refused = {
        "rcl_interfaces/srv/SetParameters": "Expected the full name of a message, got",
        "fake_actions/action/Fibonacci": "Expected the full name of a message, got",
        "std_msgs/msg/Nope": "not found",
        "std_msgs": "not found",
        "/String": "not found",
        "no_such_pkg/msg/X": "not found",
    }
    for name, error in refused.items():
        with pytest.raises(ValueError, match=re.escape(error)):
            graph.message_class(name)


def test_pub_refuses_bad_input_with_ros2cli_messages(capsys: pytest.CaptureFixture) -> None:
    """Refused before any node exists, so in this process (`ros2` prints them, exit code 1)."""
    parser = build_parser()
    cases = [
        (
            ["std_msgs/msg/String", "nope: 1"],
            "Failed to populate field: 'String' object has no attribute 'nope'",
        ),
        (["std_msgs/msg/Nope"], "The passed message type is invalid"),
        (["rcl_interfaces/srv/SetParameters"], "The passed message type is invalid"),
        (
            ["std_msgs/msg/String", "[1, 2]"],
            "The passed value needs to be a dictionary in YAML format",
        ),
        (
            ["std_msgs/msg/String", "--max-wait-time-secs", "1"],
            "--max-wait-time-secs option is only effective with --wait-matching-subscriptions, "
            "--once or --times",
        ),
    ]
    for argv, message in cases:
        args = parser.parse_args(["topic", "pub", "/ros2lite_verbs/bad", *argv])
        with pytest.raises(RuntimeError) as refused:
            args.handler(args)
        assert str(refused.value) == message
    with pytest.raises(SystemExit) as exited:
        parser.parse_args(["topic", "pub", "-r", "0", "/x", "std_msgs/msg/String"])
    assert exited.value.code == 2
    assert "error: argument -r/--rate: Value must be positive" in capsys.readouterr().err


# --- topic info ----------------------------------------------------------------------------


def test_topic_info_counts_endpoints_and_verbose_shows_node_type_and_qos(
    ros_env: dict[str, str], peer: Process
) -> None:
    plain, done, missing = ros2_all(
        ros_env,
        ["topic", "info", INFO_TOPIC],
        ["topic", "info", "-v", INFO_TOPIC],
        ["topic", "info", "/ros2lite_verbs/none", "--spin-time", "0.2"],
    )
    assert plain.returncode == 0, plain.stderr
    assert plain.stdout == "Type: std_msgs/msg/String\nPublisher count: 1\nSubscription count: 2\n"
    assert done.returncode == 0, done.stderr
    hash_line = f"Topic type hash: {installed_hash('std_msgs/msg/String')}"

    def block(endpoint: str, reliability: str, durability: str, depth: int) -> str:
        return "\n".join(
            [
                "Node name: verbs_peer",
                "Node namespace: /ros2lite_verbs",
                "Topic type: std_msgs/msg/String",
                hash_line,
                f"Endpoint type: {endpoint}",
                "GID: <gid>",
                "QoS profile:",
                f"  Reliability: {reliability}",
                f"  History (Depth): KEEP_LAST ({depth})",
                f"  Durability: {durability}",
                "  Lifespan: Infinite",
                "  Deadline: Infinite",
                "  Liveliness: AUTOMATIC",
                "  Liveliness lease duration: Infinite",
            ]
        )

    expected = (
        "Type: std_msgs/msg/String\n\nPublisher count: 1\n\n"
        + block("PUBLISHER", "RELIABLE", "TRANSIENT_LOCAL", 7)
        + "\n\nSubscription count: 2\n\n"
        + 2 * (block("SUBSCRIPTION", "BEST_EFFORT", "VOLATILE", 3) + "\n\n")
    )
    text = re.sub(
        r"^GID: (?:[0-9a-f]{2}\.){15}[0-9a-f]{2}$", "GID: <gid>", done.stdout, flags=re.M
    )
    if "History (Depth): UNKNOWN" in text:  # Fast DDS does not tell remote endpoints' history
        expected = re.sub(r"KEEP_LAST \(\d+\)", "UNKNOWN", expected)
    assert text == expected

    assert (missing.returncode, missing.stderr) == (1, "Unknown topic '/ros2lite_verbs/none'\n")


# --- node ----------------------------------------------------------------------------------


def test_node_list_and_info_see_a_started_node(ros_env: dict[str, str], peer: Process) -> None:
    info, missing = ros2_all(
        ros_env, ["node", "info", NODE], ["node", "info", "/nobody", "--spin-time", "0.2"]
    )
    assert info.returncode == 0, info.stderr
    lines = info.stdout.splitlines()
    assert lines[:2] == [NODE, "  Subscribers:"]
    assert f"    {INFO_TOPIC}: std_msgs/msg/String" in lines
    service = f"    {NODE}/set_parameters: rcl_interfaces/srv/SetParameters"
    assert lines.index("  Publishers:") < lines.index("  Service Servers:") < lines.index(service)
    assert (missing.returncode, missing.stderr) == (1, "Unable to find node '/nobody'\n")

    deadline = time.monotonic() + STEP_TIMEOUT_S
    outputs = []
    while time.monotonic() < deadline:  # a fresh process's discovery may miss it: ask again
        plain, hidden = ros2_all(ros_env, ["node", "list"], ["node", "list", "-a"])
        assert plain.returncode == hidden.returncode == 0, plain.stderr + hidden.stderr
        outputs.append((plain.stdout, hidden.stdout))
        listed, every = plain.stdout.splitlines(), hidden.stdout.splitlines()
        own = [line for line in every if line.startswith("/_ros2cli_")]
        # ros2lite's own node is hidden, and shown with -a; the peer is in both. Other nodes
        # are not asserted absent: CI twice saw a /rosbag2_recorder there that no live process
        # of the tests held (tests/conftest.py finds those), so it is no sign of ros2lite's.
        if NODE in listed and NODE in every and own and not any(n in listed for n in own):
            assert listed == sorted(listed) and set(listed) <= set(every), outputs
            break
    else:
        pytest.fail(f"{NODE} never listed, with ros2lite's own node only under -a: {outputs}")


# --- interface -----------------------------------------------------------------------------

HEADER_EXPANDED = [
    "\tbuiltin_interfaces/Time stamp",
    "\t\tint32 sec",
    "\t\tuint32 nanosec",
    "\tstring frame_id",
]
POINT_EXPANDED = ["\tfloat64 x", "\tfloat64 y", "\tfloat64 z"]


def test_interface_show_prints_the_msg_text_with_nested_types(ros_env: dict[str, str]) -> None:
    msg_file = Path(get_package_share_directory("spsp_msgs")) / "msg" / "SemanticVector.msg"
    file_lines = [line.rstrip() for line in msg_file.read_text().splitlines()]
    errors = {
        "spsp_msgs/msg/Nope": "Could not find the interface '",
        "no_such_pkg/msg/X": "Unknown package 'no_such_pkg'",
        "spsp_msgs/SemanticVector": "Invalid name 'spsp_msgs/SemanticVector'. Expected three",
    }
    done, nested, listed, *failed = ros2_all(
        ros_env,
        ["interface", "show", "spsp_msgs/msg/SemanticVector"],
        ["interface", "show", "--all-comments", "spsp_msgs/msg/StaticEntities"],
        ["interface", "list", "-m"],
        *[["interface", "show", name] for name in errors],
    )
    assert done.returncode == 0, done.stderr
    lines = done.stdout.splitlines()
    assert [line for line in lines if not line.startswith("\t")] == file_lines
    header = next(i for i, line in enumerate(lines) if line.startswith("std_msgs/Header header"))
    assert lines[header + 1 : header + 5] == HEADER_EXPANDED
    point = next(i for i, line in enumerate(lines) if line.startswith("geometry_msgs/Point "))
    assert lines[point + 1 : point + 4] == POINT_EXPANDED
    assert "\t# One static, non-agent entity: a food location or an obstacle." in nested.stdout
    assert listed.stdout.startswith("Messages:\n")
    assert "    spsp_msgs/msg/SemanticVector" in listed.stdout.splitlines()
    assert "Services:" not in listed.stdout
    for result, error in zip(failed, errors.values(), strict=True):
        assert result.returncode == 1 and result.stderr.startswith(error), result.stderr

    bare = ros2(
        ros_env, "interface", "show", "--no-comments", "-", stdin="spsp_msgs/msg/StaticEntity"
    )
    assert bare.returncode == 0, bare.stderr
    # ros2interface cuts a trailing comment after its `#` (rosidl_adapter drops the `# `)
    assert bare.stdout == (
        "uint8 KIND_FOOD=0\nuint8 KIND_OBSTACLE=1\nuint32 id                    #\n"
        "uint8 kind                   #\ngeometry_msgs/Point position #\n"
        + "".join(f"{line}\n" for line in POINT_EXPANDED)
        + "float32 radius               #\n"
    )


# --- param ---------------------------------------------------------------------------------


def test_param_list_get_set_through_the_node_services(
    ros_env: dict[str, str], peer: Process
) -> None:
    listed, get, ids, unset, nobody = ros2_all(
        ros_env,
        ["param", "list", NODE, "--param-type"],
        ["param", "get", NODE, "gain"],
        ["param", "get", NODE, "ids", "--hide-type"],
        ["param", "get", NODE, "nope"],
        ["param", "get", "/nobody", "gain", "--spin-time", "0.2"],
    )
    assert listed.returncode == 0, listed.stderr
    assert listed.stdout == (
        "  gain (type: double)\n  ids (type: integer array)\n  label (type: string)\n"
        "  start_type_description_service (type: boolean)\n  use_sim_time (type: boolean)\n"
    )
    assert (get.returncode, get.stdout) == (0, "Double value is: 1.5\n"), get.stderr
    assert ids.stdout == "[3, 1, 2]\n", ids.stderr
    assert (unset.returncode, unset.stderr) == (1, "Parameter not set\n")
    assert (nobody.returncode, nobody.stderr) == (1, "Node not found\n")

    good = ros2(ros_env, "param", "set", NODE, "gain", "2.5")
    assert (good.returncode, good.stdout, good.stderr) == (0, "Set parameter successful\n", "")
    refused = ros2(ros_env, "param", "set", NODE, "gain", "-1.0")
    assert refused.returncode == 0
    assert refused.stdout == ""
    assert refused.stderr == "Setting parameter failed: gain must not be negative\n"
    get = ros2(ros_env, "param", "get", NODE, "gain")
    assert get.stdout == "Double value is: 2.5\n", get.stderr
