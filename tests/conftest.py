"""Shared fixtures: the paper's Table 1 plant and a nominal plant file."""

import pytest
import yaml

from rest2rest.plant import Plant

TABLE1 = {"J1": 0.00214, "J2": 0.01129, "k": 1.585, "fc": 0.1190, "fs": 0.25, "beta": 0.0}


@pytest.fixture
def table1() -> Plant:
    return Plant(**TABLE1)


@pytest.fixture
def plant_yaml(tmp_path):
    path = tmp_path / "plant.yaml"
    path.write_text(yaml.safe_dump(TABLE1))
    return path
