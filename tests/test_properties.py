"""Property-based: random scene documents either validate or fail with one line, exit 2."""
import math

import pytest

from hypothesis import HealthCheck, given, settings
from hypothesis import strategies as st

from petsheet.errors import PetsheetError
from petsheet.model.scene import SCHEMA, dumps_toml, parse_scene

keys = {sec: list(v) for sec, v in SCHEMA.items()}
scalars = st.one_of(st.integers(-10, 10**6), st.floats(allow_nan=True, allow_infinity=True, width=64),
                    st.text(max_size=8), st.booleans(), st.lists(st.integers(), max_size=3))
names = st.one_of(st.sampled_from(sum(keys.values(), [])), st.text(min_size=1, max_size=10))


def table(sec):
    return st.dictionaries(st.one_of(st.sampled_from(keys[sec]), names), scalars, max_size=6)


documents = st.fixed_dictionaries({}, optional={
    "name": st.text(max_size=5), "terms": st.lists(st.sampled_from(["strain", "bend", "substrate", "x"]), max_size=4),
    "confinement": st.sampled_from(["none", "stamp", "glue"]), "sheet": table("sheet"),
    "physics": table("physics"), "solver": table("solver"), "output": table("output"),
})


@settings(max_examples=400, deadline=None, suppress_health_check=[HealthCheck.too_slow])
@given(documents)
def test_random_scenes_validate_or_fail_in_one_line(doc):
    try:
        text = dumps_toml(doc)
    except TypeError:
        return  # not representable as TOML by our writer: nothing to parse
    try:
        s = parse_scene(text)
    except PetsheetError as exc:
        msg = str(exc)
        assert msg and "\n" not in msg
        return
    # A valid scene is self-consistent.
    assert s.W > 0 and s.a > 0 and s.k > 0 and s.kappa >= 0 and s.K >= 0
    assert s.R > s.W
    assert (s.delta is not None) == (s.confinement == "stamp")
    # ... and the paper's definitions of its moduli and groups hold.
    assert s.Y == pytest.approx(2 * s.k / math.sqrt(3), rel=1e-12)
    assert s.B == pytest.approx(math.sqrt(3) * s.kappa / 2, rel=1e-12)
    assert s.K_sub == pytest.approx(2 * s.K / (math.sqrt(3) * s.a**2), rel=1e-12)
    if math.isfinite(s.R) and s.kappa > 0:
        assert s.epsilon == pytest.approx(s.B * s.R**2 / (s.Y * s.W**4), rel=1e-9)
    if math.isfinite(s.R) and s.K > 0:
        assert s.chi == pytest.approx(s.Y / (s.K_sub * s.R**2), rel=1e-9)


@settings(max_examples=200, deadline=None)
@given(st.text(max_size=200))
def test_random_text_validates_or_fails_in_one_line(text):
    try:
        parse_scene(text)
    except PetsheetError as exc:
        assert "\n" not in str(exc)
