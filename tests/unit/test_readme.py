"""The README stays true: every config key and scene is documented, the CI runs its test command."""

import re
from pathlib import Path

from fibrelammps.config import SCHEMA
from fibrelammps.scenes import SCENES

ROOT = Path(__file__).resolve().parents[2]


def test_readme_lists_every_key_and_scene():
    text = (ROOT / "README.md").read_text()
    for key in SCHEMA:
        assert f"`{key}`" in text, key
    for name in SCENES:
        assert f"`{name}`" in text, name


def test_ci_runs_the_readme_test_command():
    readme = (ROOT / "README.md").read_text()
    cmd = re.search(r"Run the tests.*?```bash\n(.*?)\n```", readme, re.S).group(1).strip()
    assert cmd in (ROOT / ".ci" / "run").read_text()
