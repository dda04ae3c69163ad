"""conf/variant and conf/form mirror the Python tables of the spec."""

import pathlib
from dataclasses import asdict

import pytest
from omegaconf import OmegaConf

from torchrl_varcur.objectives.variants import FORMS, VARIANTS

CONF = pathlib.Path(__file__).resolve().parents[1] / "conf"


def test_one_yaml_per_variant_and_form():
    assert {p.stem for p in (CONF / "variant").glob("*.yaml")} == set(VARIANTS)
    assert {p.stem for p in (CONF / "form").glob("*.yaml")} == set(FORMS)
    assert len(VARIANTS) == 10


@pytest.mark.parametrize("name", sorted(VARIANTS))
def test_variant_yaml_matches_table(name):
    assert OmegaConf.to_container(OmegaConf.load(CONF / "variant" / f"{name}.yaml")) == asdict(
        VARIANTS[name]
    )


@pytest.mark.parametrize("name", sorted(FORMS))
def test_form_yaml_matches_table(name):
    cfg = OmegaConf.to_container(OmegaConf.load(CONF / "form" / f"{name}.yaml"))
    assert cfg.pop("name") == name
    assert cfg == asdict(FORMS[name])
