"""The node's parameters are documented once, from their declarations: docs/node.md's table,
config/localizer.yaml and the code agree, and the README stays a page."""
import sys
from pathlib import Path

import yaml

ROOT = Path(__file__).resolve().parent.parent
sys.path.insert(0, str(ROOT / "tools"))

from parameter_table import NODE_DOC, documented_table, parameter_table  # noqa: E402

from eposenet_ros.localizer_parameters import DEFAULTS  # noqa: E402


def test_the_documented_parameter_table_is_the_generated_one():
    assert documented_table(NODE_DOC.read_text()) == parameter_table(), \
        "docs/node.md's parameter table is stale: run python tools/parameter_table.py"


def test_the_table_check_fails_on_a_stale_row():
    stale = NODE_DOC.read_text().replace("| `refine_pose` | `true` |", "| `refine_pose` | `false` |")
    assert documented_table(stale) != parameter_table()


def test_config_file_lists_every_parameter_with_its_default():
    config = yaml.safe_load((ROOT / "config" / "localizer.yaml").read_text())["/**"]["ros__parameters"]
    assert config == DEFAULTS


def test_readme_is_a_page_and_points_at_the_results_instead_of_copying_them():
    readme = (ROOT / "README.md").read_text()
    assert len(readme.encode()) <= 10_500
    assert readme.index("make demo") < readme.index("make test") < 1500
    assert "bench/RESULTS.md" in readme
