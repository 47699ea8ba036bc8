"""Food and obstacle positions for a real arena, from a YAML file. No ROS.

Positions are metres in the pose source's frame (the frame the robots' PoseStamped use). An
entry either gives a fixed `position`, or names a `pose_topic` whose PoseStamped tracks a body
(a food marker or an obstacle carrying mocap markers):

    food:
      - {position: [0.40, -0.25]}
      - {pose_topic: /vrpn_mocap/food_1/pose}
    obstacles:
      - {position: [0.0, 0.0], radius: 0.2}    # radius in metres; default: the training size

`write_layout` writes the same format (the launcher uses it for fake-robot dry runs).
"""

from __future__ import annotations

import math
from dataclasses import dataclass
from pathlib import Path

import yaml

from spsp_sim import constants as C

KINDS = {"food": C.KIND_FOOD, "obstacles": C.KIND_OBSTACLE}
DEFAULT_RADIUS = {C.KIND_FOOD: C.FOOD_RADIUS, C.KIND_OBSTACLE: C.OBSTACLE_RADIUS}  # arena units


class LayoutError(ValueError):
    """A layout file that cannot be used, naming the file and the entry."""


@dataclass
class LayoutEntity:
    kind: int
    index: int  # within its kind
    radius_m: float
    position_m: tuple[float, float] | None = None  # None until a tracked body is seen
    pose_topic: str | None = None


def load_layout(path: str | Path, metres_per_unit: float) -> list[LayoutEntity]:
    path = Path(path)
    try:
        data = yaml.safe_load(path.read_text())
    except OSError as err:
        raise LayoutError(f"cannot read layout file {path}: {err.strerror}") from None
    except yaml.YAMLError as err:
        raise LayoutError(f"layout file {path} is not valid YAML: {err}") from None
    if not isinstance(data, dict) or not set(data) <= set(KINDS):
        raise LayoutError(f"{path}: expected a mapping with keys {sorted(KINDS)}, got {data!r}")
    entities = []
    for key, kind in KINDS.items():
        entries = data.get(key) or []
        if not isinstance(entries, list):
            raise LayoutError(f"{path}: {key} must be a list")
        for index, entry in enumerate(entries):
            where = f"{path}: {key}[{index}]"
            if not isinstance(entry, dict) or ("position" in entry) == ("pose_topic" in entry):
                raise LayoutError(f"{where}: give exactly one of position or pose_topic")
            radius = entry.get("radius", DEFAULT_RADIUS[kind] * metres_per_unit)
            if not isinstance(radius, int | float) or not math.isfinite(radius) or radius <= 0:
                raise LayoutError(f"{where}: radius must be a positive number, not {radius!r}")
            entity = LayoutEntity(kind, index, float(radius))
            if "position" in entry:
                pos = entry["position"]
                ok = isinstance(pos, list) and len(pos) == 2
                if not ok or not all(isinstance(v, int | float) and math.isfinite(v) for v in pos):
                    raise LayoutError(f"{where}: position must be [x, y] in metres, not {pos!r}")
                entity.position_m = (float(pos[0]), float(pos[1]))
            else:
                if not isinstance(entry["pose_topic"], str) or not entry["pose_topic"]:
                    raise LayoutError(f"{where}: pose_topic must be a topic name")
                entity.pose_topic = entry["pose_topic"]
            entities.append(entity)
    return entities


def write_layout(
    path: str | Path, food: list[tuple[float, float]], obstacles: list[tuple[float, float]]
) -> None:
    data = {
        "food": [{"position": [round(x, 6), round(y, 6)]} for x, y in food],
        "obstacles": [{"position": [round(x, 6), round(y, 6)]} for x, y in obstacles],
    }
    Path(path).write_text(yaml.safe_dump(data, sort_keys=False))
