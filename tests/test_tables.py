"""The variant table is written in four places; the code's (VARIANTS) is the source of truth
and the README's, the ``from_variant`` docstring's and ``conf/config.yaml``'s are held to it."""

import pathlib
import re

from torchrl_varcur.objectives import VARIANTS, ClipPPOVarianceLoss

ROOT = pathlib.Path(__file__).resolve().parents[1]


def _coeff(v):
    return v.c_int if v.signal == "rnd" else v.variance_coeff


def test_the_from_variant_docstring_table_is_the_code_s():
    rows = {}
    for line in ClipPPOVarianceLoss.from_variant.__doc__.splitlines():
        parts = line.split()
        if parts and parts[0] in VARIANTS:
            rows[parts[0]] = parts[1:]
    assert set(rows) == set(VARIANTS)
    for name, (c2, c3, signal, division) in rows.items():
        v = VARIANTS[name]
        assert float(c2) == v.entropy_coeff, name
        assert (c3.rstrip("*") == "–" and _coeff(v) == 0) or float(c3.rstrip("*")) == _coeff(v)
        assert signal == (v.signal.value if v.signal else "–"), name
        assert division == (v.division.value if v.signal else "–"), name


def test_the_readme_table_is_the_code_s():
    text = (ROOT / "README.md").read_text()
    table = text[text.index("| variant | c2 (entropy) | c3 | signal | division |") :]
    seen = set()
    for line in table.splitlines()[2:]:
        if not line.startswith("|"):
            break
        cells = [c.strip() for c in line.strip("|").split("|")]
        names = re.findall(r"`(\w+)`", cells[0])
        divisions = [d.strip() for d in cells[4].split(",")]
        signals = {"-": None, "abs(r)": "absolute", "U(0, 1)": "noise", "True Variance": "tv"}
        signals |= {"Estimated Variance": "ev", "TD return variance": "tdv", "RND": "rnd"}
        named = next((v for k, v in signals.items() if cells[3].startswith(k)), "?")
        for i, name in enumerate(names):
            v = VARIANTS[name]
            seen.add(name)
            assert float(cells[1]) == v.entropy_coeff, name
            c3 = re.findall(r"[\d.]+", cells[2])
            assert (not c3 and _coeff(v) == 0) or float(c3[0]) == _coeff(v), name
            division = divisions[i] if len(divisions) == len(names) else divisions[0]
            assert division == (v.division.value if v.signal else "-"), name
            assert named == (v.signal.value if v.signal else None), (name, cells[3])
    assert seen == set(VARIANTS)


def test_the_config_lists_every_variant():
    line = next(
        line
        for line in (ROOT / "conf" / "config.yaml").read_text().splitlines()
        if line.strip().startswith("- variant:")
    )
    listed = set(re.findall(r"\b[a-z_]+\b", line.split("#", 1)[1])) & set(VARIANTS)
    assert listed == set(VARIANTS)
