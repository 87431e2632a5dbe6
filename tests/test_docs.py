"""The docs site builds strictly (tutorial code blocks themselves run via pytest-markdown-docs), it stands
alone (no citation of files outside the repository), and every result artifact is used by a page or a test."""

import subprocess
import sys
from pathlib import Path

ROOT = Path(__file__).resolve().parent.parent


def test_mkdocs_build_strict(tmp_path):
    result = subprocess.run(
        [sys.executable, "-m", "mkdocs", "build", "--strict", "-d", str(tmp_path / "site")],
        cwd=ROOT,
        capture_output=True,
        text=True,
        timeout=300,
    )
    assert result.returncode == 0, result.stdout + result.stderr
    assert (tmp_path / "site" / "tutorials" / "01_first_env" / "index.html").is_file()


def test_every_tutorial_has_executable_code():
    for md in sorted((ROOT / "docs" / "tutorials").glob("*.md")):
        text = md.read_text()
        assert text.count("```python") >= 2, md.name
        assert "assert " in text, md.name


BUNDLE_FILES = {"policy.pt", "policy.onnx", "deploy.json", "summary.json", "config.json", "student.pt", "checkpoint.pt"}
"""What every exported bundle may hold; they are referenced through the bundle's folder name."""


def _pages_and_tests() -> str:
    files = [
        *ROOT.glob("*.md"),
        *(ROOT / "docs").rglob("*.md"),
        *(ROOT / "tests").glob("*.py"),
        *(ROOT / "recipes").glob("*.py"),
        *(ROOT / "benchmarks").glob("*.py"),
    ]
    return "\n".join(f.read_text() for f in files)


def test_every_result_file_is_referenced():
    text = _pages_and_tests()
    results = ROOT / "docs" / "results"
    unreferenced = []
    for path in sorted(p for p in results.rglob("*") if p.is_file()):
        rel = path.relative_to(results)
        if rel.parts[0] == "models":
            bundle = rel.parts[1]
            inner = "/".join(rel.parts[2:])
            needed = bundle if inner in BUNDLE_FILES else f"{bundle}/{inner}"
        else:
            needed = path.name
        if needed not in text:
            unreferenced.append(str(rel))
    assert not unreferenced, unreferenced


def test_results_stay_small_and_hold_no_optimiser_state():
    import torch

    results = ROOT / "docs" / "results"
    total = sum(p.stat().st_size for p in results.rglob("*") if p.is_file())
    assert total <= 15 * 1024**2, f"docs/results holds {total / 1024**2:.1f} MiB (limit 15)"
    checkpoints = sorted(results.rglob("checkpoint.pt"))
    assert checkpoints  # the teacher's networks (critic of the student's fine-tuning, --init-from)
    for path in checkpoints:
        state = torch.load(path, map_location="cpu", weights_only=False)
        assert {"actor", "critic", "config"} <= set(state), path
        assert not {"optim", "optimizer", "history"} & set(state), path


def test_docs_stand_alone():
    """No file of the repository points at notes outside it or at the source documents by storage name."""
    result = subprocess.run(
        ["git", "grep", "-n", "-e", "shared/" + "DESIGN", "-e", "000_" + "a0322", "-e", "001_" + "4891"],
        cwd=ROOT,
        capture_output=True,
        text=True,
        check=False,
    )
    assert result.returncode == 1 and not result.stdout, result.stdout
    thesis = "Design Intelligent Controller for Quadruped Robot via Digital Twin"
    for name in ("README.md", "CITATION.cff", "docs/design.md"):
        text = (ROOT / name).read_text()
        assert thesis in text, name
        assert "not stated" in text, name  # the fields the source texts leave out are said to be unknown


def _python_blocks(text: str) -> list[str]:
    blocks, current = [], None
    for line in text.splitlines():
        if current is None and line.startswith("```python"):
            current = []
        elif current is not None and line.startswith("```"):
            blocks.append("\n".join(current))
            current = None
        elif current is not None:
            current.append(line)
    return blocks


def _repl_syntax_errors(source: str) -> list[str]:
    """Feed ``source`` line by line to an interactive console, as a paste does, compiling without running."""
    import code

    errors = []

    class Console(code.InteractiveConsole):
        def runcode(self, _code):  # compile only
            pass

        def showsyntaxerror(self, filename=None, **kwargs):
            errors.append(str(__import__("sys").exc_info()[1]))

    console = Console()
    for line in source.splitlines():
        console.push(line)
    console.push("")
    return errors


def test_repl_check_catches_a_statement_right_after_a_block():
    assert _repl_syntax_errors("for i in range(2):\n    x = i\nprint(x)")
    assert not _repl_syntax_errors("for i in range(2):\n    x = i\n\nprint(x)")


def test_tutorial_code_pastes_into_a_repl():
    pages = sorted((ROOT / "docs").rglob("*.md"))
    checked = 0
    for md in pages:
        for i, block in enumerate(_python_blocks(md.read_text())):
            errors = _repl_syntax_errors(block)
            assert not errors, f"{md.relative_to(ROOT)} block {i + 1}: {errors}"
            checked += 1
    assert checked >= 20
