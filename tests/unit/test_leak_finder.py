"""The ROS tests' leak finder (tests/process_leaks.py, which tests/conftest.py runs after each
test): it must see a process left running with a test's environment, else a leak would sit on
the next test's domain unnoticed."""

from __future__ import annotations

import os
import subprocess
import sys
import uuid

from process_leaks import processes_with


def test_a_child_with_the_entry_is_found_until_it_exits() -> None:
    entry = f"ROS_LOG_DIR=/tmp/leak-finder-{uuid.uuid4().hex}"
    name, value = entry.split("=", 1)
    env = dict(os.environ, **{name: value})
    child = subprocess.Popen(
        [sys.executable, "-c", "import time; time.sleep(30)"], env=env, start_new_session=True
    )
    try:
        found = processes_with(entry)
        assert list(found) == [child.pid] and "time.sleep(30)" in found[child.pid], found
        assert processes_with(f"{entry}-other") == {}
    finally:
        child.kill()
        child.wait()
    assert processes_with(entry) == {}
