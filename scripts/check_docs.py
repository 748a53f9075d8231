"""
Check the documents a reader starts from: the README's size, the paths they name, the commands they show.

    python scripts/check_docs.py [--root .]

Fails (exit status 1, one line per problem) when

- ``README.md`` is over ``README_MAX_BYTES``;
- a relative Markdown link, or a backticked repository path (one that starts with a top-level folder or file of the
  repository, or with an entry of the document's own folder), in ``README.md``, ``CHANGELOG.md``, ``docs/*.md`` or
  ``benchmarks/results/README.md`` names a file or folder that does not exist;
- a ``python -m sb3_clwpo.experiments ...`` command that one of them shows does not parse with the CLI's own parser.

``scripts/test.sh`` runs it beside ruff and mypy.
"""

import argparse
import contextlib
import glob
import io
import re
import shlex
import sys
from collections.abc import Iterator
from pathlib import Path

README_MAX_BYTES = 12_000
DOCUMENTS = ("README.md", "CHANGELOG.md", "docs/*.md", "benchmarks/results/README.md")
# The repository's top-level entries that a path in a document may start with.
TOP_LEVEL = (
    "benchmarks",
    "docs",
    "examples",
    "sb3_clwpo",
    "scripts",
    "tests",
    "README.md",
    "CHANGELOG.md",
    "LICENSE",
    "setup.cfg",
    "pyproject.toml",
)
EXPERIMENTS = "sb3_clwpo.experiments"

LINK = re.compile(r"!?\[[^\]]*\]\(([^)\s]+)(?:\s+\"[^\"]*\")?\)")
FENCE = re.compile(r"^```[^\n]*\n(.*?)^```", flags=re.S | re.M)
INLINE_CODE = re.compile(r"`([^`\n]+)`")


def documents(root: Path) -> list[Path]:
    """The documents checked, in a fixed order; patterns that match nothing are skipped."""
    found: list[Path] = []
    for pattern in DOCUMENTS:
        found += sorted(root.glob(pattern))
    return found


def readme_size_problems(root: Path) -> list[str]:
    readme = root / "README.md"
    if not readme.exists():
        return ["README.md: missing"]
    size = readme.stat().st_size
    if size > README_MAX_BYTES:
        return [f"README.md: {size:,} bytes, over the {README_MAX_BYTES:,}-byte limit (move detail to docs/)"]
    return []


def _exists(base: Path, path: str) -> bool:
    """Whether ``path`` (relative to ``base``) names something: ``*`` globs must match, ``{a,b}`` must all exist, and
    a ``<placeholder>`` cuts the path to the folder before it."""
    path = path.split("#", 1)[0].split("::", 1)[0]  # an anchor, a pytest node id
    if "<" in path:
        path = path[: path.index("<")].rsplit("/", 1)[0]
    braces = re.search(r"\{([^}]*)\}", path)
    if braces:
        return all(
            _exists(base, path[: braces.start()] + option + path[braces.end() :]) for option in braces.group(1).split(",")
        )
    if not path:
        return True
    if "*" in path or "?" in path:
        return bool(glob.glob(str(base / path)))
    return (base / path).exists()


def _code_words(text: str) -> Iterator[str]:
    """The whitespace-separated words of the document's inline code spans (fenced blocks are left to the commands)."""
    prose = FENCE.sub("", text)
    for span in INLINE_CODE.findall(prose):
        yield from span.split()


def path_problems(root: Path, document: Path) -> list[str]:
    """Relative links and backticked repository paths in ``document`` that name nothing."""
    text = document.read_text(encoding="utf-8")
    name = document.relative_to(root).as_posix()
    problems = []
    for target in LINK.findall(FENCE.sub("", text)):
        if re.match(r"^[a-z][a-z0-9+.-]*:", target) or target.startswith("#"):
            continue  # a URL, a mailto:, an anchor on the same page
        if not _exists(document.parent, target):
            problems.append(f"{name}: link to {target!r}, which does not exist")
    local = {entry.name for entry in document.parent.iterdir()} if document.parent != root else set()
    for word in _code_words(text):
        word = word.strip(".,;:()'\"")
        if "/" not in word or "://" in word:
            continue
        first = word.split("/", 1)[0]
        if first in TOP_LEVEL:
            base = root
        elif first in local:
            base = document.parent
        else:
            continue  # not a repository path: a logger key, a path relative to some other folder, a URL
        if not _exists(base, word):
            problems.append(f"{name}: `{word}` does not exist")
    return problems


def experiment_commands(text: str) -> Iterator[str]:
    """Every ``python -m sb3_clwpo.experiments ...`` command in ``text``: from fenced blocks (joining lines continued
    with a backslash, dropping comments) and from inline code spans."""
    for block in FENCE.findall(text):
        for line in block.replace("\\\n", " ").splitlines():
            if f"-m {EXPERIMENTS} " in line:
                yield line
    for span in INLINE_CODE.findall(FENCE.sub("", text)):
        if f"-m {EXPERIMENTS} " in span:
            yield span


def parse_problem(command: str) -> str | None:
    """Why ``command`` does not parse with the experiments CLI's parser, or None when it does."""
    from sb3_clwpo.experiments.__main__ import make_parser

    try:
        words = shlex.split(command, comments=True)
    except ValueError as error:
        return f"cannot split it into words ({error})"
    words = words[words.index(EXPERIMENTS) + 1 :]
    for stop in ("|", "&&", ";", ">", ">>"):  # the shell's part of the line
        if stop in words:
            words = words[: words.index(stop)]
    stderr = io.StringIO()
    try:
        with contextlib.redirect_stderr(stderr):
            make_parser().parse_args(words)
    except SystemExit as error:
        if error.code in (0, None):
            return None  # --help
        message = stderr.getvalue().strip().splitlines()
        return message[-1] if message else f"the parser exited with {error.code}"
    return None


def command_problems(root: Path, document: Path) -> list[str]:
    name = document.relative_to(root).as_posix()
    problems = []
    for command in experiment_commands(document.read_text(encoding="utf-8")):
        problem = parse_problem(command)
        if problem is not None:
            problems.append(f"{name}: `{command.strip()}` does not parse: {problem}")
    return problems


def check(root: Path) -> list[str]:
    """Every problem found under ``root``, one line each; empty when the documents pass."""
    problems = readme_size_problems(root)
    for document in documents(root):
        problems += path_problems(root, document)
        problems += command_problems(root, document)
    return problems


def main(argv: list[str] | None = None) -> int:
    parser = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter)
    parser.add_argument("--root", type=Path, default=Path(__file__).resolve().parents[1], help="the repository root")
    args = parser.parse_args(argv)
    problems = check(args.root.resolve())
    for problem in problems:
        print(problem, file=sys.stderr)
    if problems:
        print(f"check_docs: {len(problems)} problem(s) in the documents", file=sys.stderr)
        return 1
    print(f"check_docs: {len(documents(args.root.resolve()))} documents pass")
    return 0


if __name__ == "__main__":
    sys.exit(main())
