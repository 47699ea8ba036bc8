"""Build the native libraries for this machine now: `python -m spsp_policy.prebuild`.

`tools/bootstrap.sh` runs it after the colcon build, so that no process compiles C code in the
middle of a run: a policy node that did so inside its first forward pass answered its first tick
20 s late, after the sim had dropped it. Prints the file of each library it built or found, one a
line (the bootstrap checks that they still exist before it skips this step); a library that
cannot be built gets one warning line, and its users run their plain PyTorch / scipy forms.
"""

from __future__ import annotations

import sys
import time
import warnings
from collections.abc import Callable

from spsp_policy import fused
from spsp_sim import assignment


def build(name: str, load: Callable[[], object]) -> str | None:
    """The library's file (built if needed), or None after one warning line on stderr."""
    started = time.monotonic()
    with warnings.catch_warnings(record=True) as caught:
        warnings.simplefilter("always")
        lib = load()
    for warning in caught:
        print(f"prebuild: {name}: {warning.message}", file=sys.stderr)
    if lib is None:
        return None
    print(f"prebuild: {name} ready in {time.monotonic() - started:.1f} s", file=sys.stderr)
    return lib._name


def main() -> None:
    for name, load in (("assignment", assignment.library), ("fused", fused.library)):
        path = build(name, load)
        if path is not None:
            print(path)


if __name__ == "__main__":
    main()
