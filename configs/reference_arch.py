"""The official PyTorch code's architecture (Jiankai-Sun/plate-pytorch), to compare speed on one machine: width
1028, 1 head, 8 layers, MLP 4112, 133 task-specific classes, a 4-value state; 102.2 M parameters here (the official
model has 101.8 M: its state is pooled, ours comes from the learned encoder on 3200-d features). Batch 90, as there.
Data and training otherwise as configs/real_annotations_t3.py:paper (CrossTask's annotations, generated features),
for 40 epochs.

    python -m benchmarks.train_throughput      # samples/s at batch 90, 256 and 1,024
    python -m benchmarks.plan_throughput       # plans/s
    python -m benchmarks.official_comparison   # beside the official code's train step, timed in the same run
    python train.py --config configs/reference_arch.py --config.data.root=DATA_ROOT --workdir workdirs/reference_arch

Expected on our 2-core CPU: about 60-75 samples/s at batch 90, so a 40-epoch run takes about 1.5 hours. It is here for
speed, not accuracy: the paper's model is 8 heads of width 128 (configs/crosstask_t3.py).
"""

from plate_jax.config import real_annotations_config


def get_config():
    c = real_annotations_config(horizon=3, variant="paper")
    c.train.num_epochs = 40
    c.data.vocabulary = "task_specific"  # 133 classes, step names never merged
    c.model.plate.update(d_model=1028, num_heads=1, num_layers=8, mlp_dim=4112)
    c.model.encoder.state_dim = 4
    c.train.batch_size = 90
    return c
