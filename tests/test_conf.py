"""The schema is the source of truth: Hydra composes the Python tables, typed and checked."""

import dataclasses
import pathlib
import re

import pytest
from hydra import compose, initialize_config_dir
from hydra.core.config_store import ConfigStore
from omegaconf import OmegaConf

from torchrl_varcur.objectives.variants import FORMS, VARIANTS
from torchrl_varcur.trainers.config import ConfigError, to_train_config
from torchrl_varcur.trainers.schema import PPOConfig, TrainConfig

CONF = pathlib.Path(__file__).resolve().parents[1] / "conf"


def composed(*overrides):
    with initialize_config_dir(config_dir=str(CONF), version_base="1.3"):
        return compose("config", overrides=list(overrides))


def test_the_variant_and_form_groups_are_the_python_tables():
    repo = ConfigStore.instance().repo
    assert {name.removesuffix(".yaml") for name in repo["variant"]} == set(VARIANTS)
    assert {name.removesuffix(".yaml") for name in repo["form"]} == set(FORMS)
    assert not (CONF / "variant").exists() and not (CONF / "form").exists()


@pytest.mark.parametrize("name", sorted(VARIANTS))
def test_composing_a_variant_gives_its_table_row(name):
    cfg = to_train_config(composed(f"variant={name}"))
    assert cfg.variant == VARIANTS[name]


@pytest.mark.parametrize("name", sorted(FORMS))
def test_composing_a_form_gives_its_table_row(name):
    cfg = to_train_config(composed(f"form={name}"))
    assert cfg.form == FORMS[name]


@pytest.mark.parametrize("preset", ["fast", "angorapy"])
@pytest.mark.parametrize("env", ["panda_reach", "panda_push", "panda_reach_sparse"])
def test_every_preset_composes_into_the_schema(preset, env):
    cfg = to_train_config(composed(f"ppo={preset}", f"env={env}"))
    assert isinstance(cfg, TrainConfig) and cfg.ppo.name == preset


@pytest.mark.parametrize(
    ("override", "message"),
    [
        ("form.placement=value", "expected one of \\[advantage, reward, objective\\]"),
        ("env.name=PandaSlide", "PandaReachDense"),
        ("cycles=abc", "cycles"),
        ("variant.division=log", "signed_batch_mean"),
    ],
)
def test_typed_fields_refuse_unknown_choices_at_composition(override, message):
    with pytest.raises(Exception) as info:
        composed(override)
    chain, err = [], info.value
    while err is not None:
        chain.append(str(err))
        err = err.__cause__
    assert any(re.search(message, text) for text in chain), chain


def test_unknown_keys_are_refused_with_a_suggestion():
    with pytest.raises(ConfigError, match="unknown config key cylces \\(did you mean cycles\\?\\)"):
        to_train_config(composed("+cylces=2"))
    with pytest.raises(ConfigError, match="unknown config key variant.eps"):
        to_train_config(composed("+variant.eps=0"))


def test_a_plain_mapping_is_checked_against_the_same_schema():
    cfg = OmegaConf.to_container(composed("variant=tv"))
    typed = to_train_config(cfg)
    assert typed.variant == VARIANTS["tv"]
    with pytest.raises(ConfigError, match="ppo.lr"):
        to_train_config({**cfg, "ppo": {**cfg["ppo"], "lr": "fast"}})


def test_presets_only_pick_values_of_schema_fields():
    fields = {f.name for f in dataclasses.fields(PPOConfig)}
    for path in (CONF / "ppo").glob("*.yaml"):
        assert set(OmegaConf.load(path).ppo) <= fields, path.name
