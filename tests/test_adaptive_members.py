"""The adaptive filler's members: one list that the docs, the ablation and the settings agree with."""

import re
import sys
from pathlib import Path

import pytest

from mocap_core.adaptive import AdaptiveFiller
from mocap_core.adaptive.members import MEMBER_NAMES, MEMBERS, members_named, members_without
from mocap_core.fillers.registry import build_filler, check_settings

ROOT = Path(__file__).resolve().parents[1]


def _members_table() -> list[str]:
    """The first column of the one table under docs/method.md's "## Members"."""
    text = (ROOT / "docs" / "method.md").read_text()
    section = text.split("\n## Members\n", 1)[1].split("\n## ", 1)[0]
    rows = [line for line in section.splitlines() if line.startswith("|")]
    names = []
    for row in rows[2:]:  # after the header and its rule
        first = re.fullmatch(r"`([^`]+)`", row.split("|")[1].strip())
        assert first, f"docs/method.md members table: {row!r} does not start with a `name`"
        names.append(first.group(1))
    return names


def _ablation():
    sys.path.insert(0, str(ROOT / "benchmarks"))
    try:
        import ablation
    finally:
        sys.path.remove(str(ROOT / "benchmarks"))
    return ablation


def test_the_docs_table_lists_the_members_in_their_order():
    assert _members_table() == list(MEMBER_NAMES)


def test_the_members_have_one_contract_and_the_gaussian_comes_first():
    assert MEMBERS[0].name == "gaussian"
    assert len(set(MEMBER_NAMES)) == len(MEMBER_NAMES)
    for member in MEMBERS:
        assert isinstance(member.name, str) and isinstance(member.needs_gaussian, bool)
        assert callable(member.estimate)


def test_the_ablation_drops_each_member_and_runs_each_alone():
    variants = _ablation().VARIANTS
    settings = {label: check_settings("adaptive", v).get("members", MEMBER_NAMES) for label, v in variants.items()}
    for name in MEMBER_NAMES[1:]:
        assert settings[f"no {name}"] == members_without(name)
        assert settings[f"{name} + self-validation alone"] == ("gaussian", name)
    for label, members in settings.items():
        assert set(members) <= set(MEMBER_NAMES), label
    assert settings["adaptive"] == MEMBER_NAMES == AdaptiveFiller().members


def test_members_are_set_as_text_through_the_parameter_channel(liu_model_small):
    filler = build_filler("adaptive", liu_model_small, {"members": "gaussian, rigid"})
    assert filler.members == ("gaussian", "rigid")
    assert [m.name for m in filler.fit().active_members()] == ["gaussian", "rigid"]
    # members run in the combination's order, whatever order they are given in
    assert [m.name for m in members_named(("rigid", "gaussian"))] == ["gaussian", "rigid"]
    filler.set_params(members="gaussian,affine")  # set_params takes the text form too
    assert [m.name for m in filler.fit().active_members()] == ["gaussian", "affine"]


@pytest.mark.parametrize(
    "members, message",
    [("gaussian,spline", "unknown member"), ("rigid,affine", "must include 'gaussian'")],
)
def test_unknown_members_or_no_gaussian_are_refused(liu_model_small, members, message):
    with pytest.raises(ValueError, match=message):
        build_filler("adaptive", liu_model_small, {"members": members}).fit()


def test_an_empty_member_list_is_refused():
    with pytest.raises(ValueError, match="comma-separated names"):
        check_settings("adaptive", {"members": " , "})
