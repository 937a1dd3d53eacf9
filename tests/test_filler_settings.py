"""Every filler of the registry documents every setting, and refuses to fill before fit."""

import ast
import inspect
import re
from fractions import Fraction

import pytest
from sklearn.exceptions import NotFittedError

from mocap_core.fillers.registry import FILLERS


def _documented(cls) -> dict[str, str]:
    """``name : type, default ...`` entries of the class docstring's numpydoc ``Parameters`` section."""
    doc = inspect.getdoc(cls) or ""
    match = re.search(r"^Parameters\n-+\n(.*?)(?:\n\S[^\n]*\n-+\n|\Z)", doc, flags=re.S | re.M)
    assert match, f"{cls.__name__}: no numpydoc Parameters section"
    return dict(re.findall(r"^(\w+) : (.+)$", match.group(1), flags=re.M))


@pytest.mark.parametrize("method", sorted(FILLERS))
def test_every_setting_is_documented_with_its_default(method):
    cls = FILLERS[method]
    documented = _documented(cls)
    params = cls().get_params(deep=False)
    assert sorted(documented) == sorted(params), method
    for name, kind in documented.items():
        assert ", default " in kind, f"{method}: {name} gives no default"
        text = kind.rsplit(", default ", 1)[1]
        default = float(Fraction(text)) if re.fullmatch(r"\d+/\d+", text) else ast.literal_eval(text)
        assert default == params[name] or default == pytest.approx(params[name]), f"{method}: {name}"


@pytest.mark.parametrize("method", sorted(FILLERS))
def test_an_unfitted_filler_refuses_to_fill(method, sample_takes):
    take = sample_takes["02_05.c3d"]
    with pytest.raises(NotFittedError):
        FILLERS[method]().fill(take)
