"""The official PyTorch code's train step and planning, timed on random input; one JSON line on stdout.

    /work/torch-venv/bin/python benchmarks/official_torch_step.py --official /work/plate-pytorch [--steps 10]
        [--warmup 2] [--batch-size 90] [--horizon 3] [--threads 2] [--plan-horizons 3 4] [--plan-batch 10]
        [--plan-calls 3]

Run by benchmarks/official_comparison.py under a separate torch virtual environment (that module's docstring says
how to make it and how to get the official checkout, Jiankai-Sun/plate-pytorch). Nothing of the official code is
copied here: its checkout is put on sys.path and `model.model_lib.BC_MODEL` is imported from it. Its arguments are
read from the checkout too: train_gpt.py's argparse definitions (the module-level `parser` statements, run alone),
parsed with srun.sh's command line, then main()'s `if args.dataset == 'crosstask':` overrides (max_traj_len =
MAX_TRAJ_LEN, set here to the horizon; 133 classes; ...). `.cuda()` (torch.Tensor and nn.Module) is patched to the
identity, so the model runs on the CPU as written.

Input has the shapes the official loader yields for CrossTask (data_utils/data_loader_frames.py): features cut to
their first 1,024 dims, 2 frames per step, so [B, 2T, 1024] float32, and labels [B, T + 1, 1] (float, as there), of
which the train loop keeps the first T. Random values: speed does not depend on them. The inputs the CrossTask path
never reads (boxes, box categories, RoI features) are passed as None.

Train step, as train_gpt.py's train(): model.train() (dropout on), model.zero_grad(), forward, CrossEntropyLoss over
[B*T, 133] plus the model's state loss, loss.item(), optimizer.zero_grad(), backward, clip_grad_norm_ at
args.clip_gradient, SGD step (momentum, lr and weight decay from the parsed arguments). Not timed: data loading and
the per-step accuracy metrics the script computes on the CPU. samples/s = batch / step seconds: the median over
`steps` steps after `warmup` steps, with the min and max.

Planning, as train_gpt.py's validate(): model.base.model_get_action under torch.no_grad(), the model left in train
mode (validate() never calls model.eval()), search_method 'beam'. Its beam_decode decodes one sample at a time, so a
call on a batch of `plan-batch` samples is that many one-at-a-time plans after a shared pooling of the features;
batch 1 itself fails in the official code (`.squeeze()` drops the batch axis, model_lib.py:235, then the torch.cat at
:256 gets 2 and 3 dims). plans/s = plan-batch / call seconds, the median over `plan-calls` calls after one warm-up.
Each horizon builds its own model (max_traj_len = T sets the decoder's block size), with random weights.
"""

import argparse
import ast
import json
import platform
import shlex
import statistics
import sys
import time
from pathlib import Path

import numpy as np
import torch


def official_args(checkout: Path, horizon: int) -> argparse.Namespace:
    """train_gpt.py's arguments as srun.sh runs it, with main()'s CrossTask overrides, all read from the checkout."""
    tree = ast.parse((checkout / "train_gpt.py").read_text())

    def is_parser_statement(node) -> bool:
        if isinstance(node, ast.FunctionDef):
            return node.name == "str2bool"
        if isinstance(node, ast.Assign):
            return any(isinstance(t, ast.Name) and t.id == "parser" for t in node.targets)
        return (
            isinstance(node, ast.Expr)
            and isinstance(node.value, ast.Call)
            and isinstance(node.value.func, ast.Attribute)
            and isinstance(node.value.func.value, ast.Name)
            and node.value.func.value.id == "parser"
        )

    namespace = {"argparse": argparse}
    exec(compile(ast.Module([n for n in tree.body if is_parser_statement(n)], []), "train_gpt.py", "exec"), namespace)
    command = (checkout / "srun.sh").read_text().replace("\\\n", " ")
    words = shlex.split(command)
    args = namespace["parser"].parse_args(words[words.index("train_gpt.py") + 1 :])

    main = next(n for n in tree.body if isinstance(n, ast.FunctionDef) and n.name == "main")
    crosstask = next(
        n
        for n in ast.walk(main)
        if isinstance(n, ast.If)
        and isinstance(n.test, ast.Compare)
        and any(isinstance(c, ast.Constant) and c.value == "crosstask" for c in n.test.comparators)
    )
    exec(compile(ast.Module(crosstask.body, []), "train_gpt.py", "exec"), {"args": args, "MAX_TRAJ_LEN": horizon})
    return args


def default_horizon(checkout: Path) -> int:
    """train_gpt.py's MAX_TRAJ_LEN."""
    for node in ast.parse((checkout / "train_gpt.py").read_text()).body:
        if isinstance(node, ast.Assign) and any(getattr(t, "id", None) == "MAX_TRAJ_LEN" for t in node.targets):
            return ast.literal_eval(node.value)
    raise ValueError("no MAX_TRAJ_LEN in train_gpt.py")


def build_model(checkout: Path, horizon: int):
    from model.model_lib import BC_MODEL  # the official checkout, on sys.path

    args = official_args(checkout, horizon)
    torch.manual_seed(0)
    model = BC_MODEL(args).cuda()  # .cuda() is the identity here
    return args, model


def random_input(batch_size: int, horizon: int, num_classes: int, seed: int = 0):
    generator = torch.Generator().manual_seed(seed)
    features = torch.randn(batch_size, 2 * horizon, 1024, generator=generator)
    labels = torch.randint(0, num_classes, (batch_size, horizon + 1, 1), generator=generator).float()
    return features, labels


def rates(count: int, seconds: list[float]) -> dict:
    return {
        "median_seconds": statistics.median(seconds),
        "min_seconds": min(seconds),
        "max_seconds": max(seconds),
        "per_second": count / statistics.median(seconds),
        "per_second_min": count / max(seconds),
        "per_second_max": count / min(seconds),
        "seconds": seconds,
    }


def time_train(checkout: Path, batch_size: int, horizon: int, steps: int, warmup: int) -> dict:
    args, model = build_model(checkout, horizon)
    optimizer = torch.optim.SGD(model.parameters(), momentum=args.momentum, lr=args.lr, weight_decay=args.weight_decay)
    criterion = torch.nn.CrossEntropyLoss()
    features, labels = random_input(batch_size, horizon, args.num_classes)
    model.train()

    def step() -> float:
        model.zero_grad()
        last_action = labels[:, 0]
        video_label = labels[:, : args.max_traj_len]
        output, state_loss = model(features, None, None, video_label, last_action=last_action, roi_feat=None)
        loss = criterion(output.contiguous().view(-1, output.shape[-1]), video_label.contiguous().view(-1).long())
        if args.pred_state_action:
            loss = loss + state_loss
        value = loss.item()
        optimizer.zero_grad()
        loss.backward()
        if args.clip_gradient is not None:
            torch.nn.utils.clip_grad_norm_(model.parameters(), args.clip_gradient)
        optimizer.step()
        return value

    for _ in range(warmup):
        step()
    seconds, losses = [], []
    for _ in range(steps):
        start = time.perf_counter()
        losses.append(step())
        seconds.append(time.perf_counter() - start)
    return {
        "horizon": horizon,
        "batch_size": batch_size,
        "params": sum(p.numel() for p in model.parameters()),
        "warmup_steps": warmup,
        "steps": steps,
        "final_loss": losses[-1],
        **{k.replace("per_second", "samples_per_second"): v for k, v in rates(batch_size, seconds).items()},
        "optimizer": {
            "name": "SGD",
            "momentum": args.momentum,
            "lr": args.lr,
            "weight_decay": args.weight_decay,
            "clip_gradient": args.clip_gradient,
        },
        "args": {
            k: getattr(args, k)
            for k in (
                "dataset",
                "model",
                "gpt_repr",
                "pred_state_action",
                "sa_type",
                "max_traj_len",
                "num_classes",
                "hidden_size",
                "batch_size",
                "search_method",
                "beam_width",
                "epochs",
                "lr_steps",
            )
        },
    }


def time_plan(checkout: Path, batch_size: int, horizon: int, calls: int) -> dict:
    args, model = build_model(checkout, horizon)
    features, labels = random_input(batch_size, horizon, args.num_classes, seed=1)

    def call():
        with torch.no_grad():
            output, _ = model.base.model_get_action(
                features,
                None,
                None,
                labels[:, : args.max_traj_len],
                last_action=labels[:, 0],
                roi_feat=None,
                is_inference=True,
            )
        return output

    output = call()
    seconds = []
    for _ in range(calls):
        start = time.perf_counter()
        call()
        seconds.append(time.perf_counter() - start)
    return {
        "horizon": horizon,
        "batch_size": batch_size,
        "calls": calls,
        "output_shape": list(output.shape),
        "search_method": args.search_method,
        "beam_width": args.beam_width,
        **{k.replace("per_second", "plans_per_second"): v for k, v in rates(batch_size, seconds).items()},
    }


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter)
    parser.add_argument("--official", type=Path, required=True, help="checkout of Jiankai-Sun/plate-pytorch")
    parser.add_argument("--steps", type=int, default=10)
    parser.add_argument("--warmup", type=int, default=2)
    parser.add_argument("--batch-size", type=int, default=90, help="srun.sh's --batch_size")
    parser.add_argument("--horizon", type=int, default=None, help="T (default: train_gpt.py's MAX_TRAJ_LEN)")
    parser.add_argument("--threads", type=int, default=2, help="torch.set_num_threads")
    parser.add_argument("--plan-horizons", type=int, nargs="*", default=[3, 4], help="none: no planning timed")
    parser.add_argument("--plan-batch", type=int, default=10, help="samples per model_get_action call (>= 2)")
    parser.add_argument("--plan-calls", type=int, default=3)
    args = parser.parse_args()
    checkout = args.official.resolve()
    sys.path.insert(0, str(checkout))
    torch.Tensor.cuda = lambda self, *_, **__: self
    torch.nn.Module.cuda = lambda self, *_, **__: self
    torch.set_num_threads(args.threads)
    horizon = args.horizon or default_horizon(checkout)

    # The official module prints while it builds; keep stdout for the one JSON line.
    stdout, sys.stdout = sys.stdout, sys.stderr
    try:
        train = time_train(checkout, args.batch_size, horizon, args.steps, args.warmup)
        plans = [time_plan(checkout, args.plan_batch, t, args.plan_calls) for t in args.plan_horizons]
    finally:
        sys.stdout = stdout
    result = {
        "torch": torch.__version__,
        "python": platform.python_version(),
        "numpy": np.__version__,
        "threads": torch.get_num_threads(),
        "checkout": str(checkout),
        "train": train,
        "plan": plans,
        "plan_note": "model_get_action (beam_decode) plans one sample at a time; it fails at batch 1 "
        "(model_lib.py:235 squeezes the batch axis), so plans/s is timed on a batch of plan-batch samples",
    }
    print(json.dumps(result))


if __name__ == "__main__":
    main()
