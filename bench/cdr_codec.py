"""CDR codec: spsp_ros.cdr beside rclpy's (de)serialization, for what a policy node reads per tick.

Each tick a policy process receives one RobotStateArray (24 robots) and 23 SemanticVectors (h_o of
128 floats and three factor vectors of 8), and publishes one SemanticVector. The table gives
microseconds per call of rclpy (`deserialize_message` into message objects, `serialize_message`
of a filled message) and of `spsp_ros.cdr.Codec` (bytes to dicts and numpy arrays, and back),
with the codec's targets; the last row adds up one tick's messages of one policy process.

Every cell is the median of interleaved rounds (rclpy, codec, rclpy, ...), so that a load spike
on these shared 2-core machines hits both columns alike.

    python bench/cdr_codec.py [--seconds 0.2] [--rounds 7]
    python bench/cdr_codec.py --markdown docs/benchmarks.md   # also rewrite its section
"""

from __future__ import annotations

import argparse
import statistics
import time
from collections.abc import Callable

import numpy as np
import report
from rclpy.serialization import deserialize_message, serialize_message

from spsp_msgs.msg import RobotState, RobotStateArray, SemanticVector
from spsp_ros.cdr import Codec

ROBOTS, HIDDEN, FACTORS = 24, 128, 8
NEIGHBOURS = 23  # vectors a policy process receives per tick: every other robot's


def robot_state_array() -> RobotStateArray:
    rng = np.random.default_rng(0)
    msg = RobotStateArray(tick=1234, episode=5)
    msg.header.frame_id = "arena"
    msg.header.stamp.sec, msg.header.stamp.nanosec = 12, 500_000_000
    for i in range(ROBOTS):
        x, y, vx, vy = rng.uniform(-1, 1, 4)
        state = RobotState(id=i, role=i % 2, alive=True, tick=1234, radius=0.05)
        state.header = msg.header
        state.position.x, state.position.y = float(x), float(y)
        state.velocity.x, state.velocity.y = float(vx), float(vy)
        msg.states.append(state)
    return msg


def semantic_vector() -> SemanticVector:
    rng = np.random.default_rng(1)
    msg = SemanticVector(sender_id=3, role=1, tick=1234)
    msg.header.frame_id = "arena"
    msg.sender_position.x, msg.sender_position.y = 0.25, -0.5
    msg.h_o = rng.standard_normal(HIDDEN).astype(np.float32)
    msg.z_disentangled = rng.standard_normal(FACTORS).astype(np.float32)
    msg.z_disentangled_logvar = rng.standard_normal(FACTORS).astype(np.float32)
    msg.z_mixture = rng.standard_normal(FACTORS).astype(np.float32)
    return msg


def us_per_call(fn: Callable[[], object], seconds: float) -> float:
    """Microseconds per call, over batches of calls for about `seconds`."""
    calls, batch, start = 0, 16, time.perf_counter()
    while (elapsed := time.perf_counter() - start) < seconds:
        for _ in range(batch):
            fn()
        calls += batch
    return elapsed / calls * 1e6


def interleaved(fns: dict[str, Callable[[], object]], seconds: float, rounds: int) -> dict:
    samples: dict[str, list[float]] = {name: [] for name in fns}
    for fn in fns.values():
        fn()  # warm: the codec is built, caches filled
    for _ in range(rounds):
        for name, fn in fns.items():
            samples[name].append(us_per_call(fn, seconds))
    return {name: statistics.median(values) for name, values in samples.items()}


def measure(args: argparse.Namespace) -> None:
    states, vector = robot_state_array(), semantic_vector()
    states_bytes, vector_bytes = serialize_message(states), serialize_message(vector)
    states_codec, vector_codec = Codec(RobotStateArray), Codec(SemanticVector)
    vector_values = vector_codec.decode(vector_bytes)
    assert np.array_equal(vector_values["h_o"], vector.h_o)
    assert len(states_codec.decode(states_bytes)["states"]) == ROBOTS

    rows = [
        (
            f"RobotStateArray, {ROBOTS} robots",
            "decode",
            lambda: deserialize_message(states_bytes, RobotStateArray),
            lambda: states_codec.decode(states_bytes),
            60.0,
        ),
        (
            f"SemanticVector, {HIDDEN} + 3 x {FACTORS} floats",
            "decode",
            lambda: deserialize_message(vector_bytes, SemanticVector),
            lambda: vector_codec.decode(vector_bytes),
            6.0,
        ),
        (
            f"SemanticVector, {HIDDEN} + 3 x {FACTORS} floats",
            "encode",
            lambda: serialize_message(vector),
            lambda: vector_codec.encode(vector_values),
            6.0,
        ),
    ]
    print(
        f"microseconds per call, median of {args.rounds} interleaved rounds of {args.seconds} s; "
        f"{len(states_bytes)} and {len(vector_bytes)} bytes serialized\n"
    )
    print("| message | operation | rclpy (us) | codec (us) | speed-up | target (codec) |")
    print("|---|---|---|---|---|---|")
    measured = []
    for message, operation, rclpy_fn, codec_fn, target in rows:
        got = interleaved({"rclpy": rclpy_fn, "codec": codec_fn}, args.seconds, args.rounds)
        measured.append(got)
        mark = "met" if got["codec"] <= target else "MISSED"
        print(
            f"| {message} | {operation} | {got['rclpy']:.1f} | {got['codec']:.1f} | "
            f"{got['rclpy'] / got['codec']:.1f}x | <= {target:.0f} ({mark}) |",
            flush=True,
        )
    tick = {
        side: measured[0][side] + NEIGHBOURS * measured[1][side] + measured[2][side]
        for side in ("rclpy", "codec")
    }
    what = f"one tick of one policy process: 1 + {NEIGHBOURS} decodes, 1 encode (sum of the rows)"
    print(
        f"| {what} | all | {tick['rclpy']:.0f} | {tick['codec']:.0f} | "
        f"{tick['rclpy'] / tick['codec']:.1f}x | |"
    )


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--seconds", type=float, default=0.2, help="timed seconds per round")
    parser.add_argument("--rounds", type=int, default=7, help="interleaved rounds per row")
    report.add_markdown_option(parser)
    args = parser.parse_args()
    run = report.Run("cdr_codec", threads="not used (the codec is Python, struct and numpy)")
    with run.capture():
        measure(args)
    run.write(args.markdown)


if __name__ == "__main__":
    main()
