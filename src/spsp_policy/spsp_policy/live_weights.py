"""A robot's policy file, replaceable while it runs, without ROS: what a `weights` parameter does.

A file offered at run time (`LiveWeights.check`) is loaded and checked at once, with the start-up
checks (readable, a valid policy file) and one more: the task of the running policy, so the
robots' role and the swarm they fit stay the same. A file that fails is refused with the
reason (`Refusal`), and the running policy goes on untouched. One that passes is held until
the caller says it was set (`accept`: rclpy's post-set callback), then waits (`take`) for the
next tick start: a tick's rounds never mix two networks.

The policy node and the policy container (`spsp_policy.nodes`) wire it to their `weights`
parameter and log the lines it returns; tests call it directly.
"""

from __future__ import annotations

from collections.abc import Callable, Iterable
from dataclasses import dataclass

from spsp_policy.networks import SwarmPolicy
from spsp_policy.policy_io import PolicyFileError, load_policy
from spsp_sim import constants as C

ROLES = {"sheep": C.ROLE_SHEEP, "wolf": C.ROLE_WOLF}
ROLE_NAMES = {C.ROLE_SHEEP: "sheep", C.ROLE_WOLF: "wolf"}


def task_of(record: dict) -> str | None:
    """The name of the task a policy file's record says it learned."""
    return record.get("task", {}).get("name")


def learner_role(record: dict, role: str) -> int:
    """The role the weights drive: `role` (a `role` parameter), or the one of the task they
    learned when it is empty."""
    task = task_of(record)
    role = role or ("wolf" if task == "wolves" else "sheep")
    if role not in ROLES:
        raise ValueError(f"role must be one of {sorted(ROLES)}, not {role!r}")
    return ROLES[role]


@dataclass
class PolicySwap:
    """A policy file loaded and checked, to replace the running policy at the next tick."""

    path: str
    net: SwarmPolicy
    record: dict
    line: str = ""  # what the swap changes, for the log


@dataclass
class Refusal:
    """A file that cannot replace the running policy: `reason` answers the parameter call,
    `warning` is the line to log."""

    reason: str
    warning: str


class LiveWeights:
    """The running policy file of a node and the one waiting to replace it."""

    def __init__(
        self,
        path: str,
        net: SwarmPolicy,
        record: dict,
        role: str,
        in_progress: Callable[[], int | None],
        prepare: Callable[[SwarmPolicy], None] = lambda net: None,
    ) -> None:
        """`path`, `net`, `record`: the policy loaded at start; `role`: the `role` parameter;
        `in_progress()`: the tick whose rounds the node is in, if any (for the log);
        `prepare(net)`: readies a new file's network once it passed the checks (its first tick
        then costs what any tick does)."""
        self.role, self.in_progress, self.prepare = role, in_progress, prepare
        self.path, self.net, self.task = path, net, task_of(record)
        self.learner_role = learner_role(record, role)
        self.checked: PolicySwap | None = None  # passed the checks, not yet set by rclpy
        self.pending: PolicySwap | None = None  # set: swapped in at the next tick start

    def running(self) -> str:
        return f"{self.net.config.method} from {self.path}"

    def load(self, path: str) -> PolicySwap:
        """`path`'s policy if it can replace the running one; PolicyFileError says why not."""
        if not path:
            raise PolicyFileError("weights is empty: give a .safetensors policy")
        net, record = load_policy(path)
        task = task_of(record)
        if task != self.task or learner_role(record, self.role) != self.learner_role:
            raise PolicyFileError(
                f"{path} was trained on the {task} task; this node runs a {self.task} policy "
                f"for {ROLE_NAMES[self.learner_role]} robots"
            )
        return PolicySwap(path, net, record)

    def check(self, value: object) -> Refusal | None:
        """A new value of `weights` (the parameter's validation): its file is loaded and
        checked now, and held for `accept`; None if it passed, else why not. The call blocks
        the caller while the file loads (10-20 ms for the shipped files) and `prepare` runs
        (a policy node traces the encoder: 0.1-0.3 s)."""
        self.checked = None
        try:
            swap = self.load(str(value))
            self.prepare(swap.net)
            self.checked = swap
        except Exception as err:  # a robot refuses a file it cannot run, whatever the cause
            if isinstance(err, PolicyFileError):
                reason = str(err)
            else:
                reason = f"{value}: cannot be loaded ({type(err).__name__}: {err})"
            return Refusal(reason, f"weights {value} refused: {reason}; {self.running()} runs on")
        return None

    def accept(self, values: Iterable[object]) -> str | None:
        """The parameter was set to `values` (every `weights` of one set call): if the checked
        file is among them it waits for the next tick start (a newer one set before then
        replaces it); the line to log, or None."""
        swap = self.checked
        if swap is None or swap.path not in values:
            return None
        self.pending, self.checked = swap, None
        tick = self.in_progress()
        return (
            f"weights {swap.path} accepted ({swap.net.config.method}): it runs from the next "
            f"tick, in place of {self.running()}"
            + (f" (which finishes tick {tick} first)" if tick is not None else "")
        )

    def take(self) -> PolicySwap | None:
        """The accepted policy to swap in now (at a tick start), or None; from now on it is the
        running one."""
        swap, self.pending = self.pending, None
        if swap is None:
            return None
        old, new = self.net, swap.net
        swap.line = f"now running {new.config.method} from {swap.path} (was {self.running()})"
        old_shape = (old.config.hidden, old.interaction_rounds)
        if old_shape != (new.config.hidden, new.interaction_rounds):
            swap.line += (
                f"; it exchanges {new.config.hidden} values in {new.interaction_rounds} rounds, "
                f"the old one {old.config.hidden} in {old.interaction_rounds}: robots still on "
                "the old policy and this one cannot use each other's vectors until every "
                "robot is set"
            )
        self.path, self.net = swap.path, new
        return swap
