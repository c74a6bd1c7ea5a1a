"""YAML as users write it (rest2rest.yamlio): numbers in scientific notation, keys given twice."""

import pytest

from rest2rest import yamlio
from rest2rest.cli import main
from rest2rest.errors import Rest2restError
from rest2rest.plant_io import load_plant


@pytest.mark.parametrize(("text", "value"), [("1e-3", 0.001), ("1.0e300", 1e300), ("-2E+2", -200.0), ("7", 7),
                                             ("0.5", 0.5), ("1e3x", "1e3x"), ("identified", "identified")])
def test_numbers_read_as_yaml_1_2_reads_them(text, value):
    read = yamlio.load(f"a: {text}\n", "x.yaml")["a"]
    assert read == value and type(read) is type(value)


def test_a_key_given_twice_is_refused_with_its_lines():
    with pytest.raises(Rest2restError, match=r"^x.yaml: not valid YAML \(line 3\): key 'k' given twice \(lines 2 and 3\)$"):
        yamlio.load("J1: 1\nk: 1.5\nk: 1.6\n", "x.yaml")


def test_numbers_makes_text_numbers_and_leaves_text():
    assert yamlio.numbers({"a": "0.7", "b": ["1e-3", "port"], "c": {"d": "true", "e": 2}}) == \
        {"a": 0.7, "b": [0.001, "port"], "c": {"d": "true", "e": 2}}


def test_a_plant_file_in_scientific_notation_loads_and_a_duplicate_key_is_one_line(tmp_path, capsys):
    good = tmp_path / "plant.yaml"
    good.write_text("J1: 2.14e-3\nJ2: 0.01129\nk: 1.585\nfc: 0.119\nfs: 0.25\nbeta: 1e-3\n")
    assert load_plant(good).beta == 0.001 and load_plant(good).J1 == 0.00214
    bad = tmp_path / "bad.yaml"
    bad.write_text(good.read_text() + "k: 1.6\n")
    code = main(["design", "--plant", str(bad), "--variant", "nonrobust", "--dt", "0.005", "--umax", "0.6", "--xf", "1",
                 "--out", str(tmp_path / "d.parquet")])
    err = capsys.readouterr().err
    assert code == 2 and err.count("\n") == 1 and "key 'k' given twice (lines 3 and 7)" in err
    assert not (tmp_path / "d.parquet").exists()
