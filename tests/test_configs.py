"""Every configs/*.py loads in each of its variants, and a variant is what it says."""

import importlib.util
from pathlib import Path

import pytest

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
    paper, recipe = get_config(name, "paper"), get_config(name, "recipe")
    assert (paper.train.optimizer, paper.train.learning_rate, paper.train.schedule, paper.train.num_epochs) == (
        "adam", 1e-4, "constant", 200)  # fmt: skip
    assert (recipe.train.optimizer, recipe.train.schedule, recipe.data.jitter) == ("adamw", "cosine", 1)
    assert recipe.data.horizon == paper.data.horizon == int(name[-1])
    with pytest.raises(ValueError, match=r"config variant must be one of .* got 'papr'"):
        get_config(name, "papr")


@pytest.mark.parametrize("name", [p.stem for p in sorted(CONFIGS.glob("*.py"))])
def test_every_config_loads(name):
    config = get_config(name)
    assert config.data.horizon in (3, 4) and config.model.kind == "plate"
