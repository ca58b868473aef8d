import warnings

import pytest

from sb3_pointcloud.arch import PAPER_ARCHS, ArchSpec


@pytest.mark.parametrize("text", PAPER_ARCHS)
def test_paper_archs_parse_and_round_trip(text):
    spec = ArchSpec.parse(text)
    assert str(spec) == text
    assert ArchSpec.parse(str(spec)) == spec


def test_parsed_fields():
    assert ArchSpec.parse("Cs256s128h8") == ArchSpec("C", (256, 128), 8)
    assert ArchSpec.parse("Ss0s0h8").blocks == ()
    assert ArchSpec.parse("Cs32h1").blocks == (32,)


@pytest.mark.parametrize(
    "text, part",
    [("Xs256h8", "'X'"), ("Cs256", "h<heads>"), ("Cs256h0", "h<heads>"), ("Cs256xh8", "'xh8'"),
     ("Ch8", "s<samples>"), ("Cs0s128h8", "s0"), ("Cs128s256h8", "grow"), ("Cs256h8s4", "'s4'"), ("", "string")],
)
def test_invalid_strings_show_grammar_and_the_offending_part(text, part):
    with pytest.raises(ValueError) as err:
        ArchSpec.parse(text)
    assert part in str(err.value)
    if text:
        assert "Cs256s128h8" in str(err.value) or "s0" in str(err.value) or "grow" in str(err.value)


def test_coverage_condition_warns_with_the_block():
    spec = ArchSpec.parse("Cs32h8")
    with pytest.warns(UserWarning, match="block 1 has 513 input points but only 32 centroids"):
        spec.check_coverage(513, 16)
    with warnings.catch_warnings():
        warnings.simplefilter("error")
        assert ArchSpec.parse("Cs256s128h8").check_coverage(513, 32) == []
