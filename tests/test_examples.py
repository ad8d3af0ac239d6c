"""Every example scenario in examples/ validates (campaign_*.yaml are campaign files: tests/test_campaign_config.py)."""
from pathlib import Path

import pytest

from hdtsim.campaign.scenario import load_scenario

EXAMPLES = sorted(p for p in (Path(__file__).parent.parent / "examples").glob("*.yaml")
                  if not p.name.startswith("campaign_"))


@pytest.mark.parametrize("path", EXAMPLES, ids=[p.name for p in EXAMPLES])
def test_example_validates(path):
    sc = load_scenario(path)
    assert sc.name
