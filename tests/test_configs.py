"""Every configs/*.py loads in each of its variants, and a variant is what it says."""

import importlib.util
from pathlib import Path

import pytest

from plate_jax.data import cache_root, load_datasets

CONFIGS = Path(__file__).resolve().parents[1] / "configs"
FEATURE_WORLDS = ["synthetic_t3", "synthetic_t4", "real_annotations_t3", "real_annotations_t4", "crosstask_t3",
                  "crosstask_t4"]  # fmt: skip


def get_config(name: str, *args):
    spec = importlib.util.spec_from_file_location(name, CONFIGS / f"{name}.py")
    module = importlib.util.module_from_spec(spec)
    spec.loader.exec_module(module)
    return module.get_config(*args)


@pytest.mark.parametrize("name", FEATURE_WORLDS)
def test_variants_of_the_feature_world_configs(name):
    paper, recipe = get_config(name, "paper"), get_config(name)
    assert (paper.train.optimizer, paper.train.learning_rate, paper.train.schedule, paper.train.num_epochs) == (
        "adam", 1e-4, "constant", 200)  # fmt: skip
    assert (paper.model.encoder.whiten, paper.model.plate.state_inputs, paper.data.jitter) == (0, "observed", 0)
    assert (recipe.train.optimizer, recipe.train.schedule, recipe.data.jitter) == ("adamw", "cosine", 0)
    assert (recipe.model.encoder.whiten, recipe.model.plate.state_inputs) == (128, "predicted")
    encoder = lambda c: (c.model.encoder.hidden, c.model.encoder.state_dim, c.loss.state_weight)  # noqa: E731
    assert encoder(recipe) == (256, 128, 0.1) and encoder(paper) == (64, 32, 1.0)  # the paper's f and loss
    plain = get_config(name, "plain")  # the recipe's epochs and peak rate, none of its levers
    assert (plain.train.optimizer, plain.train.schedule, plain.train.learning_rate) == ("adam", "constant", 1e-3)
    assert (plain.model.encoder.whiten, plain.data.jitter, plain.train.num_epochs) == (0, 0, recipe.train.num_epochs)
    assert recipe.data.horizon == paper.data.horizon == int(name[-1])
    assert (recipe.train.action_dropout, plain.train.action_dropout, paper.train.action_dropout) == (0.25, 0.0, 0.0)
    goal_input = lambda c: c.model.plate.goal_input  # noqa: E731
    assert (goal_input(recipe), goal_input(plain), goal_input(paper)) == (True, False, False)
    with pytest.raises(ValueError, match=r"config variant must be one of .* got 'papr'"):
        get_config(name, "papr")


@pytest.mark.parametrize("name", [p.stem for p in sorted(CONFIGS.glob("*.py"))])
def test_every_config_loads(name):
    config = get_config(name)
    assert config.data.horizon in (3, 4) and config.model.kind == "plate"


@pytest.mark.parametrize(("name", "message"), [
    ("real_annotations_t3", r"the real-annotation configs need --config.data.root=DATA_ROOT: .*crosstask_release"),
    ("crosstask_t3", r"the CrossTask configs need --config.data.root=DATA_ROOT: .*crosstask_features"),
])  # fmt: skip
def test_the_release_configs_say_how_to_get_the_release(name, message, tmp_path):
    config = get_config(name)
    with pytest.raises(ValueError, match=message):
        load_datasets(config.data)
    config.data.root = str(tmp_path)  # a folder without the release: named, with the same help
    with pytest.raises(FileNotFoundError, match=rf"no CrossTask release under {tmp_path}.*{message}"):
        load_datasets(config.data)


def test_the_world_cache_is_one_place_whatever_the_directory(monkeypatch, tmp_path):
    monkeypatch.delenv("PLATE_JAX_CACHE", raising=False)
    monkeypatch.chdir(tmp_path)
    assert get_config("synthetic_t3").data.cache_dir == ""
    assert cache_root() == Path.home() / ".cache" / "plate-jax"
    monkeypatch.setenv("PLATE_JAX_CACHE", str(tmp_path / "worlds"))
    assert cache_root() == tmp_path / "worlds"
    assert cache_root("elsewhere") == Path("elsewhere")  # an explicit config.data.cache_dir wins
