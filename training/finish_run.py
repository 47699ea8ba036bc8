"""Keep what a finished (or abandoned) run teaches, drop what only resuming it needs.

    python training/finish_run.py training/runs/NAME [...]

Writes the checkpoint's per-update history to `history.json` (the losses, training success,
episode reward of every update: what the TensorBoard files, which git ignores, also hold) and
the latest policy as a snapshot of its update, then deletes `checkpoint.pt` (the optimizer's
state, megabytes that git would keep for ever). The run can then no longer be resumed; it can
be the `--init-from` of another.
"""

from __future__ import annotations

import json
import shutil
import sys
from pathlib import Path

import torch

from spsp_policy.ppo.args import CHECKPOINT, POLICY, SNAPSHOTS, snapshot_name


def finish(run: Path) -> str:
    checkpoint, policy = run / CHECKPOINT, run / POLICY
    if not checkpoint.is_file():
        raise SystemExit(f"error: {checkpoint}: no checkpoint (finished already?)")
    saved = torch.load(checkpoint, map_location="cpu", weights_only=True)
    rows = json.loads(saved["history"])  # a JSON string, as checkpoint_state writes it
    if len(rows) != saved["update"]:
        raise SystemExit(
            f"error: {checkpoint}: {len(rows)} history rows for update {saved['update']}"
        )
    record = json.loads(policy.with_suffix(".json").read_text())
    if record["training"]["updates"] != saved["update"]:
        raise SystemExit(f"error: {policy.with_suffix('.json')} is not the checkpoint's update")
    # checked first, then written: a refusal leaves the run as it was
    (run / "history.json").write_text(json.dumps(rows, indent=0) + "\n")
    snapshot = run / SNAPSHOTS / snapshot_name(saved["update"])
    snapshot.parent.mkdir(exist_ok=True)
    for suffix in (".safetensors", ".json"):
        shutil.copyfile(policy.with_suffix(suffix), snapshot.with_suffix(suffix))
    checkpoint.unlink()
    return f"{run}: {len(rows)} updates in history.json, {snapshot.stem} kept, checkpoint dropped"


if __name__ == "__main__":
    if len(sys.argv) < 2:
        raise SystemExit(__doc__)
    for arg in sys.argv[1:]:
        print(finish(Path(arg)))
