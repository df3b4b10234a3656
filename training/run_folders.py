"""Where a training run keeps each stage, shared by train.py and export.py."""

from __future__ import annotations

import json
from pathlib import Path


def stage_dir(name: str, run: Path, parents: Path | None) -> Path:
    """A stage's folder: in the run, or for a stage the run does not have, in the run `parents`
    names (another seed's stage 2 starts from the same stage-1 model)."""
    own = run / name
    if parents is None or (own / "state.json").exists():
        return own
    return parents / name


def is_complete(path: Path) -> bool:
    state = path / "state.json"
    return state.exists() and json.loads(state.read_text()).get("complete", False)


def stage_seed(cfg: dict, name: str, state: dict) -> int:
    """The seed a stage was trained with: its run's ppo.seed (the curriculum's unless `--seed`
    changed it) plus the stage's index in the curriculum."""
    index = [s["name"] for s in cfg["stage"]].index(name)
    return state.get("ppo_seed", cfg["ppo"]["seed"]) + index
