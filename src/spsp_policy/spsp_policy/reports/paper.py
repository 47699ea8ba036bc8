"""The paper's layout and printed values: Table 1's ten columns, Fig. 3's sizes, and which
policy files in a weights folder fill them.

Table 1 always has the paper's ten columns, so a missing policy shows as "not trained" instead
of a column silently disappearing: food n = 3, 6, 12, 18, 24 (S% / MER / MEL on the trained
size) and wolves n = 3, 6, 9, 12, 15 with m = n / 3 sheep and l = 2 obstacles (Score tested
with m - 1, m and m + 1 sheep; m - 1 = 0 has no prey, so n = 3 has two, as in the paper). Fig. 3
tests the food policies trained at n = 3, 6, 12, 18, 24 on n = 3, 6, 9, 12, 18, 24, 30 (the paper)
and 48 (issue 33: twice the largest trained size).
"""

from __future__ import annotations

import re
from dataclasses import dataclass
from pathlib import Path

from spsp_policy.networks import METHODS

PAPER_METHODS = ("transfer", "spsp")  # the paper's rows; shipped variants follow them
FOOD_SIZES = (3, 6, 12, 18, 24)  # Table 1's food columns, and Fig. 3's trained sizes
WOLVES_SIZES = (3, 6, 9, 12, 15)  # Table 1's wolves columns, with m = n / 3 sheep
FIG3_TESTED = (3, 6, 9, 12, 18, 24, 30, 48)
OBSTACLES = 2  # l in every wolves column of the paper
NOT_TRAINED = "not trained"

# Table 1 as printed in the paper (../shared/paper/spsp-paper.txt, section 4.2, "Table 1.
# Simulation test performance of our method and baseline method ..."; its en dashes are minus
# signs). Food: n -> (S%, MER, MEL). Wolves: n -> Score tested with m - 1, m, m + 1 sheep,
# m = n / 3 (n = 3: m = 1 and 2 only).
PAPER_TABLE1: dict[str, dict[str, dict[int, tuple[float, ...]]]] = {
    "food": {
        "transfer": {
            3: (97.6, -3.92, 14.01),
            6: (99.4, -2.01, 12.69),
            12: (98.6, -1.24, 13.65),
            18: (98.2, -0.92, 16.08),
            24: (97.2, -0.87, 18.99),
        },
        "spsp": {
            3: (99.2, -3.80, 13.62),
            6: (100.0, -1.91, 12.02),
            12: (100.0, -1.11, 12.51),
            18: (100.0, -0.72, 13.34),
            24: (99.4, -0.64, 15.58),
        },
    },
    "wolves": {
        "transfer": {
            3: (-0.067, -0.092),
            6: (-0.599, -0.520, -0.479),
            9: (-0.887, -0.752, -0.692),
            12: (-1.082, -0.967, -0.872),
            15: (-1.282, -1.158, -1.083),
        },
        "spsp": {
            3: (0.129, -0.010),
            6: (-0.287, -0.166, 0.018),
            9: (-0.464, -0.359, -0.252),
            12: (-0.523, -0.466, -0.397),
            15: (-0.775, -0.710, -0.641),
        },
    },
}

_POLICY_NAME = re.compile(r"^(?P<method>.+)-(?P<task>food|wolves)-(?P<n>\d+)(?P<m>-\d+)?$")


def parse_policy_name(stem: str) -> tuple[str, str, int] | None:
    """(method, task, learners) of a shipped file's name, <method>-food-<n> or
    <method>-wolves-<n>-<m>; None for a name of neither layout."""
    match = _POLICY_NAME.match(stem)
    if match is None or (match["task"] == "wolves") != bool(match["m"]):
        return None
    return match["method"], match["task"], int(match["n"])


@dataclass(frozen=True)
class Column:
    """One of Table 1's ten columns: the size a policy is trained on, and what it is tested on."""

    task: str  # "food" or "wolves"
    n: int

    @property
    def m(self) -> int:
        """Sheep the wolves are trained with (the paper: n / 3); 0 for food."""
        return self.n // 3 if self.task == "wolves" else 0

    def stem(self, method: str) -> str:
        """The policy file's name without its suffix."""
        if self.task == "food":
            return f"{method}-food-{self.n}"
        return f"{method}-wolves-{self.n}-{self.m}"

    @property
    def tested_sheep(self) -> tuple[int, ...]:
        """Wolves: the sheep counts of the generalization columns; food: none."""
        if self.task == "food":
            return ()
        return tuple(k for k in (self.m - 1, self.m, self.m + 1) if k >= 1)

    @property
    def header(self) -> str:
        if self.task == "food":
            return f"n = {self.n}"
        return f"n = {self.n}, l = {OBSTACLES} (m = {self.m})"

    @property
    def subheader(self) -> str:
        """What a cell holds, as the paper's second header row says it."""
        if self.task == "food":
            return "S%/MER/MEL"
        return "/".join(f"m = {k}" for k in self.tested_sheep)


TABLE1_COLUMNS = tuple(Column("food", n) for n in FOOD_SIZES) + tuple(
    Column("wolves", n) for n in WOLVES_SIZES
)


def find_methods(weights: Path) -> tuple[list[str], list[str]]:
    """The methods to show (the paper's, then the variants with a file in `weights`) and the
    policy files that fit no method (reported, not evaluated)."""
    variants, unknown = set(), []
    for path in sorted(weights.glob("*.safetensors")):
        parsed = parse_policy_name(path.stem)
        if parsed and parsed[0] in METHODS:
            variants.add(parsed[0])
        else:
            unknown.append(path.name)
    return list(PAPER_METHODS) + sorted(variants - set(PAPER_METHODS)), unknown
