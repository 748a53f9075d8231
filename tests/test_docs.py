"""The documents check (``scripts/check_docs.py``) passes on the repository and fails on each kind of problem."""

import importlib.util
import sys
from pathlib import Path
from types import ModuleType

import pytest

ROOT = Path(__file__).resolve().parents[1]


def load_checker() -> ModuleType:
    """``scripts/check_docs.py`` as a module (``scripts/`` is no package)."""
    spec = importlib.util.spec_from_file_location("check_docs", ROOT / "scripts" / "check_docs.py")
    assert spec is not None and spec.loader is not None
    module = importlib.util.module_from_spec(spec)
    sys.modules["check_docs"] = module
    spec.loader.exec_module(module)
    return module


check_docs = load_checker()


def repository(tmp_path: Path, readme: str, **documents: str) -> Path:
    """A small repository: ``README.md``, a ``docs/`` page per keyword, one real file to link to."""
    (tmp_path / "README.md").write_text(readme)
    (tmp_path / "docs").mkdir()
    (tmp_path / "benchmarks" / "results" / "cpu").mkdir(parents=True)
    (tmp_path / "benchmarks" / "results" / "cpu" / "table.md").write_text("| a |\n")
    for name, text in documents.items():
        (tmp_path / "docs" / f"{name}.md").write_text(text)
    return tmp_path


def test_the_repository_documents_pass() -> None:
    assert check_docs.check(ROOT) == []


def test_a_good_document_passes(tmp_path: Path) -> None:
    root = repository(
        tmp_path,
        "See [results](docs/results.md), `benchmarks/results/cpu/table.md` and `benchmarks/results/{cpu}/`.\n",
        results="```bash\npython -m sb3_clwpo.experiments table --log-folder benchmarks/results/cpu --at 250,500 \\\n"
        "    --target pistonball_5:31\n```\n[back](../README.md) and `benchmarks/results/cpu/*.md`\n",
    )
    assert check_docs.check(root) == []


def test_an_oversized_readme_fails(tmp_path: Path) -> None:
    root = repository(tmp_path, "x" * (check_docs.README_MAX_BYTES + 1))
    [problem] = check_docs.check(root)
    assert problem.startswith("README.md:") and "over the 12,000-byte limit" in problem


def test_a_broken_link_and_a_missing_path_fail(tmp_path: Path) -> None:
    root = repository(
        tmp_path,
        "[results](docs/results.md)\n",
        results="[the table](../benchmarks/results/cpu/tabel.md) and `benchmarks/results/cpu_pilot/table.md`\n"
        "and `benchmarks/results/cpu/<algo>/` (a placeholder, whose folder exists) and `world_model/kl` (a logger key)\n",
    )
    problems = check_docs.check(root)
    assert problems == [
        "docs/results.md: link to '../benchmarks/results/cpu/tabel.md', which does not exist",
        "docs/results.md: `benchmarks/results/cpu_pilot/table.md` does not exist",
    ]


def test_an_unparsable_command_fails(tmp_path: Path) -> None:
    root = repository(
        tmp_path,
        "```bash\npython -m sb3_clwpo.experiments train --algo clwpo --task pistonball_5  # trains\n"
        "python -m sb3_clwpo.experiments table --at 250 --no-such-option\n```\n"
        "and inline: `python -m sb3_clwpo.experiments sweep`\n",
    )
    problems = check_docs.check(root)
    assert len(problems) == 2
    assert "--no-such-option" in problems[0] and "unrecognized arguments" in problems[0]
    assert "experiments sweep" in problems[1] and "required" in problems[1]


@pytest.mark.parametrize("argv", [[], ["--root", str(ROOT)]])
def test_the_script_exits_0_on_the_repository(argv: list[str], capsys: pytest.CaptureFixture[str]) -> None:
    assert check_docs.main(argv) == 0
    assert "documents pass" in capsys.readouterr().out
