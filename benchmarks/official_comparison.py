"""The official PyTorch code beside plate-jax, timed in one run on one machine: train steps, planning, 200 epochs.

    python -m benchmarks.official_comparison --official /work/plate-pytorch --torch-python /work/torch-venv/bin/python
                                             [--rounds 3] [--steps 10] [--plan-calls 3] [--threads 2]

The official code (Jiankai-Sun/plate-pytorch, public on GitHub) is not part of this repository and nothing of it is
copied here. Get a checkout and a torch virtual environment outside the repository:

    git clone https://github.com/Jiankai-Sun/plate-pytorch /work/plate-pytorch
    python3.11 -m venv /work/torch-venv && /work/torch-venv/bin/pip install torch==2.13.0 numpy

(the CPU build of torch: the benchmark sets its thread count and never touches a GPU). Its model module needs only
torch and numpy. benchmarks/official_torch_step.py runs under that interpreter: it imports
`model.model_lib.BC_MODEL` from the checkout, reads train_gpt.py's arguments as srun.sh passes them, patches
`.cuda()` to the identity, and times train_gpt.py's step (CrossEntropyLoss plus the state loss, clip_grad_norm_ at
5, SGD with momentum 0.9 and weight decay 1e-4, lr 0.01) at batch 90, T = 3, on random input of the official
loader's shapes (features cut to the first 1,024 dims), then its planning (model_get_action, the 'beam' search) at
T = 3 and 4. See that file's docstring.

In each of `rounds` rounds, in this order: the official step in a subprocess (a fresh process each round), then
plate-jax's configs/reference_arch.py train step (batch 90, T = 3, the official architecture), then the paper's model
(configs/crosstask_t3.py, its batch 64), then plate-jax's planning (beam size 1, batch 1, T = 3 and 4) with both
models. Interleaving puts this shared VM's speed drift on every code alike. The plate-jax steps are training's own
(benchmarks.train_throughput.train_setup: train_step under jax.jit, Adam, dropout on), compiled once before their
first round. Every figure is the median of `steps` steps (planning: `plan-calls` calls) after a warm-up; per code
the table gives the median over rounds with their min-max, and each round's ratio to the official figure of the
same round. A 4096^2 float32 matmul is timed before every setting, as in the other benchmarks, to show the drift.

200 epochs, in hours, from the measured rates: each code's own model on 9,789 training windows (the real-annotation
world's T = 3 random-split training set, benchmarks/results/load_release.md), whole batches only as both loaders
drop the remainder (official: batch 90; plate-jax's paper model: batch 64), no validation. The official script
itself defines an epoch as one random window per training video (2,200 in its cross_task_data_False.json) and plans
its validation videos (340, cross_task_data_True.json) with the beam search every epoch; that schedule is given too.
Writes benchmarks/results/official_comparison.{json,md}.
"""

import argparse
import json
import os
import statistics
import subprocess
import sys
import time
from pathlib import Path

import jax
import numpy as np

from benchmarks.common import compile_timed, header, load_config, measured_run, time_calls, write_results
from benchmarks.train_throughput import train_setup
from plate_jax.planning import plan

CONFIGS = Path(__file__).parent.parent / "configs"
TORCH_STEP = Path(__file__).parent / "official_torch_step.py"
TRAIN_WINDOWS = 9789  # the real-annotation world, T = 3, random 70/30 split: training windows
EPOCHS = 200  # the paper's
PLAN_HORIZONS = (3, 4)
JAX_MODELS = {"reference_arch": ("reference_arch.py", ""), "paper": ("crosstask_t3.py", "paper")}  # file, variant


def jax_params(tree) -> int:
    return int(sum(np.size(leaf) for leaf in jax.tree_util.tree_leaves(tree)))


class Measure:
    """measure(code, round, repeats) for benchmarks.common.measured_run; plate-jax's setups are built once."""

    def __init__(self, args):
        self.args = args
        self.train, self.plans = {}, {}

    def __call__(self, code: str, round_index: int, repeats: int) -> dict:
        load, start = os.getloadavg()[0], time.perf_counter()
        if code == "official":
            run = self.official(repeats)
        elif code.endswith(" plan"):
            run = self.jax_plan(code.removesuffix(" plan"))
        else:
            run = self.jax_train(code, repeats)
        wall = time.perf_counter() - start
        return {"code": code, "round": round_index, "load_average_1min": load, "wall_seconds": wall, **run}

    def official(self, steps: int) -> dict:
        a = self.args
        command = [
            str(a.torch_python),
            str(TORCH_STEP),
            "--official",
            str(a.official),
            "--steps",
            str(steps),
            "--threads",
            str(a.threads),
            "--plan-calls",
            str(a.plan_calls),
            "--plan-batch",
            str(a.plan_batch),
            "--plan-horizons",
            *map(str, PLAN_HORIZONS),
        ]
        done = subprocess.run(command, capture_output=True, text=True)
        if done.returncode:
            sys.exit(f"{' '.join(command)} failed ({done.returncode}):\n{done.stderr[-4000:]}")
        return json.loads(done.stdout.strip().splitlines()[-1])

    def jax_train(self, name: str, steps: int) -> dict:
        first = name not in self.train
        if first:
            config = load_config(CONFIGS / JAX_MODELS[name][0], JAX_MODELS[name][1])
            _, state, batch, step = train_setup(config, config.train.batch_size)
            compiled, compile_seconds, planned = compile_timed(step, state, batch)
            self.train[name] = {
                "step": compiled,
                "box": [state],
                "batch": batch,
                "horizon": config.data.horizon,
                "batch_size": config.train.batch_size,
                "params": jax_params(state.params),
                "compile_seconds": compile_seconds,
                "xla_planned_mib": planned / 2**20,
            }
        setup = self.train[name]

        def call():
            setup["box"][0], sums = setup["step"](setup["box"][0], setup["batch"])
            jax.block_until_ready(sums)

        timing = time_calls(call, steps, setup["compile_seconds"])
        batch_size = setup["batch_size"]
        return {
            "horizon": setup["horizon"],
            "batch_size": batch_size,
            "params": setup["params"],
            "xla_planned_mib": setup["xla_planned_mib"],
            "compiled_this_round": first,
            **timing,
            "samples_per_second": batch_size / timing["median_seconds"],
            "samples_per_second_min": batch_size / timing["max_seconds"],
            "samples_per_second_max": batch_size / timing["min_seconds"],
        }

    def jax_plan(self, name: str) -> dict:
        runs = []
        for horizon in PLAN_HORIZONS:
            first = (name, horizon) not in self.plans
            if first:
                config = load_config(CONFIGS / JAX_MODELS[name][0], JAX_MODELS[name][1])
                config.data.horizon = horizon  # the model's max_len is the trained T
                model, state, batch, _ = train_setup(config, 1)  # a random window's first and last observation
                search = jax.jit(lambda p, s, g, m=model, t=horizon: plan(m, p, s, g, horizon=t, beam_size=1))
                start, goal = batch["obs"][:, 0], batch["obs"][:, -1]
                variables = {"params": state.params}
                compiled, compile_seconds, _ = compile_timed(search, variables, start, goal)
                self.plans[name, horizon] = (compiled, variables, start, goal, compile_seconds)
            compiled, params, start, goal, compile_seconds = self.plans[name, horizon]

            def call(compiled=compiled, params=params, start=start, goal=goal):
                compiled(params, start, goal).actions.block_until_ready()

            timing = time_calls(call, self.args.plan_calls, compile_seconds)
            runs.append(
                {
                    "horizon": horizon,
                    "beam_size": 1,
                    "batch_size": 1,
                    "compiled_this_round": first,
                    **timing,
                    "plans_per_second": 1 / timing["median_seconds"],
                }
            )
        return {"plan": runs}


def median_range(values: list[float]) -> tuple[float, float, float]:
    return statistics.median(values), min(values), max(values)


def summarize(result: dict, official_videos: dict) -> dict:
    runs = result["runs"]
    by_code = {code: [r for r in runs if r["code"] == code] for code in dict.fromkeys(r["code"] for r in runs)}
    official_rate = {r["round"]: r["train"]["samples_per_second"] for r in by_code["official"]}
    train = {}
    for code in ("official", *JAX_MODELS):
        rows = [r["train"] if code == "official" else r for r in by_code[code]]
        rates = [r["samples_per_second"] for r in rows]
        ratios = [
            r["samples_per_second"] / official_rate[run["round"]] for r, run in zip(rows, by_code[code], strict=True)
        ]
        train[code] = {
            "params": rows[0]["params"],
            "horizon": rows[0]["horizon"],
            "batch_size": rows[0]["batch_size"],
            "samples_per_second": median_range(rates),
            "per_round": rates,
            "ratio_to_official_same_round": ratios,
            "step_seconds": (
                statistics.median(r["median_seconds"] for r in rows),
                min(r["min_seconds"] for r in rows),
                max(r["max_seconds"] for r in rows),
            ),
        }
    plans = {}
    for horizon in PLAN_HORIZONS:
        official = [next(p for p in r["plan"] if p["horizon"] == horizon) for r in by_code["official"]]
        plans["official", horizon] = [p["plans_per_second"] for p in official]
        for name in JAX_MODELS:
            plans[name, horizon] = [
                next(p for p in r["plan"] if p["horizon"] == horizon)["plans_per_second"]
                for r in by_code[f"{name} plan"]
            ]
    plan_summary = {
        f"{code} T={t}": {
            "plans_per_second": median_range(v),
            "per_round": v,
            "ratio_to_official_same_round": [a / b for a, b in zip(v, plans["official", t], strict=True)],
        }
        for (code, t), v in plans.items()
    }

    def hours(windows: int, batch_size: int, rates: tuple, validation: tuple[int, tuple] | None = None) -> dict:
        """At the median rate, and at the max and min rates (the fewest and the most hours)."""
        steps = windows // batch_size
        plans, plan_rates = validation or (0, (1.0, 1.0, 1.0))
        seconds = [EPOCHS * (steps * batch_size / r + plans / p) for r, p in zip(rates, plan_rates, strict=True)]
        row = {
            "windows_per_epoch": windows,
            "batch_size": batch_size,
            "steps_per_epoch": steps,
            "hours": seconds[0] / 3600,
            "hours_min": seconds[2] / 3600,
            "hours_max": seconds[1] / 3600,
        }
        return {**row, "validation_plans_per_epoch": plans} if validation else row

    t = train
    epochs = {
        f"official, {TRAIN_WINDOWS:,} windows": hours(
            TRAIN_WINDOWS, t["official"]["batch_size"], t["official"]["samples_per_second"]
        ),
        f"plate-jax paper model, {TRAIN_WINDOWS:,} windows": hours(
            TRAIN_WINDOWS, t["paper"]["batch_size"], t["paper"]["samples_per_second"]
        ),
        f"plate-jax reference_arch, {TRAIN_WINDOWS:,} windows": hours(
            TRAIN_WINDOWS, t["reference_arch"]["batch_size"], t["reference_arch"]["samples_per_second"]
        ),
    }
    batch = t["official"]["batch_size"]
    plan_rates = plan_summary[f"official T={PLAN_HORIZONS[0]}"]["plans_per_second"]
    validation = (official_videos["val"] // batch * batch, plan_rates)
    epochs["official, as train_gpt.py runs (one window per video, validation every epoch)"] = hours(
        official_videos["train"], batch, t["official"]["samples_per_second"], validation
    )
    return {"train": train, "plan": plan_summary, "epochs_200": epochs}


def official_video_counts(checkout: Path) -> dict:
    """Training and validation videos in the official checkout's cached lists (one sample per video per epoch)."""
    return {
        split: len(json.loads((checkout / f"cross_task_data_{flag}.json").read_text()))
        for split, flag in (("train", False), ("val", True))
    }


def fmt(triple: tuple, digits: int = 1) -> str:
    median, low, high = triple
    return f"{median:,.{digits}f} ({low:,.{digits}f}-{high:,.{digits}f})"


def to_markdown(result: dict) -> str:
    s, info = result["summary"], result["official"]
    gflops = [r["gflops"] for r in result["rooflines"]]
    rounds = len(s["train"]["official"]["per_round"])
    loads = [r["load_average_1min"] for r in result["runs"]]
    names = {
        "official": f"official PyTorch BC_MODEL (torch {info['torch']}, {info['threads']} threads)",
        "reference_arch": "plate-jax reference_arch (the official architecture)",
        "paper": "plate-jax paper model (configs/crosstask_t3.py)",
    }
    note = (
        f"{rounds} rounds, interleaved: the official step (a subprocess), reference_arch, the paper's model, "
        f"then planning; planning is the median of {result['settings']['plan_calls']} calls. Matmul roofline before "
        f"every setting: {min(gflops):.0f}-{max(gflops):.0f} GFLOP/s; the 1-minute load average at the start of each "
        f"setting: {min(loads):.1f}-{max(loads):.1f} (this benchmark alone keeps it near 2, both cores busy)."
    )
    lines = [
        *header("The official PyTorch code beside plate-jax, one run", result, note),
        *(
            [
                f"Other processes shared the machine during this run (load average up to {max(loads):.1f}); the "
                "official code's torch threads slowed down far more than XLA's under such sharing in our runs, so "
                "these figures are not a quiet machine's.",
                "",
            ]
            if max(loads) > 2.5
            else []
        ),
        "## Training step, random input",
        "",
        "| code | params | T | batch | samples/s, median of rounds (min-max) | per round | vs official, same round | "
        "s per step, median (min-max) |",
        "| --- | --- | --- | --- | --- | --- | --- | --- |",
    ]
    for code, r in s["train"].items():
        per_round = " / ".join(f"{v:,.1f}" for v in r["per_round"])
        ratios = "-" if code == "official" else " / ".join(f"{v:.2f}x" for v in r["ratio_to_official_same_round"])
        lines.append(
            f"| {names[code]} | {r['params'] / 1e6:.1f} M | {r['horizon']} | {r['batch_size']} | "
            f"{fmt(r['samples_per_second'])} | {per_round} | {ratios} | {fmt(r['step_seconds'], 3)} |"
        )
    plan_batch = result["settings"]["plan_batch"]
    lines += [
        "",
        "Official step: train_gpt.py's train() without its data loading and per-step accuracy metrics (forward, "
        "CrossEntropyLoss + 0.1 x state MSE, backward, clip_grad_norm_ 5, SGD momentum 0.9, weight decay 1e-4). "
        "plate-jax: train_step under jax.jit (Adam, dropout on). Step times: median, min and max of the rounds' "
        "medians, minima and maxima.",
        "",
        "## Planning, one plan at a time",
        "",
        "| code | T = 3, plans/s, median of rounds (min-max) | vs official | T = 4 | vs official |",
        "| --- | --- | --- | --- | --- |",
    ]
    for code in ("official", *JAX_MODELS):
        cells = []
        for t in PLAN_HORIZONS:
            p = s["plan"][f"{code} T={t}"]
            ratios = " / ".join(f"{v:.2f}x" for v in p["ratio_to_official_same_round"])
            cells += [fmt(p["plans_per_second"]), "-" if code == "official" else ratios]
        lines.append(f"| {names[code]} | " + " | ".join(cells) + " |")
    lines += [
        "",
        f"Official: model_get_action (search_method 'beam', beam_width 2) on {plan_batch} samples per call, which "
        "beam_decode plans one after another (the official code fails at batch 1); under torch.no_grad, the model "
        "left in train mode as validate() leaves it. Its search expands one node per step, always the newest "
        "node's best child, so its plan is the greedy one. plate-jax: planning.plan at beam size 1 (greedy), "
        "batch 1, jitted; random weights.",
        "",
        f"## {EPOCHS} epochs of training, hours on this machine, from the rates above",
        "",
        "| code, data | batch | windows per epoch | steps per epoch | hours, median (range) |",
        "| --- | --- | --- | --- | --- |",
    ]
    for label, e in s["epochs_200"].items():
        extra = f", + {e['validation_plans_per_epoch']} validation plans" if "validation_plans_per_epoch" in e else ""
        lines.append(
            f"| {label} | {e['batch_size']} | {e['windows_per_epoch']:,}{extra} | {e['steps_per_epoch']} | "
            f"{e['hours']:.2f} ({e['hours_min']:.2f}-{e['hours_max']:.2f}) |"
        )
    lines += [
        "",
        f"{TRAIN_WINDOWS:,} windows: the real-annotation world's T = 3 random-split training set; whole batches "
        f"only, as both loaders drop the remainder; training steps only (no validation, data loading or "
        f"checkpoints), so a real run takes longer. The last row is the official script's own epoch: one random "
        f"window of each of its {info['videos']['train']:,} training videos, then the beam search over its "
        f"{info['videos']['val']} validation videos (whole batches of 90) at the T = 3 planning rate above; "
        f"train_gpt.py's default is 500 epochs.",
    ]
    return "\n".join(lines) + "\n"


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter)
    parser.add_argument("--official", type=Path, required=True, help="checkout of Jiankai-Sun/plate-pytorch")
    parser.add_argument("--torch-python", type=Path, required=True, help="the torch virtual environment's python")
    parser.add_argument("--rounds", type=int, default=3)
    parser.add_argument("--steps", type=int, default=10, help="timed train steps per code and round")
    parser.add_argument("--plan-calls", type=int, default=3, help="timed planning calls per setting and round")
    parser.add_argument("--plan-batch", type=int, default=10, help="samples per official planning call")
    parser.add_argument("--threads", type=int, default=2, help="torch threads (this machine's cores)")
    args = parser.parse_args()
    args.official = args.official.resolve()
    codes = ["official", *JAX_MODELS, *(f"{name} plan" for name in JAX_MODELS)]
    settings = [(code, r) for r in range(args.rounds) for code in codes]
    result = measured_run(Measure(args), settings, args.steps)
    first = next(r for r in result["runs"] if r["code"] == "official")
    result["official"] = {
        "torch": first["torch"],
        "python": first["python"],
        "threads": first["threads"],
        "checkout": first["checkout"],
        "args": first["train"]["args"],
        "optimizer": first["train"]["optimizer"],
        "videos": official_video_counts(args.official),
    }
    result["settings"] = {
        "rounds": args.rounds,
        "steps": args.steps,
        "plan_calls": args.plan_calls,
        "plan_batch": args.plan_batch,
        "train_windows": TRAIN_WINDOWS,
        "epochs": EPOCHS,
    }
    result["summary"] = summarize(result, result["official"]["videos"])
    write_results("official_comparison", result, to_markdown(result))


if __name__ == "__main__":
    main()
