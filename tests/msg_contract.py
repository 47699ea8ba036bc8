"""The frozen contract of spsp_msgs: every field's name and type, and every constant.

Changing a message means changing this file on purpose. Nodes, bags and tools of other people
depend on these names; a field may be added at the end, never renamed, retyped or dropped.
"""

FIELDS: dict[str, dict[str, str]] = {
    "RobotState": {
        "header": "std_msgs/Header",
        "id": "uint32",
        "role": "uint8",
        "alive": "boolean",
        "tick": "uint64",
        "position": "geometry_msgs/Point",
        "velocity": "geometry_msgs/Vector3",
        "radius": "float",
    },
    "RobotStateArray": {
        "header": "std_msgs/Header",
        "tick": "uint64",
        "states": "sequence<spsp_msgs/RobotState>",
        "episode": "uint32",
        "terminal": "boolean",
    },
    "SemanticVector": {
        "header": "std_msgs/Header",
        "sender_id": "uint32",
        "role": "uint8",
        "tick": "uint64",
        "sender_position": "geometry_msgs/Point",
        "h_o": "sequence<float>",
        "z_disentangled": "sequence<float>",
        "z_disentangled_logvar": "sequence<float>",
        "z_mixture": "sequence<float>",
        "round": "uint8",
    },
    "ForceCommand": {
        "header": "std_msgs/Header",
        "id": "uint32",
        "tick": "uint64",
        "force": "geometry_msgs/Vector3",
        "action": "int16",
    },
    "StaticEntity": {
        "id": "uint32",
        "kind": "uint8",
        "position": "geometry_msgs/Point",
        "radius": "float",
    },
    "StaticEntities": {
        "header": "std_msgs/Header",
        "episode": "uint32",
        "entities": "sequence<spsp_msgs/StaticEntity>",
    },
    "EpisodeStatus": {
        "header": "std_msgs/Header",
        "task": "string",
        "episode": "uint32",
        "step": "uint32",
        "done": "boolean",
        "success": "boolean",
        "step_reward": "float",
        "episode_reward": "double",
        "captures": "uint32",
        "agents_alive": "uint32",
    },
}

CONSTANTS: dict[str, dict[str, int]] = {
    "RobotState": {"ROLE_SHEEP": 0, "ROLE_WOLF": 1},
    "ForceCommand": {"ACTION_NONE": -1},
    "StaticEntity": {"KIND_FOOD": 0, "KIND_OBSTACLE": 1},
}

# .msg spelling of the generated type names above
MSG_TYPE_SPELLING = {"boolean": "bool", "float": "float32", "double": "float64"}
