"""twin.core.yamlfile: libyaml's parser where PyYAML has it, the pure-Python one's results."""

from pathlib import Path

import pytest

from twin.core import yamlfile
from twin.core.errors import ScenarioError

ROOT = Path(__file__).resolve().parents[2]
SHIPPED = sorted(
    [
        *ROOT.glob("scenarios/*.yaml"),
        *ROOT.glob("campaigns/*.yaml"),
        *ROOT.glob("examples/**/*.yaml"),
    ]
)


_ALIAS_BOMB = "a0: &a0 [1, 1, 1, 1, 1, 1, 1, 1, 1, 1]\n" + "".join(
    f"a{i}: &a{i} [" + ", ".join([f"*a{i - 1}"] * 10) + "]\n" for i in range(1, 7)
)


def _pure_python(text: str, source: str, monkeypatch):
    with monkeypatch.context() as patch:
        patch.setattr(yamlfile, "_FastLoader", None)
        return yamlfile.parse_yaml(text, source)


@pytest.mark.skipif(yamlfile._FastLoader is None, reason="PyYAML without libyaml")
def test_libyaml_gives_the_pure_python_values_and_lines_of_every_shipped_file(monkeypatch):
    assert len(SHIPPED) > 10
    for path in SHIPPED:
        text = path.read_text(encoding="utf-8")
        data, lines = yamlfile.parse_yaml(text, str(path))
        want, want_lines = _pure_python(text, str(path), monkeypatch)
        assert repr(data) == repr(want), path
        assert lines.by_path == want_lines.by_path, path


@pytest.mark.parametrize(
    "text",
    [
        "a: 1\n  b: 2\n",  # a syntax error
        "a: [1, 2\n",  # unclosed
        "a: 1\na: 2\n",  # duplicate key
        "? [1, 2]\n: x\n",  # not a plain key
        "a: \x07\n",  # a character YAML does not allow
        "a: " + "[" * 70 + "]" * 70 + "\n",  # nested deeper than the cap
        "- " * 70 + "x\n",
        "a: " + "[" * 2000 + "]" * 2000 + "\n",  # deeper than libyaml's own cap
        _ALIAS_BOMB,  # more nodes than the cap once the aliases are expanded
    ],
)
def test_bad_yaml_says_what_the_pure_python_parser_says(text, monkeypatch):
    with pytest.raises(ScenarioError) as fast:
        yamlfile.parse_yaml(text, "bad.yaml")
    with pytest.raises(ScenarioError) as slow:
        _pure_python(text, "bad.yaml", monkeypatch)
    assert str(fast.value) == str(slow.value)


@pytest.mark.skipif(yamlfile._FastLoader is None, reason="PyYAML without libyaml")
@pytest.mark.parametrize(
    "text",
    [
        "a: 1e-3\nb: [1.5e+2, 2E5, .5e1, 1_000e-2]\nc: 1.0\nd: 3\n",  # YAML 1.2's exponent floats
        "a: &x {b: 1}\nc: *x\n",
        "a: 2001-02-03\nb: yes\nc: ~\nd: 0x1f\n",
    ],
)
def test_libyaml_gives_the_pure_python_values_and_lines(text, monkeypatch):
    data, lines = yamlfile.parse_yaml(text, "x.yaml")
    want, want_lines = _pure_python(text, "x.yaml", monkeypatch)
    assert repr(data) == repr(want)
    assert lines.by_path == want_lines.by_path


def _outcome(parse, text):
    try:
        data, lines = parse(text)
    except ScenarioError as exc:
        return ("refused", str(exc))
    return ("parsed", repr(data), lines.by_path)


@pytest.mark.parametrize(
    "text",
    [
        "a:\t1\n",  # tabs: libyaml takes some that the pure-Python parser refuses
        "a: 1\t# c\n",
        "a: x\ty\n",
        "a: !\n",  # an empty tag
        "a: |#\n  x\n",  # a comment right after a block scalar's indicator
        "---\na: 1\n",  # a document marker moves libyaml's root line
        "a: 1\n\ufeffb: 2\n",  # a byte-order mark inside the text
    ],
)
def test_a_file_means_the_same_with_and_without_libyaml(text, monkeypatch):
    fast = _outcome(lambda t: yamlfile.parse_yaml(t, "x.yaml"), text)
    slow = _outcome(lambda t: _pure_python(t, "x.yaml", monkeypatch), text)
    assert fast == slow
