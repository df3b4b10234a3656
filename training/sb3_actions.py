#!/usr/bin/env python3
"""Deterministic actions of a Stable-Baselines3 checkpoint for raw observations.

    python training/sb3_actions.py CHECKPOINT.zip OBSERVATIONS.json > ACTIONS.json

OBSERVATIONS.json is a list of 28-value raw observations; they are normalised exactly as in
training (heatflex_env_core.normalise) before the model sees them. Prints a list of
[offset_index, pump_index]. Used by the train/serve parity test."""

import json
import sys

import heatflex_env_core as core
import numpy as np
from stable_baselines3 import PPO


def main() -> int:
    model = PPO.load(sys.argv[1], device="cpu")
    raw = json.loads(open(sys.argv[2]).read())
    normalised = np.array([core.normalise(r) for r in raw], dtype=np.float32)
    actions, _ = model.predict(normalised, deterministic=True)
    json.dump(actions.astype(int).tolist(), sys.stdout)
    return 0


if __name__ == "__main__":
    sys.exit(main())
