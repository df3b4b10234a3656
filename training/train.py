#!/usr/bin/env python3
"""Trains heatflex's six policies with the study's three-stage PPO curriculum.

    python training/train.py                 # the full curriculum of training/curriculum.toml
    python training/train.py --jobs 2        # independent stages in parallel processes
    python training/train.py --smoke --out DIR   # a few short rollouts of the same pipeline
    python training/train.py --only economy --seed 20251201 --parents training/runs/full \
        --out training/runs/seed-20251201     # one stage again on another seed, same parent
    python training/train.py --only economy --simulations 100 --parents training/runs/full \
        --out training/runs/longer            # a copy of a complete stage, trained on to 100

Each stage writes to OUT/<stage>/: latest.zip (checkpoint after every simulation), best.zip (the
model kept by the selection rule), state.json (progress, kept models, KPIs; a rerun resumes from
it), log.csv (reward and KPIs per simulation) and, for stage 3, forecast.json (the D-prognosis
the requests refer to: the parent policy's run without requests)."""

from __future__ import annotations

import argparse
import csv
import datetime as dt
import json
import os
import signal
import subprocess
import sys
import time
import tomllib
from pathlib import Path

HERE = Path(__file__).resolve().parent
sys.path.insert(0, str(HERE))

import heatflex_env_core  # noqa: E402
import numpy as np  # noqa: E402
import torch  # noqa: E402
from heatflex_gym import HeatflexEnv  # noqa: E402
from provenance import git_commit  # noqa: E402
from run_folders import is_complete, stage_dir, stage_seed  # noqa: E402
from stable_baselines3 import PPO  # noqa: E402
from stable_baselines3.common.callbacks import BaseCallback  # noqa: E402

EPOCH = dt.datetime(2024, 1, 1, tzinfo=dt.timezone(dt.timedelta(hours=1)))
# The study's primary and secondary KPIs per mode (SPEC §3). Smaller is better for all of them;
# the comfort KPI is the signed average setpoint deviation, judged by its magnitude (a house
# colder than the setpoint must not win).
PRIMARY = {
    "comfort": ("avg_setpoint_deviation_k", False),
    "economy": ("total_cost_sek", False),
    "environment": ("effective_co2_g_per_kwh", False),
}
SECONDARY = {
    "comfort": ["central_range_90_k"],
    "economy": ["effective_rate_sek_per_kwh"],
    "environment": ["total_electricity_kwh", "co2_kg"],
}
SIGNED = {"avg_setpoint_deviation_k"}
TEMPERATURE_KPIS = {"avg_setpoint_deviation_k", "avg_abs_setpoint_deviation_k", "central_range_90_k"}
# Set by SIGTERM/SIGINT: training stops at the next step, so a stop never lands between a
# checkpoint and its state.json (the work since the last simulation's end is redone on resume).
STOP_REQUESTED = False


def request_stop(signum, _frame) -> None:
    global STOP_REQUESTED
    STOP_REQUESTED = True


def measure(kpis: dict, key: str) -> float:
    """A KPI as selection compares it: signed KPIs by their magnitude."""
    value = kpis.get(key) or 0.0
    return abs(value) if key in SIGNED else value


def load_config(path: Path, smoke: bool) -> dict:
    cfg = tomllib.loads(path.read_text())
    # A curriculum's `[reward]` table overrides RewardWeights' defaults (docs/env.md).
    cfg["weights_json"] = json.dumps(cfg["reward"]) if cfg.get("reward") else None
    if smoke:
        # The same pipeline on a week, a few rollouts per stage.
        cfg["period"] = {"start": "2024-09-01", "end": "2024-09-04"}
        for s in cfg["stage"]:
            s["simulations"] = 2 if s["stage"] == 1 else 1
        cfg["selection"]["warmup_simulations"] = 0
        cfg["selection"]["reward_threshold_per_step"] = -1e9
        cfg["selection"]["months_required"] = 1
        cfg["selection"]["max_avg_abs_setpoint_deviation_k"] = 1e9
        cfg["evaluation"] = {"start": "2024-01-01", "end": "2024-01-04"}
    return cfg


def primary_of(stage: dict) -> tuple[str, bool]:
    return ("flex_activated_kwh", True) if stage["stage"] == 3 else PRIMARY[stage["mode"]]


def secondaries_of(stage: dict) -> list[str]:
    if stage["stage"] == 3:
        return [PRIMARY[stage["mode"]][0], "avg_abs_setpoint_deviation_k"]
    return SECONDARY[stage["mode"]]


def write_json(path: Path, data) -> None:
    tmp = path.with_suffix(path.suffix + ".tmp")
    tmp.write_text(json.dumps(data, indent=2, sort_keys=True))
    os.replace(tmp, path)


def evaluate(model, stage: dict, cfg: dict, schedule: str, forecast, period: str = "evaluation") -> dict:
    """A deterministic run of the model over a period of the config (the in-training evaluation's
    Jan-Mar by default, or the training period); its summary."""
    env = HeatflexEnv(
        mode=stage["mode"],
        flex_rewards=stage["stage"] == 3,
        start=cfg[period]["start"],
        end=cfg[period]["end"],
        schedule=schedule,
        forecast=forecast,
        weights_json=cfg["weights_json"],
    )
    obs, _ = env.reset(seed=0)
    done = False
    while not done:
        action, _ = model.predict(obs, deterministic=True)
        obs, _, _, done, _ = env.step(action)
    return env.summary()


class Curriculum(BaseCallback):
    """At the end of every simulation: log, checkpoint, evaluate and select."""

    def __init__(self, stage: dict, cfg: dict, out: Path, state: dict, eval_forecast, reference):
        super().__init__()
        self.stage, self.cfg, self.out, self.state = stage, cfg, out, state
        self.eval_forecast, self.reference = eval_forecast, reference
        self.month_sum = np.zeros(12)
        self.month_n = np.zeros(12)
        self.started = time.time() - state.get("wall_s", 0.0)

    def _on_step(self) -> bool:
        if STOP_REQUESTED:
            return False
        info = self.locals["infos"][0]
        reward = float(self.locals["rewards"][0])
        month = (EPOCH + dt.timedelta(seconds=info["time_s"] - 1)).month - 1
        self.month_sum[month] += reward
        self.month_n[month] += 1
        if self.locals["dones"][0]:
            self.end_of_simulation()
            self.month_sum[:] = 0
            self.month_n[:] = 0
            if self.state["sims_done"] >= self.stage["simulations"]:
                return False
        return True

    def end_of_simulation(self) -> None:
        sel, st = self.cfg["selection"], self.state
        st["sims_done"] += 1
        st["timesteps"] = int(self.num_timesteps)
        st["wall_s"] = time.time() - self.started
        months = [m for m in range(12) if self.month_n[m] > 0]
        means = {m + 1: self.month_sum[m] / self.month_n[m] for m in months}
        good_months = sum(v > sel["reward_threshold_per_step"] for v in means.values())
        eligible = st["sims_done"] > sel["warmup_simulations"] and good_months >= min(
            sel["months_required"], len(means)
        )
        row = {
            "simulation": st["sims_done"],
            "timesteps": st["timesteps"],
            "wall_s": round(st["wall_s"], 1),
            "reward_sum": round(float(self.month_sum.sum()), 3),
            "reward_mean": round(float(self.month_sum.sum() / max(self.month_n.sum(), 1)), 5),
            "month_means": json.dumps({k: round(float(v), 4) for k, v in means.items()}),
            "eligible": eligible,
            "kept": False,
        }
        self.model.save(self.out / "latest.tmp.zip")
        os.replace(self.out / "latest.tmp.zip", self.out / "latest.zip")
        if eligible:
            schedule = f"fixed:{sel['evaluation_schedule_seed']}" if self.stage["stage"] == 3 else "none"
            summary = evaluate(self.model, self.stage, self.cfg, schedule, self.eval_forecast)
            kpis = summary["kpis"]
            row.update({k: kpis.get(k) for k in KPI_COLUMNS})
            if self.keep(kpis):
                row["kept"] = True
                st["kept"].append({"simulation": st["sims_done"], "kpis": kpis})
                st["best"] = {"simulation": st["sims_done"], "kpis": kpis}
                self.model.save(self.out / "best.tmp.zip")
                os.replace(self.out / "best.tmp.zip", self.out / "best.zip")
        log = self.out / "log.csv"
        new = not log.exists()
        with log.open("a", newline="") as f:
            w = csv.DictWriter(f, fieldnames=LOG_COLUMNS)
            if new:
                w.writeheader()
            w.writerow({k: row.get(k, "") for k in LOG_COLUMNS})
        if st["sims_done"] >= self.stage["simulations"]:
            st["complete"] = True
        write_json(self.out / "state.json", st)
        print(
            f"[{self.stage['name']}] simulation {st['sims_done']}/{self.stage['simulations']}"
            f" reward/step {row['reward_mean']} eligible={eligible} kept={row['kept']}",
            flush=True,
        )

    def keep(self, kpis: dict) -> bool:
        sel = self.cfg["selection"]
        if kpis["avg_abs_setpoint_deviation_k"] > sel["max_avg_abs_setpoint_deviation_k"]:
            return False
        key, maximise = primary_of(self.stage)
        value = measure(kpis, key)
        best = self.state.get("best")
        # Secondary KPIs near the best so far; in stage 3, near the stage-2 twin's values.
        references = dict(self.reference or {})
        if best:
            for k in secondaries_of(self.stage):
                references.setdefault(k, measure(best["kpis"], k))
        for k, ref in references.items():
            if ref is None:
                continue
            allowed = sel["secondary_tolerance"] * ref
            if k in TEMPERATURE_KPIS:
                allowed = max(allowed, ref + sel["secondary_tolerance_k"])
            if measure(kpis, k) > allowed + 1e-9:
                return False
        if not best:
            return True
        previous = measure(best["kpis"], key)
        return value > previous if maximise else value < previous


KPI_COLUMNS = [
    "avg_setpoint_deviation_k",
    "avg_abs_setpoint_deviation_k",
    "central_range_90_k",
    "total_cost_sek",
    "effective_rate_sek_per_kwh",
    "total_electricity_kwh",
    "co2_kg",
    "effective_co2_g_per_kwh",
    "flex_response_rate",
    "flex_activated_kwh",
]
LOG_COLUMNS = [
    "simulation",
    "timesteps",
    "wall_s",
    "reward_sum",
    "reward_mean",
    "month_means",
    "eligible",
    "kept",
    *KPI_COLUMNS,
]


def run_stage(stage: dict, cfg: dict, out_root: Path, parents: Path | None = None) -> None:
    torch.set_num_threads(1)
    out = out_root / stage["name"]
    out.mkdir(parents=True, exist_ok=True)
    state_path = out / "state.json"
    state = (
        json.loads(state_path.read_text())
        if state_path.exists()
        else {
            "sims_done": 0,
            "timesteps": 0,
            "wall_s": 0.0,
            "kept": [],
            "best": None,
            "git_commit": git_commit(),
            "started_utc": dt.datetime.now(dt.UTC).isoformat(timespec="seconds"),
            "training_hash": heatflex_env_core.training_hash(cfg["weights_json"]),
            "ppo_seed": cfg["ppo"]["seed"],
        }
    )
    # A curriculum is frozen on its spec, house and rewards: resuming under other ones would mix
    # two trainings in one model.
    training_hash = heatflex_env_core.training_hash(cfg["weights_json"])
    if state.get("training_hash") != training_hash:
        print(
            f"[{stage['name']}] was started under training hash {state.get('training_hash')}, "
            f"the code now has {training_hash}: start a new --out folder",
            file=sys.stderr,
        )
        raise SystemExit(2)
    # Folders from before the seed was recorded ran on the curriculum's own seed.
    if state.get("ppo_seed", cfg["ppo"]["seed"]) != cfg["ppo"]["seed"]:
        print(
            f"[{stage['name']}] was started with ppo.seed {state['ppo_seed']}, not "
            f"{cfg['ppo']['seed']}: resume it with the same --seed or start a new --out folder",
            file=sys.stderr,
        )
        raise SystemExit(2)
    state.setdefault("resumed_at_commits", [])
    if state["sims_done"] > 0:
        state["resumed_at_commits"].append(git_commit())
    if state.get("extended"):
        # A resume of a longer training goes on to the length it was given.
        stage = dict(stage, simulations=max(stage["simulations"], state["extended"][-1]["to"]))
    if state.get("complete") and state["sims_done"] < stage["simulations"]:
        # Longer training (`--simulations`): the same run goes on from its last checkpoint, its
        # kept model and selection state carried over.
        state["complete"] = False
        state.setdefault("extended", []).append(
            {"from": state["sims_done"], "to": stage["simulations"], "at_commit": git_commit()}
        )
    if state.get("complete"):
        print(f"[{stage['name']}] complete", flush=True)
        return
    seed = stage_seed(cfg, stage["name"], state)
    forecast, eval_forecast, reference = None, None, None
    parent_model = None
    if stage.get("parent"):
        parent_dir = stage_dir(stage["parent"], out_root, parents)
        parent_model = parent_dir / "best.zip"
        if not parent_model.exists():
            parent_model = parent_dir / "latest.zip"
    if stage["stage"] == 3:
        # The D-prognoses the requests refer to: the parent policy's runs without requests over
        # the training period (for the rewards) and the evaluation period (for selection).
        forecast_path = out / "forecast.json"
        if not forecast_path.exists():
            parent = PPO.load(parent_model, device="cpu")
            parent_stage = next(s for s in cfg["stage"] if s["name"] == stage["parent"])
            train = evaluate(parent, parent_stage, cfg, "none", None, period="period")
            held = evaluate(parent, parent_stage, cfg, "none", None)
            write_json(
                forecast_path,
                {
                    "energy_kwh": train["realised_kwh"],
                    "evaluation_energy_kwh": held["realised_kwh"],
                    "kpis": held["kpis"],
                },
            )
        saved = json.loads(forecast_path.read_text())
        forecast, eval_forecast = saved["energy_kwh"], saved["evaluation_energy_kwh"]
        key = PRIMARY[stage["mode"]][0]
        reference = {key: measure(saved["kpis"], key)}

    env = HeatflexEnv(
        mode=stage["mode"],
        flex_rewards=stage["stage"] == 3,
        start=cfg["period"]["start"],
        end=cfg["period"]["end"],
        schedule="random" if stage["stage"] == 3 else "none",
        forecast=forecast,
        weights_json=cfg["weights_json"],
    )
    ppo = cfg["ppo"]
    if state["sims_done"] > 0:
        model = PPO.load(out / "latest.zip", env=env, device="cpu")
    elif parent_model is not None:
        model = PPO.load(parent_model, env=env, device="cpu")
        model.num_timesteps = 0
    else:
        model = PPO(
            "MlpPolicy",
            env,
            n_steps=ppo["n_steps"],
            batch_size=ppo["batch_size"],
            n_epochs=ppo["n_epochs"],
            learning_rate=ppo["learning_rate"],
            gamma=ppo["gamma"],
            gae_lambda=ppo["gae_lambda"],
            clip_range=ppo["clip_range"],
            ent_coef=ppo["ent_coef"],
            vf_coef=ppo["vf_coef"],
            policy_kwargs={"net_arch": ppo["net_arch"]},
            seed=seed,
            device="cpu",
            verbose=0,
        )
    model.set_random_seed(seed + state["sims_done"])
    env.reset(seed=seed + state["sims_done"])
    steps_per_sim = env.core.episode_steps
    remaining = (stage["simulations"] - state["sims_done"]) * steps_per_sim
    callback = Curriculum(stage, cfg, out, state, eval_forecast, reference)
    # A little more than needed: the callback stops at the last simulation's end.
    model.learn(
        total_timesteps=remaining + ppo["n_steps"] * 2,
        callback=callback,
        reset_num_timesteps=False,
    )
    if STOP_REQUESTED:
        print(
            f"[{stage['name']}] stopped at simulation {state['sims_done']}/{stage['simulations']}"
            " (checkpoint and state.json agree)",
            flush=True,
        )
        return
    if not state.get("best"):
        state["selection_note"] = "no model met the selection rule; latest.zip is used"
    state["complete"] = True
    write_json(state_path, state)


def main() -> int:
    ap = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter)
    ap.add_argument("--config", type=Path, default=HERE / "curriculum.toml")
    ap.add_argument("--out", type=Path, default=HERE / "runs" / "full")
    ap.add_argument("--smoke", action="store_true", help="a short run of the whole pipeline")
    ap.add_argument("--jobs", type=int, default=1, help="stages trained in parallel")
    ap.add_argument("--only", help="train this one stage (its parent must be complete)")
    ap.add_argument("--seed", type=int, help="ppo.seed instead of the curriculum's (stage seeds follow it)")
    ap.add_argument("--parents", type=Path, help="a run whose complete stages serve as parents OUT lacks")
    ap.add_argument(
        "--simulations",
        type=int,
        help="with --only: train the stage to this many simulations (a complete run goes on)",
    )
    args = ap.parse_args()
    if args.simulations is not None and not args.only:
        ap.error("--simulations needs --only")
    signal.signal(signal.SIGTERM, request_stop)
    signal.signal(signal.SIGINT, request_stop)
    cfg = load_config(args.config, args.smoke)
    if args.seed is not None:
        cfg["ppo"]["seed"] = args.seed
    args.out.mkdir(parents=True, exist_ok=True)
    stages = {s["name"]: s for s in cfg["stage"]}
    if args.only:
        parent = stages[args.only].get("parent")
        if parent and not is_complete(stage_dir(parent, args.out, args.parents)):
            print(f"[{args.only}] its parent {parent} is not complete", file=sys.stderr)
            return 2
        if args.simulations is not None:
            stages[args.only]["simulations"] = args.simulations
        run_stage(stages[args.only], cfg, args.out, args.parents)
        return 0

    def complete(name: str) -> bool:
        return is_complete(stage_dir(name, args.out, args.parents))

    running: dict[str, subprocess.Popen] = {}
    while True:
        if STOP_REQUESTED:
            # Each stage finishes its step and exits with consistent files.
            for proc in running.values():
                proc.send_signal(signal.SIGTERM)
            for proc in running.values():
                proc.wait()
            print("training stopped on request; rerun the same command to resume", flush=True)
            return 0
        for name, proc in list(running.items()):
            if proc.poll() is not None:
                del running[name]
                if proc.returncode != 0:
                    print(f"stage {name} failed ({proc.returncode})", file=sys.stderr)
                    for p in running.values():
                        p.terminate()
                    return 1
        pending = [n for n in stages if not complete(n) and n not in running]
        if not pending and not running:
            return 0
        ready = [n for n in pending if not stages[n].get("parent") or complete(stages[n]["parent"])]
        for name in ready[: max(0, args.jobs - len(running))]:
            cmd = [
                sys.executable,
                __file__,
                "--config",
                str(args.config),
                "--out",
                str(args.out),
                "--only",
                name,
            ]
            if args.smoke:
                cmd.append("--smoke")
            if args.seed is not None:
                cmd += ["--seed", str(args.seed)]
            if args.parents is not None:
                cmd += ["--parents", str(args.parents)]
            running[name] = subprocess.Popen(cmd)
        time.sleep(1.0)


if __name__ == "__main__":
    sys.exit(main())
