"""`ros2 daemon`: one long-lived participant per domain that keeps the graph for the verbs.

A verb's own node must first discover the graph, which takes seconds here (`graph.py`); the
daemon has been discovering all along, as ros2cli's has. One daemon serves each ROS_DOMAIN_ID
and discovery setting (`key`), over a Unix socket in a directory only this user can enter
(0700; the socket 0600, and each connection's peer uid is checked). It answers the rclpy Node
graph queries the verbs ask (`GRAPH_METHODS`), when it started and when its graph last changed
(so a verb can tell a settled graph from one still arriving), and service calls made through its
node (`call`: `ros2 param` then needs no discovery of its own; ros2cli makes those from a
fresh node). It exits after `--timeout` seconds without a request (ros2cli's: 2 h), on
`ros2 daemon stop`, SIGINT or SIGTERM.

Liveness is a lock: a daemon holds an exclusive `flock` on `<socket>.lock` for its whole life
and only then (re)binds the socket, so two verbs that spawn one at the same moment get one
daemon, and a socket left by a killed daemon is replaced, never trusted: a verb that cannot
connect uses its own node, and spawns a daemon for the next one (as ros2cli does).

    python -m ros2lite.daemon [--timeout S]    # what `ros2 daemon start` spawns
"""

from __future__ import annotations

import argparse
import base64
import contextlib
import fcntl
import hashlib
import json
import os
import signal
import socket
import struct
import subprocess
import sys
import threading
import time
from collections.abc import Callable, Iterator, Mapping
from functools import partial
from pathlib import Path
from typing import Any

IDLE_TIMEOUT_S = 2 * 60 * 60  # ros2cli's daemon's
GRAPH_POLL_S = 0.1  # how often the daemon looks for a changed graph
CONNECT_TIMEOUT_S = 2.0  # a live daemon answers within this, even on a loaded machine
START_TIMEOUT_S = 10.0  # `ros2 daemon start` / `stop` wait this long, as ros2cli's
ENVIRONMENT = (  # what decides which graph a participant sees
    "ROS_DOMAIN_ID",
    "ROS_AUTOMATIC_DISCOVERY_RANGE",
    "ROS_STATIC_PEERS",
    "ROS_LOCALHOST_ONLY",
    "RMW_IMPLEMENTATION",
    "FASTRTPS_DEFAULT_PROFILES_FILE",
    "FASTDDS_DEFAULT_PROFILES_FILE",
    "ROS_SECURITY_ENCLAVE_OVERRIDE",
)
# the rclpy Node queries served, by name (upstream's daemon serves the same set)
GRAPH_METHODS = (
    "get_node_names_and_namespaces",
    "get_node_names_and_namespaces_with_enclaves",
    "get_topic_names_and_types",
    "get_service_names_and_types",
    "get_publisher_names_and_types_by_node",
    "get_subscriber_names_and_types_by_node",
    "get_service_names_and_types_by_node",
    "get_client_names_and_types_by_node",
    "get_publishers_info_by_topic",
    "get_subscriptions_info_by_topic",
    "count_publishers",
    "count_subscribers",
    "count_clients",
    "count_services",
)
ACTION_METHODS = (  # rclpy.action's functions of a node
    "get_action_names_and_types",
    "get_action_server_names_and_types_by_node",
    "get_action_client_names_and_types_by_node",
)


def node_queries(node: Any) -> dict[str, Callable[..., Any]]:
    """The queries served (GRAPH_METHODS, ACTION_METHODS), as callables of `node`: what the
    daemon answers with, and what a verb's own node answers with (`graph.Direct`)."""
    import rclpy.action

    queries = {m: getattr(node, m) for m in GRAPH_METHODS}
    queries.update({m: partial(getattr(rclpy.action, m), node) for m in ACTION_METHODS})
    return queries


class DaemonError(RuntimeError):
    """The daemon's answer to a query that failed there (the error's type and text)."""

    def __init__(self, kind: str, message: str) -> None:
        super().__init__(message)
        self.kind = kind


# --- where ---------------------------------------------------------------------------------


def key(env: Mapping[str, str] | None = None) -> str:
    """Which daemon: the domain, the discovery range and a digest of the rest of ENVIRONMENT."""
    env = os.environ if env is None else env
    domain = env.get("ROS_DOMAIN_ID", "") or "0"
    reach = env.get("ROS_AUTOMATIC_DISCOVERY_RANGE", "") or "default"
    rest = json.dumps([env.get(k, "") for k in ENVIRONMENT[2:]])
    return f"{domain}-{reach.lower()}-{hashlib.sha256(rest.encode()).hexdigest()[:10]}"


def runtime_dir(env: Mapping[str, str] | None = None) -> Path:
    """This user's directory of daemon sockets, made 0700; refused when others can enter it."""
    env = os.environ if env is None else env
    base = env.get("XDG_RUNTIME_DIR")
    uid = os.getuid()
    path = Path(base) / "ros2lite" if base else Path("/tmp") / f"ros2lite-{uid}"
    try:
        path.mkdir(mode=0o700, parents=True, exist_ok=True)
        st = path.lstat()
    except OSError as e:
        raise RuntimeError(f"no directory for the ros2 daemon's socket: {e}") from None
    if not path.is_dir() or path.is_symlink() or st.st_uid != uid or st.st_mode & 0o077:
        raise RuntimeError(
            f"{path} must be a directory of this user's with mode 0700 (it holds the ros2 "
            "daemon's socket): remove it, or set XDG_RUNTIME_DIR"
        )
    return path


def socket_path(env: Mapping[str, str] | None = None) -> Path:
    return runtime_dir(env) / f"daemon-{key(env)}.sock"


# --- the wire: one JSON line per request and per answer ------------------------------------


def encode_value(value: Any) -> Any:
    """A graph answer as JSON: tuples as lists, endpoint infos and QoS as dicts."""
    from rclpy.duration import Duration
    from rclpy.qos import QoSProfile
    from rclpy.topic_endpoint_info import TopicEndpointInfo
    from rclpy.type_hash import TypeHash

    if isinstance(value, TopicEndpointInfo):
        return {
            "__endpoint__": {
                "node_name": value.node_name,
                "node_namespace": value.node_namespace,
                "topic_type": value.topic_type,
                "topic_type_hash": encode_value(value.topic_type_hash),
                "endpoint_type": int(value.endpoint_type),
                "endpoint_gid": list(value.endpoint_gid),
                "qos_profile": encode_value(value.qos_profile),
            }
        }
    if isinstance(value, TypeHash):
        return {"version": value.version, "value": base64.b64encode(value.value).decode()}
    if isinstance(value, QoSProfile):
        return {
            "history": int(value.history),
            "depth": value.depth,
            "reliability": int(value.reliability),
            "durability": int(value.durability),
            "lifespan": value.lifespan.nanoseconds,
            "deadline": value.deadline.nanoseconds,
            "liveliness": int(value.liveliness),
            "liveliness_lease_duration": value.liveliness_lease_duration.nanoseconds,
            "avoid_ros_namespace_conventions": value.avoid_ros_namespace_conventions,
        }
    if isinstance(value, Duration):
        return value.nanoseconds
    if isinstance(value, list | tuple):
        return [encode_value(v) for v in value]
    return value


def decode_value(value: Any) -> Any:
    """`encode_value` undone: endpoint infos come back as rclpy's own objects."""
    if isinstance(value, list):
        return [decode_value(v) for v in value]
    if isinstance(value, dict) and "__endpoint__" in value:
        from rclpy.duration import Duration
        from rclpy.qos import QoSProfile
        from rclpy.topic_endpoint_info import TopicEndpointInfo
        from rclpy.type_hash import TypeHash

        e = dict(value["__endpoint__"])
        h = e["topic_type_hash"]
        e["topic_type_hash"] = TypeHash(h["version"], base64.b64decode(h["value"]))
        q = dict(e["qos_profile"])
        for name in ("lifespan", "deadline", "liveliness_lease_duration"):
            q[name] = Duration(nanoseconds=q[name])
        e["qos_profile"] = QoSProfile(**q)
        return TopicEndpointInfo(**e)
    return value


def _send(sock: socket.socket, message: dict) -> None:
    sock.sendall(json.dumps(message).encode() + b"\n")


def _lines(sock: socket.socket) -> Iterator[dict]:
    """The JSON messages of a connection, until it closes."""
    buffered = b""
    while True:
        while b"\n" in buffered:
            line, buffered = buffered.split(b"\n", 1)
            yield json.loads(line)
        chunk = sock.recv(1 << 16)
        if not chunk:
            return
        buffered += chunk


# --- the client ----------------------------------------------------------------------------


class DaemonClient:
    """A connection to the daemon; `graph_method(name)` calls like the rclpy Node's."""

    def __init__(self, sock: socket.socket) -> None:
        self.sock = sock
        self.answers = _lines(sock)

    def request(self, method: str, *args: Any, timeout: float | None = None) -> Any:
        self.sock.settimeout(timeout)
        _send(self.sock, {"method": method, "args": list(args)})
        try:
            answer = next(self.answers)
        except StopIteration:
            raise RuntimeError("the ros2 daemon closed the connection") from None
        if "error" in answer:
            raise DaemonError(answer["kind"], answer["error"])
        return decode_value(answer["result"])

    def status(self) -> dict[str, Any]:
        """pid, key, `started` and `changed` (CLOCK_MONOTONIC, the same in every process),
        requests served."""
        return self.request("status", timeout=CONNECT_TIMEOUT_S)

    def call(
        self, service: str, srv_type: Any, request: Any, timeout: float
    ) -> Any:  # a response message
        """`request` to `service` through the daemon's node: the response, or RuntimeError
        (the service did not show up within `timeout`, or did not answer)."""
        from rclpy.serialization import deserialize_message, serialize_message

        name = f"{srv_type.__module__.split('.')[0]}/srv/{srv_type.__name__}"
        data = base64.b64encode(serialize_message(request)).decode()
        answer = self.request("call", service, name, data, timeout)
        return deserialize_message(base64.b64decode(answer), srv_type.Response)

    def close(self) -> None:
        self.sock.close()


def connect(env: Mapping[str, str] | None = None) -> DaemonClient | None:
    """The running daemon of this environment, or None (not running, or not answering)."""
    try:
        path = socket_path(env)
    except (OSError, RuntimeError):
        return None
    sock = socket.socket(socket.AF_UNIX, socket.SOCK_STREAM)
    sock.settimeout(CONNECT_TIMEOUT_S)
    try:
        sock.connect(str(path))
        client = DaemonClient(sock)
        if client.status().get("key") == key(env):
            return client
    except (OSError, ValueError, RuntimeError, StopIteration):
        pass
    sock.close()
    return None


def is_running(env: Mapping[str, str] | None = None) -> bool:
    client = connect(env)
    if client is None:
        return False
    client.close()
    return True


def spawn(env: Mapping[str, str] | None = None, timeout: float | None = None) -> bool:
    """Start a daemon in its own session (it outlives the verb); False if one is running.
    With `timeout`, wait that long for it to answer (RuntimeError if it does not)."""
    env = dict(os.environ if env is None else env)
    socket_path(env)  # its directory's errors first, in words
    if is_running(env):
        return False
    idle = env.get("ROS2LITE_DAEMON_TIMEOUT", str(IDLE_TIMEOUT_S))
    package_root = str(Path(__file__).resolve().parents[1])
    env["PYTHONPATH"] = os.pathsep.join(p for p in (package_root, env.get("PYTHONPATH")) if p)
    child = subprocess.Popen(
        [sys.executable, "-m", "ros2lite.daemon", "--timeout", idle],
        env=env,
        stdin=subprocess.DEVNULL,
        stdout=subprocess.DEVNULL,
        stderr=subprocess.DEVNULL,
        start_new_session=True,  # not the verb's Ctrl-C, not its terminal
        close_fds=True,
    )
    if timeout is not None:
        deadline = time.monotonic() + timeout
        while not is_running(env):
            if child.poll() not in (None, 1):  # 1: another one holds the lock, and serves
                raise RuntimeError(f"the ros2 daemon exited with {child.returncode}")
            if time.monotonic() > deadline:
                raise RuntimeError(f"the ros2 daemon did not start within {timeout:g} s")
            time.sleep(0.05)
    return True


def shutdown(env: Mapping[str, str] | None = None, timeout: float = START_TIMEOUT_S) -> bool:
    """Stop the running daemon and wait until it has gone; False if none was running."""
    client = connect(env)
    if client is None:
        return False
    with contextlib.suppress(OSError, RuntimeError):
        client.request("shutdown", timeout=CONNECT_TIMEOUT_S)
    client.close()
    lock = socket_path(env).with_suffix(".lock")
    deadline = time.monotonic() + timeout
    while time.monotonic() < deadline:
        with open(lock, "a") as f:
            try:
                fcntl.flock(f, fcntl.LOCK_EX | fcntl.LOCK_NB)
                return True  # the daemon's lock is free: it has exited
            except BlockingIOError:
                pass
        time.sleep(0.05)
    raise RuntimeError(f"the ros2 daemon did not stop within {timeout:g} s")


# --- the daemon ----------------------------------------------------------------------------


class Daemon:
    """The daemon's node, its graph's change times and the requests it serves."""

    def __init__(self, node: Any, idle_timeout: float) -> None:
        self.node = node
        self.idle_timeout = idle_timeout
        self.started = self.changed = self.last_request = time.monotonic()
        self.requests = 0
        self.stopping = threading.Event()
        self.clients: dict[tuple[str, str], Any] = {}
        self.clients_lock = threading.Lock()
        self.methods = node_queries(node)
        self.snapshot = self.graph()

    def graph(self) -> tuple:
        from .graph import shown_graph

        return shown_graph(self.node)

    def watch(self) -> None:
        """Note when the graph changes; stop when idle."""
        now = time.monotonic()
        current = self.graph()
        if current != self.snapshot:
            self.snapshot, self.changed = current, now
        if now - self.last_request > self.idle_timeout:
            self.stopping.set()

    def answer(self, method: str, args: list[Any]) -> Any:
        self.last_request = time.monotonic()
        self.requests += 1
        if method == "status":
            return {
                "pid": os.getpid(),
                "key": key(),
                "started": self.started,
                "changed": self.changed,
                "requests": self.requests,
            }
        if method == "shutdown":
            self.stopping.set()
            return True
        if method == "call":
            return self.call(*args)
        if method not in self.methods:
            raise ValueError(f"unknown method '{method}'")
        return encode_value(self.methods[method](*args))

    def call(self, service: str, srv_type: str, data: str, timeout: float) -> str:
        import importlib

        from rclpy.serialization import deserialize_message, serialize_message

        package, kind, name = srv_type.split("/")
        srv = getattr(importlib.import_module(f"{package}.{kind}"), name)
        with self.clients_lock:
            client = self.clients.get((service, srv_type))
            if client is None:
                client = self.clients[service, srv_type] = self.node.create_client(srv, service)
        if not client.wait_for_service(timeout_sec=timeout):
            raise LookupError(f"service {service} did not show up within {timeout:g} s")
        done = threading.Event()
        future = client.call_async(deserialize_message(base64.b64decode(data), srv.Request))
        future.add_done_callback(lambda _: done.set())
        if not done.wait(timeout if timeout >= 0 else None):
            future.cancel()
            raise TimeoutError(f"service {service} did not answer within {timeout:g} s")
        if future.exception() is not None:
            raise RuntimeError(str(future.exception()))
        return base64.b64encode(serialize_message(future.result())).decode()

    def serve_connection(self, conn: socket.socket) -> None:
        with conn:
            creds = conn.getsockopt(socket.SOL_SOCKET, socket.SO_PEERCRED, struct.calcsize("3i"))
            _pid, uid, _gid = struct.unpack("3i", creds)
            if uid != os.getuid():
                return  # the directory is 0700 already: this would be a mistake, not a use
            try:
                for message in _lines(conn):
                    try:
                        result = {"result": self.answer(message["method"], message["args"])}
                    except Exception as e:  # the verb gets it, the daemon serves on
                        result = {"error": str(e), "kind": type(e).__name__}
                    _send(conn, result)
            except (OSError, ValueError):
                return  # a verb that left mid-request, or garbage: that connection only


def serve(idle_timeout: float) -> int:
    """Run the daemon of this environment until idle, stopped or signalled; 0, or 1 when
    another daemon holds the lock (it serves instead)."""
    path = socket_path()
    lock = open(path.with_suffix(".lock"), "a")  # noqa: SIM115 (held for the daemon's life)
    try:
        fcntl.flock(lock, fcntl.LOCK_EX | fcntl.LOCK_NB)
    except BlockingIOError:
        return 1
    import rclpy
    from rclpy.executors import SingleThreadedExecutor
    from rclpy.signals import SignalHandlerOptions

    rclpy.init(signal_handler_options=SignalHandlerOptions.NO)
    domain = os.environ.get("ROS_DOMAIN_ID", "0") or "0"
    node = rclpy.create_node(
        f"_ros2cli_daemon_{domain}_{os.getpid()}",
        start_parameter_services=False,  # as ros2cli's daemon node (its /rosout stays)
    )
    daemon = Daemon(node, idle_timeout)
    for signum in (signal.SIGINT, signal.SIGTERM):
        signal.signal(signum, lambda *_: daemon.stopping.set())
    executor = SingleThreadedExecutor()
    executor.add_node(node)
    spinner = threading.Thread(target=executor.spin, daemon=True)
    spinner.start()
    server = socket.socket(socket.AF_UNIX, socket.SOCK_STREAM)
    with contextlib.suppress(FileNotFoundError):
        path.unlink()  # a dead daemon's: this process holds the lock
    old_umask = os.umask(0o177)
    try:
        server.bind(str(path))
    finally:
        os.umask(old_umask)
    server.listen(16)
    server.settimeout(GRAPH_POLL_S)
    try:
        while not daemon.stopping.is_set():
            try:
                conn, _ = server.accept()
            except TimeoutError:
                daemon.watch()
                continue
            conn.settimeout(None)
            threading.Thread(target=daemon.serve_connection, args=(conn,), daemon=True).start()
            daemon.watch()
    finally:
        with contextlib.suppress(FileNotFoundError):
            path.unlink()
        server.close()
        executor.shutdown(timeout_sec=1.0)
        node.destroy_node()
        rclpy.try_shutdown()
        lock.close()
    return 0


# --- `ros2 daemon` -------------------------------------------------------------------------


def _start(_args: argparse.Namespace) -> int:
    started = spawn(timeout=START_TIMEOUT_S)
    print("The daemon has been started" if started else "The daemon is already running")
    return 0


def _stop(_args: argparse.Namespace) -> int:
    print("The daemon has been stopped" if shutdown() else "The daemon is not running")
    return 0


def _status(_args: argparse.Namespace) -> int:
    print("The daemon is running" if is_running() else "The daemon is not running")
    return 0


def add_parser(subparsers: Any) -> None:
    """`ros2 daemon` and its verbs, with ros2cli's texts."""
    from .command import add_command

    _, verbs = add_command(subparsers, "daemon", "Various daemon related sub-commands")
    p = verbs.add_parser("start", help="Start the daemon if it isn't running")
    p.add_argument("--debug", "-d", action="store_true", help="Print debug messages")
    p.set_defaults(handler=_start)
    p = verbs.add_parser("status", help="Output the status of the daemon")
    p.set_defaults(handler=_status)
    p = verbs.add_parser("stop", help="Stop the daemon if it is running")
    p.set_defaults(handler=_stop)


def main(argv: list[str] | None = None) -> int:
    parser = argparse.ArgumentParser(prog="ros2lite.daemon", description=__doc__.splitlines()[0])
    parser.add_argument(
        "--timeout",
        type=float,
        default=IDLE_TIMEOUT_S,
        help="exit after this many seconds without a request (default %(default)s)",
    )
    args = parser.parse_args(argv)
    return serve(args.timeout)


if __name__ == "__main__":
    sys.exit(main())
