"""The training recipe's ablation: for each world, validation SR and then test SR (greedy, with its bootstrap
interval over test videos; on both splits, the paired difference to the row it is paired with: round 2's, or the
round 3's for round 4's candidates, PAIRED_WITH) of round 2 (round 3 without action dropout), of round 3 (round 2 with
action dropout 0.25), of the recipe (`configs/<world>.py`, the default: round 3 with the goal state in every token)
and of the variants around them (VARIANTS: each lever of round 2 left out or changed, other rates of action dropout,
round 1's recipe with the paper's encoder, round 1's candidate with temporal jitter and without each of its levers,
round 4's candidates, changes to round 3), of the settings before it (`configs/<world>.py:plain`: Adam at 1e-3,
constant, for as many epochs, every lever off), and of the paper's settings (`configs/<world>.py:paper`).

    python -m experiments.recipe [--worlds synthetic_t3 real_annotations_t3 ...] [--workdir workdirs/recipe]
                                 [--variants "round 2" paper ...] [--root DATA_ROOT]

Worlds are configs/<name>.py, plus generated variants for choosing the recipe on validation across worlds (never on
test): synthetic_t3/seed1 (another world seed), synthetic_t3/noisy (features.noise 4.5), synthetic_t3/gap (appearance
gap 5), synthetic_t3/tasks18 (18 tasks). On ur5_t3 and ur5_t4 (configs/ur5_t*.py, which have no recipe) the "round 2"
row is plate_jax.config.ur5_config as it is (configs/ur5_t4.py until stop 45, configs/ur5_t3.py until stop 42), "with
the recipe's optimiser" adds the feature recipe's AdamW, cosine schedule and label smoothing, "trained for 80 epochs"
doubles ur5_config's 40, "round 2 with the goal state in every token" adds round 4's lever, "round 2 with encoder
hidden 256 and state 128" gives the image encoder the feature recipe's sizes, "round 2 with 32 keypoints" reads the
image encoder's last feature map out as 32 spatial-softmax keypoints, "round 2 with shifts of up to 12 pixels" doubles
the augmentation's shift (configs/ur5_t3.py since stop 42; since stops 44 and 45 both configs also pick their best
checkpoint on closed-loop success, and since stops 46 and 52 both train 80 epochs: README, Table II), and test
SR is over the offline windows of the 50 evaluation episodes (closed loop: evaluate.py, Table II). Each row, and the
row it is paired with, trains into WORKDIR/<world>/<variant> (a finished run is reused, an unfinished one resumes),
with one seed. Writes experiments/results/recipe.{json,md}, keeping the rows of worlds and variants not run this time,
and the record of a row run again only as another's pair (that row names the pair's SRs it was paired with); the .md
ends with each variant's validation SR minus its pair's over the worlds where both ran (the mean and the worst world: a
lever's value is chosen across worlds).
"""

from __future__ import annotations

import argparse
import importlib.util
import inspect
import json
import re
from pathlib import Path

from plate_jax import metrics, planning
from plate_jax.config import base_config
from plate_jax.config import recipe as feature_recipe
from plate_jax.data import load_datasets
from plate_jax.evaluation import restore, trained
from plate_jax.models import make_model
from plate_jax.training import train_and_evaluate

SPLITS = ("val", "test")  # each row's plans, and its paired differences to the baseline
ROOT = Path(__file__).resolve().parent.parent
RESULTS = Path(__file__).parent / "results"
WORLDS = {  # name: (config file, overrides)
    "synthetic_t3": ("synthetic_t3", {}),
    "synthetic_t4": ("synthetic_t4", {}),
    "real_annotations_t3": ("real_annotations_t3", {}),
    "real_annotations_t4": ("real_annotations_t4", {}),
    "synthetic_t3/seed1": ("synthetic_t3", {"data.world.seed": 1, "data.features.seed": 1}),
    "synthetic_t3/noisy": ("synthetic_t3", {"data.features.noise": 4.5}),
    "synthetic_t3/gap": ("synthetic_t3", {"data.features.appearance_gap": 5.0}),
    "synthetic_t3/tasks18": ("synthetic_t3", {"data.world.num_tasks": 18, "data.world.num_actions": 90}),
    "synthetic_t4/seed1": ("synthetic_t4", {"data.world.seed": 1, "data.features.seed": 1}),
    "synthetic_t4/noisy": ("synthetic_t4", {"data.features.noise": 4.5}),
    "ur5_t3": (  # as ur5_t3.py to stop 42 (and without the moving average it has since stop 62)
        "ur5_t3",
        {"train.augment_shift": 6, "train.select_on": "sr", "train.num_epochs": 40, "train.ema_decay": 0.0},
    ),
    "ur5_t4": (  # ur5_config, as ur5_t4.py to stop 44
        "ur5_t4",
        {"train.select_on": "sr", "train.num_epochs": 40, "model.plate.state_sees_action": False},
    ),
}
# The recipe was chosen in four rounds, each on validation SR. Round 1 kept the paper's encoder (hidden 64, state
# 32, state weight 1) and chose whitening, predicted states, weight decay, the cosine schedule and label smoothing
# from a candidate with temporal jitter, which it then left out; round 2 widened the encoder and the state, lowered
# the state loss's weight and added noise to the training features; round 3 added action dropout; round 4 the goal
# state in every token. Each row is the recipe (plate_jax.config.recipe, the configs' default) with these fields set.
BASELINE = "round 2"  # every row's validation and test SR are paired with this row's, unless PAIRED_WITH says
ROUND_3_NAME = "round 3: round 2 with action dropout 0.25"
RECIPE = "the recipe: round 3 with the goal state in every token"
STATES_AFTER_ACTIONS = "the recipe with the state head seeing a_t"
ROUND_3 = {"train.action_dropout": 0.25, "model.plate.goal_input": False}  # both set: the UR5 configs have neither
ROUND_2 = {**ROUND_3, "train.action_dropout": 0.0}
ROUND_1 = {**ROUND_2, "model.encoder.hidden": 64, "model.encoder.state_dim": 32, "loss.state_weight": 1.0,
           "train.feature_noise": 0.0}  # fmt: skip
JITTER = {"data.jitter": 1}
WIDE_ENCODER = {"model.encoder.hidden": 256, "model.encoder.state_dim": 128}  # round 2's sizes, for UR5's encoder
_FEATURE_RECIPE = feature_recipe(base_config(), num_epochs=1)
OPTIMISER = {f"{block}.{field}": _FEATURE_RECIPE[block][field] for block, field in [  # the recipe's, for UR5
    ("train", "optimizer"), ("train", "weight_decay"), ("train", "schedule"), ("train", "warmup_epochs"),
    ("loss", "label_smoothing")]}  # fmt: skip
LEVERS = {
    "whitening": {"model.encoder.whiten": 0},
    "predicted states": {"model.plate.state_inputs": "observed"},
    "weight decay": {"train.optimizer": "adam", "train.weight_decay": 0.0},
    "cosine schedule": {"train.schedule": "constant", "train.warmup_epochs": 0},
    "label smoothing": {"loss.label_smoothing": 0.0},
}
VARIANTS = {  # name: (config variant, overrides)
    BASELINE: ("", ROUND_2),
    "round 2 without feature noise": ("", {**ROUND_2, "train.feature_noise": 0.0}),
    "round 2 with feature noise 1.0": ("", {**ROUND_2, "train.feature_noise": 1.0}),
    ROUND_3_NAME: ("", ROUND_3),
    "round 2 with action dropout 0.5": ("", {**ROUND_3, "train.action_dropout": 0.5}),
    "round 2 with action dropout 0.75": ("", {**ROUND_3, "train.action_dropout": 0.75}),
    "round 1 (the paper's encoder: hidden 64, state 32, state weight 1)": ("", ROUND_1),
    "round 1 with encoder hidden 256": ("", {**ROUND_1, "model.encoder.hidden": 256}),
    "round 1 with state weight 0.1": ("", {**ROUND_1, "loss.state_weight": 0.1}),
    "round 1 + temporal jitter": ("", {**ROUND_1, **JITTER}),
    **{f"round 1 + temporal jitter without {name}": ("", {**ROUND_1, **JITTER, **off}) for name, off in LEVERS.items()},
    "with the recipe's optimiser": ("", OPTIMISER),
    "trained for 80 epochs": ("", {"train.num_epochs": 80}),  # UR5 picks its last checkpoint at 40
    "round 2 with the goal state in every token": ("", {**ROUND_2, "model.plate.goal_input": True}),  # round 4, UR5
    "round 2 with encoder hidden 256 and state 128": ("", {**ROUND_2, **WIDE_ENCODER}),  # UR5
    "round 2 with 32 keypoints": ("", {**ROUND_2, "model.encoder.keypoints": 32}),  # UR5
    "round 2 with shifts of up to 12 pixels": ("", {**ROUND_2, "train.augment_shift": 12}),  # UR5
    "before the recipe": ("plain", {}),
    "paper": ("paper", {}),
    "round 3 for 130 epochs": ("", {**ROUND_3, "train.num_epochs": 130}),  # at T = 4, as many steps as 100 at T = 3
    RECIPE: ("", {}),
    STATES_AFTER_ACTIONS: ("", {"model.plate.state_sees_action": True}),
}
# Round 4's candidates change round 3: each is paired with it; round 5's change the recipe.
PAIRED_WITH = {**dict.fromkeys(["round 3 for 130 epochs", RECIPE], ROUND_3_NAME), STATES_AFTER_ACTIONS: RECIPE}


def baseline(variant: str) -> str | None:
    """The row a variant's SR is paired with: round 2, round 3 for round 4's candidates, none for round 2."""
    return None if variant == BASELINE else PAIRED_WITH.get(variant, BASELINE)


def config_module(name: str):
    """configs/<name>.py, loaded as a module."""
    spec = importlib.util.spec_from_file_location(name, ROOT / "configs" / f"{name}.py")
    module = importlib.util.module_from_spec(spec)
    spec.loader.exec_module(module)
    return module


def row_config(world: str, variant: str, root: str):
    """One row's config: configs/<world's file>.py in the variant's config variant, with the world's and the variant's
    overrides, one seed and data.root = root. A ValueError names a pairing that cannot be built (the UR5 configs have
    no :plain or :paper variant)."""
    name, world_overrides = WORLDS[world]
    config_variant, overrides = VARIANTS[variant]
    module = config_module(name)
    if config_variant and not inspect.signature(module.get_config).parameters:
        raise ValueError(f"variant {variant!r} needs configs/{name}.py:{config_variant}; that config has no variants")
    config = module.get_config(config_variant) if config_variant else module.get_config()
    config.update_from_flattened_dict({**world_overrides, **overrides, "train.num_seeds": 1, "data.root": root})
    return config


def run(world: str, variant: str, workdir: Path, root: str) -> tuple[dict, dict]:
    """Train (or reuse) one row: its validation SR and test SR with the bootstrap interval over test videos, and
    what a paired difference needs (the validation and test plans, the data and the seed). root: config.data.root,
    the CrossTask release of the real-annotation worlds."""
    config = row_config(world, variant, root)
    data = load_datasets(config.data)
    results_path = workdir / "train_results.json"
    if not results_path.exists():
        train_and_evaluate(config, workdir, data)
    model = make_model(config, data.train.num_actions)
    best = trained(model, restore(config, model, data, workdir, "best"))
    plans = {split: planning.plan_set(best.model, best.seeds[0], getattr(data, split),
                                      batch_size=config.train.eval_batch_size) for split in SPLITS}  # fmt: skip
    val = json.loads(results_path.read_text())["val"]
    test = data.test
    (row,), _ = metrics.planner_table({variant: plans["test"]}, test.actions, [], groups=test.video, seed=config.seed)
    row = {"world": world, "variant": variant, "val_sr": val["sr"], "test_sr": row["sr"],
           "test_sr_interval": row["sr_interval"], "best_step": best.step,
           "step_accuracy": metrics.step_accuracy(plans["test"], test.actions)}  # fmt: skip
    return row, {"plans": plans, "data": data, "seed": config.seed}


def paired_differences(rows: dict[str, dict], runs: dict[str, dict]) -> None:
    """Each row's validation and test SR minus its baseline's on the same resamples of that split's videos, set in the
    row, for the rows whose baseline ran (all runs are of one world)."""
    first = next(iter(runs.values()))
    comparisons = [(name, baseline(name)) for name in runs if baseline(name) in runs]
    for split in SPLITS:
        windows, plans = getattr(first["data"], split), {name: run["plans"][split] for name, run in runs.items()}
        _, differences = metrics.planner_table(
            plans, windows.actions, comparisons, groups=windows.video, seed=first["seed"]
        )
        for difference in differences:
            row = rows[difference["method"]]
            row[f"{split}_sr_minus_baseline"] = difference["sr"]
            row[f"{split}_sr_minus_baseline_interval"] = difference["sr_interval"]
            row[f"{split}_paired_sr"] = rows[baseline(difference["method"])][f"{split}_sr"]  # the pair in this pairing


def recorded(earlier: dict | None, row: dict, pair_ran: bool) -> dict:
    """What the table keeps of a row run this time: the new run where it was paired this time (or has no record
    yet); else the earlier record, with the pairing it was recorded in (this run served as another row's pair, and
    that row names the SRs it was paired with)."""
    return row if pair_ran or earlier is None else earlier


def validation_summary(rows: list[dict]) -> list[dict]:
    """Each variant's validation SR minus its baseline's, over the worlds where both ran: the mean and the worst world
    (how a lever's value is chosen across worlds, on validation)."""
    val_sr = {(r["world"], r["variant"]): r["val_sr"] for r in rows}
    differences: dict[str, dict[str, float]] = {}
    for r in rows:
        if (r["world"], baseline(r["variant"])) in val_sr:
            paired = r.get("val_paired_sr", val_sr[r["world"], baseline(r["variant"])])  # the pairing's own, if named
            differences.setdefault(r["variant"], {})[r["world"]] = r["val_sr"] - paired
    return [
        {"variant": variant, "paired_with": baseline(variant), "worlds": list(by_world),
         "mean": sum(by_world.values()) / len(by_world), "worst": min(by_world.values())}
        for variant, by_world in differences.items()
    ]  # fmt: skip


def difference(r: dict, split: str) -> str:
    """A row's SR on `split` minus the baseline's, paired, with its interval ("" for the baseline, and for a row run
    before the script measured it)."""
    if f"{split}_sr_minus_baseline" not in r:
        return ""
    d, (low, high) = r[f"{split}_sr_minus_baseline"], r[f"{split}_sr_minus_baseline_interval"]
    return f"{100 * d:+.1f} [{100 * low:+.1f}, {100 * high:+.1f}]"


def markdown_row(r: dict) -> str:
    """One row of the ablation table."""
    low, high = r["test_sr_interval"]
    val_difference, test_difference = (difference(r, split) for split in SPLITS)
    steps = r.get("step_accuracy")  # rows run before the script measured it have none
    last = f"{100 * steps['last_after_right']:.1f} / {100 * steps['last_after_wrong']:.1f}" if steps else ""
    test_sr = f"{100 * r['test_sr']:.1f} [{100 * low:.1f}, {100 * high:.1f}]"
    pair = baseline(r["variant"]) or ""
    if "val_paired_sr" in r:  # the pair's SRs in this pairing, where its own row is another run
        pair += f" ({100 * r['val_paired_sr']:.1f} / {100 * r['test_paired_sr']:.1f})"
    return (
        f"| {r['world']} | {r['variant']} | {pair} | {100 * r['val_sr']:.1f} "
        f"| {val_difference} | {test_sr} | {test_difference} | {last} |"
    )


def to_markdown(rows: list[dict]) -> str:
    lines = [
        "# The training recipe's ablation",
        "",
        "Greedy planning, one seed, the checkpoint with the best validation SR. Test SR: value [95% bootstrap interval "
        "over test videos]; minus the paired row's (on validation and on test): the paired difference on the same "
        "resamples of that split's videos; where the paired row names two numbers, they are its validation / test "
        "SR in that pairing (it ran again for it; its own row is its first run). The recipe is chosen on validation "
        "SR, never on test.",
        "",
        "| world | variant | paired with | validation SR % | validation SR minus the paired row's, points | test SR % "
        "| test SR minus the paired row's, points | test accuracy % of the last step, after a right / a wrong step "
        "before |",
        "| --- | --- | --- | --- | --- | --- | --- | --- |",
    ]
    lines += [markdown_row(r) for r in rows]
    lines += [
        "",
        "Validation SR minus the paired row's, over the worlds where both ran (points):",
        "",
        "| variant | paired with | worlds | mean | worst world |",
        "| --- | --- | --- | --- | --- |",
    ]
    for s in validation_summary(rows):
        worlds = ", ".join(s["worlds"])
        lines.append(
            f"| {s['variant']} | {s['paired_with']} | {worlds} | {100 * s['mean']:+.1f} | {100 * s['worst']:+.1f} |"
        )
    return "\n".join(lines) + "\n"


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter)
    parser.add_argument("--worlds", nargs="+", default=["synthetic_t3", "real_annotations_t3"], choices=list(WORLDS))
    parser.add_argument("--variants", nargs="+", default=list(VARIANTS), choices=list(VARIANTS))
    parser.add_argument("--workdir", type=Path, default=Path("workdirs/recipe"))
    parser.add_argument("--root", default="", help="DATA_ROOT holding crosstask_release/, for real_annotations_*")
    args = parser.parse_args()
    path = RESULTS / "recipe.json"
    earlier = json.loads(path.read_text()) if path.exists() else []
    rows = {(r["world"], r["variant"]): r for r in earlier if r["world"] in WORLDS and r["variant"] in VARIANTS}
    variants = list(dict.fromkeys([*filter(None, map(baseline, args.variants)), *args.variants]))  # and their pairs
    for world in args.worlds:  # refuse a pairing that cannot be built before training any row
        for variant in variants:
            row_config(world, variant, args.root)
    for world in args.worlds:  # rows of other worlds and variants stay as an earlier run wrote them
        fresh, runs = {}, {}
        for variant in variants:
            slug = re.sub(r"[^a-z0-9]+", "_", variant).strip("_")
            fresh[variant], runs[variant] = run(world, variant, args.workdir / world / slug, args.root)
            print(markdown_row(fresh[variant]), flush=True)
        paired_differences(fresh, runs)
        for variant, row in fresh.items():
            rows[world, variant] = recorded(rows.get((world, variant)), row, pair_ran=baseline(variant) in runs)
    order = {key: i for i, key in enumerate((w, v) for w in WORLDS for v in VARIANTS)}
    rows = [rows[key] for key in sorted(rows, key=lambda key: order.get(key, len(order)))]
    RESULTS.mkdir(exist_ok=True)
    path.write_text(json.dumps(rows, indent=2) + "\n")
    (RESULTS / "recipe.md").write_text(to_markdown(rows))
    print(to_markdown(rows))


if __name__ == "__main__":
    main()
