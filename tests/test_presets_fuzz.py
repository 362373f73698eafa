"""Fuzzing the preset loader (hypothesis): random TOML, deep nesting, mutated shipped presets.

Every input must end in a valid Preset or in a PresetError whose lines each name the source and a
key or the file (``src: key: rule``), bounded in number and length; never any other exception,
and within 1 s per document (hypothesis' deadline).
"""

from __future__ import annotations

import tomli_w
from hypothesis import HealthCheck, given, settings
from hypothesis import strategies as st

from handeye_core import presets
from handeye_core.params import Preset

SOURCE = "fuzz.toml"
FUZZ = settings(max_examples=40, deadline=1000, derandomize=True, database=None,
                suppress_health_check=[HealthCheck.too_slow])


def outcome(text: str) -> Preset | list[str]:
    """The loader's verdict on ``text``; fails the test on anything but Preset or PresetError."""
    try:
        return presets.loads(text, SOURCE)
    except presets.PresetError as exc:
        lines = exc.problems
        assert 1 <= len(lines) <= presets.MAX_PROBLEMS + 1, lines
        for line in lines:
            assert line.startswith(f"{SOURCE}: ") or line.startswith("… and "), line
            assert len(line) <= 4 * presets.MAX_VALUE_CHARS, line
            if line.startswith(SOURCE):
                assert line[len(SOURCE) + 2:].split(": ", 1)[0].strip(), line  # names a key
        return lines


keys = st.one_of(st.sampled_from(["controller", "x", "k0", "kO", "noise", "nosie", "sim", "dt_s",
                                  "camera", "euler_deg", "scenario", "kind", "expect", "seed"]),
                 st.text(min_size=1, max_size=8))
scalars = st.one_of(st.booleans(), st.integers(-10**6, 10**6), st.floats(allow_nan=True),
                    st.text(max_size=12))
documents = st.recursive(scalars, lambda inner: st.one_of(
    st.lists(inner, max_size=4), st.dictionaries(keys, inner, max_size=5)), max_leaves=12)


@FUZZ
@given(st.dictionaries(keys, documents, max_size=6))
def test_random_toml_documents(data):
    outcome(tomli_w.dumps(data))


@FUZZ
@given(st.text(alphabet=st.sampled_from('[]{}=.,"\'#\n abk01-'), max_size=400))
def test_random_toml_like_text(text):
    outcome(text)


@FUZZ
@given(st.integers(1, 3_000), st.lists(st.sampled_from(["[", "{a = ", "b.", "[t.", "[[u.", "c = ["]),
                                        min_size=1, max_size=4))
def test_deeply_nested_documents(depth, openers):
    pattern = "".join(openers)
    text = (pattern * depth)[: presets.MAX_BYTES - 100]
    result = outcome("v = " + text if text[0] in "[{" else text)
    assert isinstance(result, list)  # nothing this shape is a preset


SHIPPED = [presets.builtin_text(name) for name in presets.builtin_names()]


@st.composite
def mutated_presets(draw):
    lines = draw(st.sampled_from(SHIPPED)).splitlines()
    for _ in range(draw(st.integers(1, 4))):
        i = draw(st.integers(0, len(lines) - 1))
        kind = draw(st.sampled_from(["drop", "dup", "value", "key", "chars"]))
        line = lines[i]
        if kind == "drop":
            del lines[i]
        elif kind == "dup":
            lines.insert(i, line)
        elif kind == "value" and "=" in line:
            value = draw(st.one_of(st.booleans(), st.integers(-5, 10**9), st.floats(),
                                   st.text(max_size=6), st.lists(st.floats(), max_size=3)))
            lines[i] = line.split("=", 1)[0] + "= " + tomli_w.dumps({"v": value})[4:].strip()
        elif kind == "key" and "=" in line:
            key = line.split("=", 1)[0].strip()
            j = draw(st.integers(0, max(0, len(key) - 1)))
            lines[i] = key[:j] + draw(st.sampled_from("xO0_l1")) + key[j + 1:] + " =" + \
                line.split("=", 1)[1]
        else:
            j = draw(st.integers(0, len(line)))
            lines[i] = line[:j] + draw(st.text(max_size=3)) + line[j:]
        if not lines:
            lines = [""]
    return "\n".join(lines) + "\n"


@FUZZ
@given(mutated_presets())
def test_mutations_of_shipped_presets(text):
    result = outcome(text)
    if isinstance(result, Preset):  # a mutation that still validates round-trips like any preset
        assert presets.loads(presets.dumps(result)) == result
