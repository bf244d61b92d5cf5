"""What the UR5 planner's states hold: for trained runs of configs/ur5_t*.py and variants of it, on the validation
windows (never test),

- the state head's error (the loss's Euclidean distance, mean over the T steps) fed the observed states (teacher
  forcing, as the paper trains) and fed its own predictions s_1, s_hat_2, .. (open loop, as planning feeds them),
  against a constant (the validation states' mean: how spread the states are) and the copy s_hat_{t+1} = s_t;
- linear probes: a ridge regression, fit on the training windows' observed states, of the fingertip's offset to the
  block (metres, 3-d). Its R^2 on the validation frames' observed states says whether the encoder keeps the scene;
  on the open-loop predictions s_hat_{t+1}, against the true offset after each expert move, whether the state head
  carries it forward; the copy's R^2 (s_t probed for the offset at t + 1) is the bar;
- the action accuracy under teacher forcing with the observed and with the open-loop states, and greedy SR.

    python -m experiments.ur5_states --runs "NAME=WORKDIR" ...

Each run is a workdir that train.py filled (its config.json is the config, the best checkpoint is read). Writes
experiments/results/ur5_states.{json,md}, keeping the rows of runs not given this time.
"""

from __future__ import annotations

import json
from pathlib import Path

import jax
import jax.numpy as jnp
import numpy as np

from experiments import parse_runs
from plate_jax import planning
from plate_jax.data import load_datasets, ur5
from plate_jax.evaluation import restore, trained
from plate_jax.models import make_model
from plate_jax.readouts import ridge_fits
from plate_jax.workdir import recorded_config

PROBE_ALPHA = 1e-4  # the probe's ridge penalty, per window (the states are standardised)
BATCH = 128


def passes(model, variables, obs_BxNxO, actions_BxT):
    """Observed states [B, T+1, S]; the state head's predictions and the action logits fed the observed states and
    fed its own (open loop: position t sees s_1, s_hat_2.., s_hat_t, which T passes of the causal stack give)."""
    states = model.apply(variables, obs_BxNxO, obs_BxNxO[:, -1], method=model.encode)
    prev = jnp.concatenate([jnp.full_like(actions_BxT[:, :1], -1), actions_BxT[:, :-1]], 1)
    goal = states[:, -1]  # f(o_g, o_g)

    def run_stack(inputs_BxTxS):
        hidden, logits, _ = model.apply(variables, inputs_BxTxS, prev, goal, method=model.step)
        return model.apply(variables, hidden, actions_BxT, method=model.next_state), logits

    observed_next, observed_logits = run_stack(states[:, :-1])
    next_states, logits = observed_next, observed_logits
    for _ in range(actions_BxT.shape[1] - 1):
        next_states, logits = run_stack(jnp.concatenate([states[:, :1], next_states[:, :-1]], 1))
    return {"states": states, "observed_next": observed_next, "observed_logits": observed_logits,
            "open_loop_next": next_states, "open_loop_logits": logits}  # fmt: skip


def all_passes(model, variables, windows) -> dict[str, np.ndarray]:
    fn = jax.jit(lambda obs, actions: passes(model, variables, obs, actions))
    chunks = [fn(windows.obs[i : i + BATCH], windows.actions[i : i + BATCH]) for i in range(0, len(windows), BATCH)]
    return {key: np.concatenate([np.asarray(c[key]) for c in chunks]) for key in chunks[0]}


def distance(a, b) -> float:
    return float(np.linalg.norm(a - b, axis=-1).mean())


def r2(predicted_NxD, true_NxD) -> float:
    return float(1 - ((predicted_NxD - true_NxD) ** 2).sum() / ((true_NxD - true_NxD.mean(0)) ** 2).sum())


def probe(train_states_NxS, train_offsets_Nx3):
    """The ridge read-out of the offset from standardised states: a function of states [..., S]."""
    mean, scale = train_states_NxS.mean(0), train_states_NxS.std(0) + 1e-6
    _, kernel, bias = next(ridge_fits((train_states_NxS - mean) / scale, train_offsets_Nx3, [PROBE_ALPHA]))
    return lambda states: ((states - mean) / scale) @ kernel + bias


def measure(workdir: Path, data_cache: dict) -> dict:
    config = recorded_config(workdir)
    key = json.dumps(config.data.to_dict(), sort_keys=True)
    if key not in data_cache:
        data_cache[key] = load_datasets(config.data)
    data = data_cache[key]
    model = make_model(config, data.train.num_actions)
    plate = trained(model, restore(config, model, data, workdir, "best"))
    variables = plate.seeds[0]
    offsets = {}
    for split in ("train", "val"):
        tips, blocks = ur5.window_positions(config.data, split)
        offsets[split] = blocks[:, None] - tips  # [N, T+1, 3]
    train, val = all_passes(model, variables, data.train), all_passes(model, variables, data.val)
    s = val["states"].shape[-1]
    read = probe(train["states"].reshape(-1, s), offsets["train"].reshape(-1, 3))
    target, later = val["states"][:, 1:], offsets["val"][:, 1:].reshape(-1, 3)
    greedy = planning.plan_set(model, variables, data.val, batch_size=BATCH)
    accuracy = lambda logits: float((logits.argmax(-1) == data.val.actions).mean())  # noqa: E731
    return {
        "workdir": str(workdir),
        "checkpoint_step": plate.step,
        "state_weight": config.loss.state_weight,
        "state_target_gradient": config.loss.state_target_gradient,
        "state_inputs": config.model.plate.state_inputs,
        "val_greedy_sr": float((greedy == data.val.actions).all(1).mean()),
        "state_error": {
            "observed inputs": distance(val["observed_next"], target),
            "open loop": distance(val["open_loop_next"], target),
            "constant": distance(target.reshape(-1, s).mean(0), target),
            "copy": distance(val["states"][:, :-1], target),
        },
        "probe_r2": {
            "training states (its fit)": r2(read(train["states"].reshape(-1, s)), offsets["train"].reshape(-1, 3)),
            "observed states": r2(read(val["states"].reshape(-1, s)), offsets["val"].reshape(-1, 3)),
            "open loop": r2(read(val["open_loop_next"].reshape(-1, s)), later),
            "copy": r2(read(val["states"][:, :-1].reshape(-1, s)), later),
        },
        "action_accuracy": {
            "observed inputs": accuracy(val["observed_logits"]),
            "open loop": accuracy(val["open_loop_logits"]),
        },
    }


def markdown(rows: dict) -> str:
    lines = [
        "# What the UR5 planner's states hold",
        "",
        "Validation windows, the best checkpoint of each run (one seed). State error: the state head's Euclidean "
        "distance to the observed next state, mean over the T steps (the states have unit scale: each is a vector of "
        "norm sqrt(S)), fed the observed states and fed its own (open loop), against the validation states' mean "
        "(constant) and the current state (copy). Probe R^2: a ridge read-out of the fingertip's offset to the block, "
        "fit on the training windows' observed states (its fit there beside), applied to the validation observed "
        "states, to the open-loop predictions (against the offset after each expert move) and to the current state "
        "(the same target). `python -m experiments.ur5_states --runs NAME=WORKDIR ...`",
        "",
        "| run | val greedy SR % | state error: observed inputs | open loop | constant | copy | probe R^2: training "
        "states (fit) | observed states | open loop | copy | action accuracy %: observed inputs | open loop |",
        "| --- | --- | --- | --- | --- | --- | --- | --- | --- | --- | --- | --- |",
    ]
    for name, r in rows.items():
        e, p, a = r["state_error"], r["probe_r2"], r["action_accuracy"]
        lines.append(
            f"| {name} | {100 * r['val_greedy_sr']:.1f} | {e['observed inputs']:.3f} | {e['open loop']:.3f} | "
            f"{e['constant']:.3f} | {e['copy']:.3f} | {p['training states (its fit)']:.3f} | "
            f"{p['observed states']:.3f} | {p['open loop']:.3f} | {p['copy']:.3f} | {100 * a['observed inputs']:.1f} | "
            f"{100 * a['open loop']:.1f} |"
        )
    return "\n".join(lines) + "\n"


def main(argv=None) -> None:
    runs, out = parse_runs(__doc__, argv)
    path = out / "ur5_states.json"
    rows = json.loads(path.read_text()) if path.exists() else {}
    data_cache = {}
    for name, workdir in runs.items():
        rows[name] = measure(workdir, data_cache)
        print(name, json.dumps(rows[name]))
    path.write_text(json.dumps(rows, indent=2) + "\n")
    (out / "ur5_states.md").write_text(markdown(rows))
    print(markdown(rows))


if __name__ == "__main__":
    main()
