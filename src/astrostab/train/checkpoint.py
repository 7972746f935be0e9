"""Checkpoints: written atomically (temp file + fsync + rename), loaded without executing code."""

from __future__ import annotations

import os
import re
import tempfile
import warnings
from collections.abc import Callable
from pathlib import Path
from typing import BinaryIO

import torch

REQUIRED_KEYS = ("actor_state_dict", "critic_state_dict", "optimizer_state_dict", "iter", "env_state", "config")
"""What resuming a training run needs."""
POLICY_KEYS = ("actor_state_dict", "iter", "env_state", "config")
"""What evaluation, export and a shipped policy need (no critic, no optimizer)."""


class CheckpointError(ValueError):
    """A checkpoint file is missing, unreadable, unsafe or incomplete."""


def save_checkpoint(payload: dict, path: str | Path) -> Path:
    """Write `payload` to `path` so that no reader ever sees a partial file under the final name."""
    return atomic_write(path, lambda f: torch.save(payload, f))


def atomic_write(path: str | Path, write: Callable[[BinaryIO], object]) -> Path:
    """Call `write(file)` on a temp file beside `path`, fsync it and rename it to `path` (never a partial file)."""
    path = Path(path)
    path.parent.mkdir(parents=True, exist_ok=True)
    fd, tmp = tempfile.mkstemp(prefix=f".{path.name}.", suffix=".tmp", dir=path.parent)
    try:
        with os.fdopen(fd, "wb") as f:
            write(f)
            f.flush()
            os.fsync(f.fileno())
        os.replace(tmp, path)
    except BaseException:
        Path(tmp).unlink(missing_ok=True)
        raise
    return path


def load_checkpoint(path: str | Path, required: tuple[str, ...] = REQUIRED_KEYS) -> dict:
    """Load a checkpoint with `weights_only=True`; any problem is one CheckpointError naming the file."""
    path = Path(path)
    if not path.is_file():
        raise CheckpointError(f"checkpoint {path}: file does not exist")
    if path.stat().st_size == 0:
        raise CheckpointError(f"checkpoint {path}: file is empty")
    with open(path, "rb") as f:
        head = f.read(4)
    if head[:1] == b"\x80":
        raise CheckpointError(f"checkpoint {path}: raw pickle refused (loading it could run code); not a torch archive")
    if head != b"PK\x03\x04":
        raise CheckpointError(f"checkpoint {path}: not a torch checkpoint archive (unknown format)")
    try:
        payload = torch.load(path, map_location="cpu", weights_only=True)
    except Exception as e:  # truncated archive, or a pickle inside that asks for code
        raise CheckpointError(f"checkpoint {path}: {_describe_load_error(e)}") from None
    if not isinstance(payload, dict):
        raise CheckpointError(f"checkpoint {path}: expected a dict, found {type(payload).__name__}")
    missing = [k for k in required if k not in payload]
    if missing:
        raise CheckpointError(f"checkpoint {path}: missing key(s) {missing}")
    return payload


def _describe_load_error(e: Exception) -> str:
    text = str(e)
    if "central directory" in text or "zip archive" in text or "EOF" in text:
        return "truncated or corrupt archive"
    for line in text.splitlines():
        if "unsupported global" in line.lower() or "unsupported operand" in line.lower():  # torch 2.6+ wordings
            return f"refused: contents need code to load ({line.strip()[:120]})"
    return f"unreadable ({type(e).__name__})"


def slim_policy(src: str | Path, dst: str | Path) -> Path:
    """Write a policy-only copy of a checkpoint (actor, config, curriculum), a few MB, for shipping."""
    from astrostab.config import to_dict
    from astrostab.train.config import load_train_cfg

    payload = load_checkpoint(src, POLICY_KEYS)
    slim = {
        "actor_state_dict": payload["actor_state_dict"],
        "iter": payload["iter"],
        # in the current schema, keys added since the run started filled with their defaults
        "config": to_dict(load_train_cfg(payload["config"])),
        "env_state": {"curriculum": payload["env_state"]["curriculum"]},
        "infos": payload.get("infos", {}),
    }
    for key in ("teacher_table", "teacher_feedback"):  # a distilled student keeps the teacher it was taught by
        if key in payload:
            slim[key] = payload[key]
    return save_checkpoint(slim, dst)


def checkpoints_in(run_dir: str | Path) -> list[Path]:
    """model_<iter>.pt files of a run directory, oldest first."""
    found = []
    for p in Path(run_dir).glob("model_*.pt"):
        m = re.fullmatch(r"model_(\d+)\.pt", p.name)
        if m:
            found.append((int(m.group(1)), p))
    return [p for _, p in sorted(found)]


def remove_stale_temps(run_dir: str | Path) -> list[Path]:
    """Delete the temp files of saves that a killed process never finished (`.model_*.pt.*.tmp`).

    Only for a run directory no live process is saving into (train() calls it at start-up)."""
    globs = (".model_*.pt.*.tmp", ".teacher_table.npz.*.tmp")  # checkpoints; the teacher's table
    stale = [p for g in globs for p in Path(run_dir).glob(g) if p.is_file()]
    for p in stale:
        p.unlink(missing_ok=True)
    return stale


LATEST = "model_latest.pt"
"""Rolling checkpoint rewritten every iteration, so a crash costs at most one iteration."""


def latest_checkpoint(run_dir: str | Path) -> tuple[Path, dict]:
    """The newest checkpoint of a run that loads (rolling or numbered); invalid files are skipped with a warning."""
    found: list[tuple[int, Path, dict]] = []
    rolling = Path(run_dir) / LATEST
    candidates = ([rolling] if rolling.is_file() else []) + list(reversed(checkpoints_in(run_dir)))
    numbered_seen = False
    for path in candidates:
        if numbered_seen and path != rolling:
            break  # only the newest valid numbered file can beat the rolling one
        try:
            payload = load_checkpoint(path)
        except CheckpointError as e:
            warnings.warn(f"skipping invalid checkpoint: {e}", stacklevel=2)
            continue
        found.append((int(payload["iter"]), path, payload))
        numbered_seen = numbered_seen or path != rolling
    if not found:
        raise CheckpointError(f"run directory {run_dir}: no valid model_*.pt checkpoint")
    _, path, payload = max(found, key=lambda f: (f[0], f[1] != rolling))
    return path, payload
