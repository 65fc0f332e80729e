"""The one spec grammar (bench/spec.py): what a user types on the command line or in a preset."""

import pytest

from bench.spec import Spec, parse_spec


@pytest.mark.parametrize(
    "text, expected",
    [
        ("dlt", Spec("dlt")),
        ("markers(circle_fit=false)", Spec("markers", (), (("circle_fit", False),))),
        ("lowpass(dlt, 6)", Spec("lowpass", ("dlt", 6))),
        ('lowpass(dlt, hz=6, inner="dlt")', Spec("lowpass", ("dlt",), (("hz", 6), ("inner", "dlt")))),
        ("lowpass(seed-constraint-p1, 6)", Spec("lowpass", ("seed-constraint-p1", 6))),
        ("lowpass(lowpass(dlt, 6), 3)", Spec("lowpass", (Spec("lowpass", ("dlt", 6)), 3))),
        (
            'noisy-centroid(sigma_px=0.5, channel="id")',
            Spec("noisy-centroid", (), (("sigma_px", 0.5), ("channel", "id"))),
        ),
        ('m(k="a,b", l=[1, 2])', Spec("m", (), (("k", "a,b"), ("l", (1, 2))))),
        ("pkg.mod:Cls", Spec("pkg.mod:Cls")),
    ],
)
def test_text_parses_and_writes_back(text, expected):
    spec = parse_spec(text)
    assert spec == expected
    assert str(spec) == text
    assert parse_spec(str(spec)) == spec


def test_a_table_is_the_same_spec_as_its_text():
    assert parse_spec({"name": "markers", "circle_fit": False}) == parse_spec("markers(circle_fit=false)")
    assert parse_spec({"name": "lowpass", "args": ["dlt", 6]}) == parse_spec("lowpass(dlt, 6)")
    assert parse_spec({"name": "lowpass", "args": ["lowpass(dlt, 6)"]}) == parse_spec("lowpass(lowpass(dlt, 6))")


@pytest.mark.parametrize(
    "text, cause",
    [
        ("", "expected NAME"),
        ("a(", "expected NAME"),
        ("a(1,,2)", "empty argument"),
        ("a(k=1, 2)", "positional argument follows a keyword"),
        ("a(k=1, k=2)", "k is given twice"),
        ("a(k=foo bar)", "k: cannot read 'foo bar'"),
        ('a(k="x)', "unbalanced"),
        ("a(k=dlt)", "k: cannot read 'dlt' .*; a bare name is positional only: quote it"),
    ],
)
def test_bad_specs_name_the_cause(text, cause):
    with pytest.raises(ValueError, match=cause):
        parse_spec(text)


def test_a_table_without_a_name_is_refused():
    with pytest.raises(ValueError, match="needs name"):
        parse_spec({"circle_fit": False})
