"""The base config every configs/*.py starts from: the paper's settings, one comment per field."""

import dataclasses

import ml_collections

from plate_jax.data import synthetic, ur5
from plate_jax.envs import reacher


def base_config() -> ml_collections.ConfigDict:
    c = ml_collections.ConfigDict()
    c.seed = 0  # parameter init, dropout and batch order

    c.data = ml_collections.ConfigDict()
    c.data.source = "crosstask"  # crosstask: a release on disk; synthetic: the built-in procedural-video world;
    #                              real_annotations: a release's annotations with generated features; ur5
    c.data.root = ""  # crosstask, real_annotations: DATA_ROOT holding crosstask_release/ (and crosstask_features/)
    c.data.features_dir = ""  # crosstask: features folder when not DATA_ROOT/crosstask_features
    c.data.cache_dir = ""  # synthetic: worlds are generated here on first use ("": $PLATE_JAX_CACHE, else
    #                         ~/.cache/plate-jax; a relative path is taken from the current directory)
    c.data.world = dataclasses.asdict(synthetic.WorldConfig())  # synthetic: tasks, steps, videos, variation
    c.data.features = dataclasses.asdict(synthetic.FeatureConfig())  # synthetic: feature weights, gap, noise
    c.data.ur5 = dataclasses.asdict(ur5.UR5Config())  # ur5: demonstrations, episodes, image size, appearances
    c.data.reacher = dataclasses.asdict(reacher.ReacherConfig())  # ur5: the box, step size, noise, success radius
    c.data.vocabulary = "merged"  # merged: 105 shared step names (paper); task_specific: 133 classes (official code)
    c.data.horizon = 3  # T, the number of actions to plan
    c.data.delta = 2.0  # seconds of features averaged into one observation
    c.data.jitter = 0  # training windows: views with the observations shifted by +-1 .. +-jitter seconds; training
    #                    draws each observation from one of them (or the unshifted window) at random
    c.data.split = "random"  # random (paper: 70/30 per task) | official (videos_val.csv) | file
    c.data.split_seed = 0  # the random split's and the validation carve-out's seed
    c.data.test_fraction = 0.3  # random split: share of each task's videos in test
    c.data.val_fraction = 0.1  # share of each task's training videos held out for model selection
    c.data.train_file = ""  # file split: JSON [{vid, task}] or CSV task,vid (empty: every non-test video)
    c.data.test_file = ""  # file split: as train_file

    c.model = ml_collections.ConfigDict()
    c.model.kind = "plate"  # plate: the Planning Transformer; ddn: the DDN-style MLP baseline (models.ddn)
    c.model.encoder = ml_collections.ConfigDict()  # f(o_t, o_g), shared by every kind (models.encoders)
    c.model.encoder.kind = "mlp"  # mlp for feature vectors, conv for images
    c.model.encoder.hidden = 64  # the encoder's hidden Dense layer
    c.model.encoder.state_dim = 32  # L_s, the latent state size
    c.model.encoder.whiten = 0  # mlp: principal directions each observation is whitened onto, at most its width (0:
    #                             a layer norm instead)
    c.model.encoder.keypoints = 0  # conv: the last feature map read out as this many spatial-softmax keypoints (0:
    #                                flattened)
    c.model.encoder.chromaticity = False  # conv: each pixel divided by its brightness, so shading is taken out
    c.model.plate = ml_collections.ConfigDict()  # PlanningTransformer's fields (models.plate)
    c.model.plate.d_model = 128  # transformer width (the paper's 137 = 32 + 105 is not divisible by 8 heads)
    c.model.plate.num_layers = 8  # transformer blocks
    c.model.plate.num_heads = 8  # attention heads
    c.model.plate.mlp_dim = 512  # hidden width of each block's MLP
    c.model.plate.dropout = 0.1  # attention and residual dropout
    c.model.plate.state_noise = 0.0  # training: Gaussian noise of this std on the states s_2.. fed to the transformer
    c.model.plate.state_inputs = "observed"  # the states s_2.. fed in training: observed f(o_t, o_g) (paper) or the
    #                                          model's own predictions, as planning feeds them
    c.model.plate.goal_input = False  # every token also carries the goal state s_g = f(o_g, o_g) (the paper's Fig. 2)
    c.model.plate.state_sees_action = False  # the state head also reads a_t: the paper's g(s_{t+1} | s_t, a_t, s_g)
    c.model.ddn = ml_collections.ConfigDict()  # DDN's fields (models.ddn)
    c.model.ddn.hidden = 256  # hidden width of the policy and dynamics MLPs (two hidden layers each)

    c.loss = ml_collections.ConfigDict()
    c.loss.state_weight = 1.0  # weight of sum_t ||s_hat_{t+1} - s_{t+1}||_2
    c.loss.action_weight = 1.0  # weight of sum_t CE(logits_t, a_t)
    c.loss.state_target_gradient = True  # the gradient also flows into the state target f(o_{t+1}, o_g)
    c.loss.label_smoothing = 0.0  # the action loss against targets smoothed by this much

    c.train = ml_collections.ConfigDict()
    c.train.num_epochs = 200  # paper
    c.train.batch_size = 64  # global batch, split over devices
    c.train.num_seeds = 1  # S independent seeds (config.seed, +1, ...) trained in one vmapped step
    c.train.seed_chunk = 0  # seeds vmapped together: 0 = all S; k = chunks of k, one after another in the step
    c.train.learning_rate = 1e-4  # the peak learning rate (paper: 1e-4, constant)
    c.train.optimizer = "adam"  # adam (paper) | adamw: decoupled weight decay on the kernels
    c.train.weight_decay = 0.0  # adamw: the decay
    c.train.schedule = "constant"  # constant (paper) | cosine: linear warm-up, then cosine decay to 0
    c.train.warmup_epochs = 0  # cosine: epochs of linear warm-up
    c.train.ema_decay = 0.0  # plan with a moving average of the parameters, of this decay per step (0: off)
    c.train.num_devices = 0  # data-parallel devices: 0 = all devices of all processes; N = the first N (one process)
    c.train.eval_every = 10  # validate (and offer the best checkpoint) every this many epochs
    c.train.select_on = "sr"  # the validation metric that picks the best checkpoint: sr | accuracy | miou |
    #                           open_loop_success (ur5: greedy plans executed on data.ur5.num_val_episodes episodes)
    c.train.log_every = 50  # log training metrics every this many steps
    c.train.keep_checkpoints = 3  # latest checkpoints kept besides the best
    c.train.eval_batch_size = 1024  # planning batch for validation and test
    c.train.augment_shift = 0  # images: shift each training window by up to this many pixels (0: off)
    c.train.augment_colour = False  # images: permute, scale and offset each training window's colour channels
    c.train.augment_tone = False  # images: map each training window's channels by random tone curves
    c.train.augment_shadow = False  # images: darken one side of a random line in each training window
    c.train.feature_noise = 0.0  # features: Gaussian noise, times each observation's standard deviation
    c.train.feature_dropout = 0.0  # features: each input feature dropped with this probability
    c.train.action_dropout = 0.0  # PlaTe: each previous action fed to the transformer hidden with this probability

    c.distributed = ml_collections.ConfigDict()  # several processes (plate_jax.distributed); empty: the environment's
    c.distributed.coordinator_address = ""  # host:port of process 0 (else JAX_COORDINATOR_ADDRESS, SLURM, Open MPI)
    c.distributed.num_processes = 0  # 0: JAX_NUM_PROCESSES or the scheduler's count
    c.distributed.process_id = -1  # -1: JAX_PROCESS_ID or the scheduler's rank

    c.eval = ml_collections.ConfigDict()
    c.eval.beam_sizes = (1, 3, 5, 10)  # PlaTe is planned at each; the largest is the headline beam
    c.eval.prior_weights = (0.25, 0.5, 1.0, 2.0)  # transition-prior weights tried; the best on validation SR is used
    c.eval.max_discrepancies = (0.5, 1.0, 2.0, 4.0)  # discrepancy bounds (nats) tried; likewise chosen on validation
    c.eval.ddn = True  # train (or resume) the DDN baseline with the same loop into WORKDIR/ddn and evaluate it
    c.eval.task_top_ks = (1, 3)  # task-aware search over the top k tasks of a task classifier (1: hard constraint)
    c.eval.readouts = True  # the ridge and MLP read-outs of the actions from (o_1, o_g) (plate_jax.readouts)
    c.eval.ridge_alphas = (1e-3, 3e-3, 1e-2, 3e-2, 0.1, 0.3, 1.0, 3.0, 10.0)  # penalty / N, chosen on validation SR
    c.eval.mlp = ml_collections.ConfigDict()  # the MLP read-out (readouts.fit_mlp), early-stopped on validation SR
    c.eval.mlp.hidden = 512
    c.eval.mlp.dropout = 0.5
    c.eval.mlp.learning_rate = 1e-3
    c.eval.mlp.weight_decay = 1e-2
    c.eval.mlp.batch_size = 64
    c.eval.mlp.max_epochs = 100
    c.eval.mlp.patience = 10
    c.eval.miou_batch_size = 256  # batch of the per-batch mIoU (PlaTe's table; the number depends on it)
    c.eval.num_resamples = 1000  # bootstrap resamples of test videos (windows of one video are drawn together)
    c.eval.level = 0.95  # confidence level of the intervals
    c.eval.num_examples = 6  # test samples in the qualitative figure
    return c


VARIANTS = ("", "plain", "paper")  # configs/FILE.py:VARIANT: "" the recipe; plain: its levers off; paper


def recipe(c: ml_collections.ConfigDict, *, num_epochs: int) -> ml_collections.ConfigDict:
    """The training recipe for feature worlds (chosen on validation SR in four rounds: experiments/recipe.py). Round
    1: each observation whitened onto its top 128 principal directions, the model fed its own predicted states in
    training as in planning, AdamW with decoupled weight decay, a cosine schedule after a short warm-up at a peak of
    1e-3, and label smoothing; temporal jitter of the training windows (data.jitter) lowered validation SR once the
    inputs were whitened, and is off. Round 2: a wider encoder (hidden 256) and state (128), the state loss at weight
    0.1, so that the state keeps what the actions need rather than what is easy to predict, and Gaussian noise on the
    training features (half of each observation's standard deviation; after whitening, a ridge-like penalty on the
    directions of little variance). Round 3: action dropout 0.25, each previous action fed to the transformer hidden
    in training, so that a wrong step does not drag the next one with it (the rate with the best worst world of
    validation SR across nine feature worlds). Round 4: the goal state in every token (the paper's Fig. 2), so that
    the last steps see where the plan must end (validation SR higher on five of six feature worlds)."""
    c.model.encoder.whiten = 128
    c.model.encoder.hidden = 256
    c.model.encoder.state_dim = 128
    c.loss.state_weight = 0.1
    c.train.feature_noise = 0.5
    c.model.plate.state_inputs = "predicted"
    c.train.num_epochs = num_epochs
    c.train.learning_rate = 1e-3
    c.train.optimizer = "adamw"
    c.train.weight_decay = 0.5
    c.train.schedule = "cosine"
    c.train.warmup_epochs = 5
    c.loss.label_smoothing = 0.1
    c.train.action_dropout = 0.25
    c.model.plate.goal_input = True
    return c


def _variant(c: ml_collections.ConfigDict, variant: str, *, num_epochs: int) -> ml_collections.ConfigDict:
    """Variant "": the recipe for `num_epochs`; "plain": Adam at 1e-3, constant, for `num_epochs`, and none of the
    recipe's levers (the settings before it); "paper": the paper's settings (Adam, 1e-4, constant, 200 epochs, a
    layer norm on each observation: base_config's fields as they are)."""
    if variant not in VARIANTS:
        raise ValueError(f"config variant must be one of {VARIANTS} (configs/FILE.py:VARIANT), got {variant!r}")
    if variant == "plain":
        c.train.num_epochs, c.train.learning_rate = num_epochs, 1e-3
        return c
    return c if variant == "paper" else recipe(c, num_epochs=num_epochs)


def crosstask_config(horizon: int, variant: str = "") -> ml_collections.ConfigDict:
    """A CrossTask download (configs/crosstask_t*.py; needs --config.data.root), in a variant of _variant: the recipe
    for 40 epochs, as the real-annotation world of the same size, or the paper's settings."""
    c = base_config()
    c.data.source = "crosstask"
    c.data.horizon = horizon
    c.train.eval_every = 5
    return _variant(c, variant, num_epochs=40)


def synthetic_config(horizon: int, variant: str = "") -> ml_collections.ConfigDict:
    """The built-in procedural-video world (configs/synthetic_t*.py), in a variant of _variant."""
    c = base_config()
    c.data.source = "synthetic"
    c.data.horizon = horizon
    return _variant(c, variant, num_epochs=100)  # about 3,100 steps at batch 64


def real_annotations_config(horizon: int, variant: str = "") -> ml_collections.ConfigDict:
    """CrossTask's real annotations (--config.data.root=DATA_ROOT holding crosstask_release/) with generated
    features (configs/real_annotations_t*.py), in a variant of _variant."""
    c = base_config()
    c.data.source = "real_annotations"
    c.data.horizon = horizon
    c.train.eval_every = 5
    return _variant(c, variant, num_epochs=40)  # about 6,000 steps at batch 64, as many as the synthetic configs take


def ur5_config(horizon: int) -> ml_collections.ConfigDict:
    """The simulated UR5 reaching benchmark (configs/ur5_t*.py): rendered images, the conv encoder."""
    c = base_config()
    c.data.source = "ur5"
    c.data.horizon = horizon
    c.model.encoder.kind = "conv"  # 128x128 RGB start / current and goal images
    c.train.num_epochs = 40  # about 1,160 steps at batch 64 on 1,861 windows (T = 3)
    c.train.learning_rate = 1e-3
    c.train.eval_every = 5
    c.train.eval_batch_size = 256  # 256 windows of 4-5 images
    c.train.augment_shift = 6  # without augmentation the encoder memorises the 100 training appearances
    c.train.augment_colour = True
    c.loss.state_weight = 0.1  # at 1.0 the image states collapse to one point and planning stays at the majority plan
    c.train.seed_chunk = 1  # several seeds: vmapped, the convolutions become slower grouped ones on CPU (benchmarks/)
    return c
