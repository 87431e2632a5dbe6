"""The docs site builds strictly (tutorial code blocks themselves run via pytest-markdown-docs)."""

import subprocess
import sys
from pathlib import Path

ROOT = Path(__file__).resolve().parent.parent


def test_mkdocs_build_strict(tmp_path):
    result = subprocess.run(
        [sys.executable, "-m", "mkdocs", "build", "--strict", "-d", str(tmp_path / "site")],
        cwd=ROOT, capture_output=True, text=True, timeout=300,
    )
    assert result.returncode == 0, result.stdout + result.stderr
    assert (tmp_path / "site" / "tutorials" / "01_first_env" / "index.html").is_file()


def test_every_tutorial_has_executable_code():
    for md in sorted((ROOT / "docs" / "tutorials").glob("*.md")):
        text = md.read_text()
        assert text.count("```python") >= 2, md.name
        assert "assert " in text, md.name
