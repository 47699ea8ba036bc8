"""Policy files: safetensors weights beside a JSON config. Loading executes no code.

`<name>.safetensors` holds the tensors; `<name>.json` records the architecture (NetworkConfig),
the task it was trained on and the training arguments. Loading checks the format, the method,
every tensor's name and shape, and refuses a mismatch with a message that says what is wrong.
"""

from __future__ import annotations

import json
import math
import stat
from pathlib import Path
from typing import Any

import torch
from safetensors import SafetensorError
from safetensors.torch import load_file, save_file

from spsp_policy.networks import NetworkConfig, SwarmPolicy, build_network
from spsp_sim.latency import LatencyConfig

FORMAT = "spsp-policy/1"


class PolicyFileError(ValueError):
    """A policy file that cannot be used, with the reason."""


def config_path(weights: Path) -> Path:
    return weights.with_suffix(".json")


def save_policy(weights: Path | str, net: SwarmPolicy, meta: dict[str, Any]) -> Path:
    """Write weights and config atomically (a crash never leaves half a file)."""
    weights = Path(weights)
    weights.parent.mkdir(parents=True, exist_ok=True)
    record = {"format": FORMAT, "network": net.config.to_dict(), **meta}
    tensors = {k: v.detach().cpu().contiguous() for k, v in net.state_dict().items()}
    tmp_weights = weights.with_name(weights.name + ".tmp")
    tmp_config = config_path(weights).with_name(config_path(weights).name + ".tmp")
    save_file(tensors, str(tmp_weights))
    tmp_config.write_text(json.dumps(record, indent=2, sort_keys=True) + "\n")
    # safetensors writes 0600: give the weights the umask's mode, as their JSON got, so that a
    # robot's node running as another user can read them
    tmp_weights.chmod(stat.S_IMODE(tmp_config.stat().st_mode))
    tmp_weights.replace(weights)
    tmp_config.replace(config_path(weights))
    return weights


def read_policy_config(weights: Path | str) -> dict[str, Any]:
    weights = Path(weights)
    path = config_path(weights)
    if not weights.is_file():
        raise PolicyFileError(f"{weights}: no such weights file")
    if not path.is_file():
        raise PolicyFileError(f"{weights}: its config {path.name} is missing beside it")
    try:
        record = json.loads(path.read_text())
    except (json.JSONDecodeError, UnicodeDecodeError) as err:
        raise PolicyFileError(f"{path}: not valid JSON ({err})") from err
    if not isinstance(record, dict) or record.get("format") != FORMAT:
        found = record.get("format") if isinstance(record, dict) else type(record).__name__
        raise PolicyFileError(f"{path}: format is {found!r}, expected {FORMAT!r}")
    return record


def load_policy(
    weights: Path | str, expect_method: str | None = None, expect_task: str | None = None
) -> tuple[SwarmPolicy, dict[str, Any]]:
    """The network of a policy file, in eval mode, and its config record."""
    weights = Path(weights)
    record = read_policy_config(weights)
    try:
        config = NetworkConfig(**record["network"])
        net = build_network(config)
    except (KeyError, TypeError, ValueError) as err:
        raise PolicyFileError(f"{config_path(weights)}: bad network config ({err})") from err
    if expect_method is not None and config.method != expect_method:
        raise PolicyFileError(f"{weights}: holds a {config.method} policy, not {expect_method}")
    task = record.get("task", {}).get("name")
    if expect_task is not None and task != expect_task:
        raise PolicyFileError(f"{weights}: trained on task {task!r}, not {expect_task!r}")
    try:
        tensors = load_file(str(weights))
    except (SafetensorError, OSError) as err:
        raise PolicyFileError(f"{weights}: not a readable safetensors file ({err})") from err
    expected = net.state_dict()
    missing, unexpected = expected.keys() - tensors.keys(), tensors.keys() - expected.keys()
    if missing or unexpected:
        raise PolicyFileError(
            f"{weights}: tensors do not fit a {config.method} network "
            f"(missing {sorted(missing)[:5]}, unexpected {sorted(unexpected)[:5]})"
        )
    for name, tensor in tensors.items():
        if tensor.shape != expected[name].shape:
            raise PolicyFileError(
                f"{weights}: {name} has shape {tuple(tensor.shape)}, the config implies "
                f"{tuple(expected[name].shape)}"
            )
        if not torch.isfinite(tensor).all():
            raise PolicyFileError(f"{weights}: {name} holds NaN or infinite values")
    net.load_state_dict(tensors)
    net.eval()
    return net, record


def trained_latency(record: dict[str, Any]) -> LatencyConfig:
    """The command delay, dropped links and pose noise a policy was trained with, from its
    record's training arguments; a file without them (trained before latency existed, or not
    by the trainer) was trained with none."""
    args = record.get("training", {}).get("args") or {}
    return LatencyConfig.from_record(args)


def finite_or_none(value: float) -> float | None:
    """JSON has no NaN: write None instead."""
    return value if math.isfinite(value) else None
