"""Shared fixtures: the paper's Table 1 plant and a nominal plant file."""

import pytest
import yaml

from rest2rest.plant import TABLE1 as TABLE1_PLANT, Plant

# The analytic cases take beta = 0 (Table 1 does not give it).
TABLE1 = {**TABLE1_PLANT.as_dict(), "beta": 0.0}


@pytest.fixture
def table1() -> Plant:
    return Plant(**TABLE1)


@pytest.fixture
def plant_yaml(tmp_path):
    path = tmp_path / "plant.yaml"
    path.write_text(yaml.safe_dump(TABLE1))
    return path
