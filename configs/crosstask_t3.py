"""PlaTe on CrossTask, T = 3: the paper's transformer (8 layers, 8 heads) with the recipe (plate_jax.config.recipe:
encoder hidden 256, state 128, action dropout 0.25, the goal state in every token, ...), 40 epochs; `:paper` is the
paper's model and training (L_s = 32; Table I: Adam 1e-4, 200 epochs).

    python train.py --config configs/crosstask_t3.py --workdir workdirs/crosstask_t3 --config.data.root=DATA_ROOT
    python evaluate.py --config configs/crosstask_t3.py --workdir workdirs/crosstask_t3 --config.data.root=DATA_ROOT

DATA_ROOT holds crosstask_release/ and crosstask_features/ as CrossTask's zips unpack. The paper reports, on the real
features, SR / accuracy / mIoU (per batch) = 16.00 / 36.17 / 65.91 %.
"""

from plate_jax.config import crosstask_config


def get_config(variant: str = ""):
    """variant (--config FILE.py:VARIANT): "" the recipe, "plain" its levers off, or "paper" the paper's training."""
    return crosstask_config(horizon=3, variant=variant)
