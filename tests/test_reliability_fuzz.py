"""A quick run of the loader fuzz harness (tests/fuzz/fuzz_loaders.py): ~200 inputs.

The full run (10,000 inputs) is ``python tests/fuzz/fuzz_loaders.py --count 10000``; see
tests/fuzz/README.md for its figures.
"""

import sys
from pathlib import Path

import pytest

sys.path.insert(0, str(Path(__file__).parent / "fuzz"))


def test_fuzz_loaders_quick():
    from fuzz_loaders import run_fuzz

    s = run_fuzz(200, seed=20261213, log=lambda *_: None)
    assert s["inputs"] == 200
    assert s["crashes"] == 0, (
        f"non-Real2SimError exceptions for inputs {s['crash_inputs']} "
        "(replay: python tests/fuzz/fuzz_loaders.py --seed 20261213 "
        "--only N -v)"
    )
    # the mutations reach both outcomes: some inputs still load, most are rejected
    assert s["accepted"] > 0 and s["rejected"] > s["accepted"]


@pytest.mark.slow
def test_fuzz_loaders_10000():
    from fuzz_loaders import run_fuzz

    s = run_fuzz(10000, seed=0, log=lambda *_: None)
    assert s["crashes"] == 0, s["crash_inputs"]
