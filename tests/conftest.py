"""Shared test data: made with the simulator itself, small enough for CI."""

import pytest

from bilateral_il.cli import main


@pytest.fixture(scope="session")
def small_write_dataset(tmp_path_factory):
    """Four demonstrations of one L at 40 and 50 mm (two each), recorded by `bil collect`."""
    out = tmp_path_factory.mktemp("data") / "l"
    assert main(["collect", "--text", "L", "--heights", "40,50", "--repetitions", "1", "--episodes-per-condition", "2",
                 "--out", str(out), "--quiet"]) == 0
    return out
