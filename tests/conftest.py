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


def pytest_collection_modifyitems(session, config, items):
    """The suite-duration test runs last, whatever the modules' order, so the session's age is the suite's."""
    last = [item for item in items if item.name == "test_the_stated_suite_duration_is_measured"]
    items[:] = [item for item in items if item not in last] + last
