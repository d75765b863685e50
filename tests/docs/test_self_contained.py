"""The repository explains itself: no file points outside it or tells how it was made, and every pointer into
docs/ lands on a heading.

Design notes live in docs/ (docs/design.md); the paper is cited by title and arXiv id. A reference to a file
beside the checkout, to numbered sections of notes kept elsewhere, or to a tracker's issue numbers means nothing
to someone who cloned the repository, and neither does prose about the work that produced it (which session
measured what, what was asked for): the text says what the code is and does.
"""

from __future__ import annotations

import json
import re
import shutil
import subprocess
import unicodedata
from pathlib import Path

import pytest

ROOT = Path(__file__).resolve().parents[2]
# Built from pieces so that this file does not match itself.
OUTSIDE = re.compile("|".join([r"DESIGN" + r" section", r"\.\./" + r"shared", r"[Ii]ssue" + r" [0-9]"]))
# Prose about how the project was made. Words are separated by whitespace (a line break too) or, in a name such
# as test_the_..., by underscores; a letter may not touch either end.
_SEP = r"[\s_]+"
PROCESS = re.compile(
    "(?<![a-z])(?:"
    + "|".join(
        [
            rf"(?:earlier|this|that|last|previous|next|another|our|same){_SEP}session",
            rf"session's{_SEP}machine",
            rf"(?:last|this){_SEP}time(?!{_SEP}steps?(?![a-z]))",
            rf"(?:we|I){_SEP}(?:were|was){_SEP}asked",
            rf"(?:this|the){_SEP}issue",
            rf"earlier,?{_SEP}(?:(?:faster|slower){_SEP})?machine",
            rf"the{_SEP}(?:lead|helper)",
        ]
    )
    + ")(?![a-z])",
    re.IGNORECASE,
)
POINTER = re.compile(r"docs/([\w./-]+\.md)#([\w-]+)")
TEXT_SUFFIXES = {".py", ".md", ".ipynb", ".toml", ".yml", ".yaml", ".cfg", ".txt", ".tex", ""}


def repo_files() -> list[Path]:
    """Tracked and untracked-but-not-ignored files: what a clone (or the next commit) holds."""
    if shutil.which("git") is None or not (ROOT / ".git").exists():
        pytest.skip("not a git checkout")
    out = subprocess.run(
        ["git", "ls-files", "--cached", "--others", "--exclude-standard", "-z"],
        cwd=ROOT,
        capture_output=True,
        check=True,
    ).stdout.decode()
    paths = [ROOT / p for p in out.split("\0") if p]
    return [p for p in paths if p.is_file() and p.suffix in TEXT_SUFFIXES]


def slug(heading: str) -> str:
    """The anchor MkDocs' toc extension (and GitHub, for plain headings) gives a heading."""
    text = unicodedata.normalize("NFKD", heading).encode("ascii", "ignore").decode()
    text = re.sub(r"[^\w\s-]", "", text).strip().lower()
    return re.sub(r"[-\s]+", "-", text)


def anchors(page: Path) -> set[str]:
    text = re.sub(r"```.*?```", "", page.read_text(), flags=re.S)
    return {slug(m.group(1)) for m in re.finditer(r"^#{1,6}\s+(.+?)\s*#*\s*$", text, flags=re.M)}


def test_no_file_points_outside_the_repository():
    hits = []
    for path in repo_files():
        for n, line in enumerate(path.read_text(errors="replace").splitlines(), 1):
            if OUTSIDE.search(line):
                hits.append(f"{path.relative_to(ROOT)}:{n}: {line.strip()[:100]}")
    assert not hits, "references outside the repository (point into docs/ or cite the paper):\n" + "\n".join(hits)


def test_no_text_tells_how_the_project_was_made():
    hits = []
    for path in repo_files():
        if path == Path(__file__).resolve():
            continue  # the patterns themselves
        text = path.read_text(errors="replace")
        for m in PROCESS.finditer(text):
            n = text.count("\n", 0, m.start()) + 1
            hits.append(f"{path.relative_to(ROOT)}:{n}: {' '.join(m.group(0).split())!r}")
    assert not hits, "prose about how the project was made (say what it is and does):\n" + "\n".join(hits)


def test_process_prose_is_caught_across_line_breaks():
    caught = ("an earlier session's machine", "was measured last\ntime", "we were\nasked to", "def test_the_issue_x")
    for text in caught:
        assert PROCESS.search(text), text
    for text in ("one session of Python", "start_new_session=True", "at this time step", "ISSUE_KWARGS"):
        assert not PROCESS.search(text), text


def test_every_docs_anchor_exists():
    broken = []
    for path in repo_files():
        for m in POINTER.finditer(path.read_text(errors="replace")):
            page = ROOT / "docs" / m.group(1)
            if not page.is_file():
                broken.append(f"{path.relative_to(ROOT)}: docs/{m.group(1)} does not exist")
            elif m.group(2) not in anchors(page):
                broken.append(f"{path.relative_to(ROOT)}: docs/{m.group(1)} has no heading #{m.group(2)}")
    assert not broken, "\n".join(broken)


def test_every_markdown_link_resolves():
    """Relative links of the README and docs/ pages land on a file, and on a heading when they name one."""
    broken = []
    for path in [ROOT / "README.md", *sorted((ROOT / "docs").rglob("*.md"))]:
        text = re.sub(r"```.*?```", "", path.read_text(), flags=re.S)
        for m in re.finditer(r"\]\(([^)#\s]*)(?:#([\w-]+))?\)", text):
            target, anchor = m.group(1), m.group(2)
            if re.match(r"[a-z]+:", target):
                continue  # an external URL
            page = (path.parent / target).resolve() if target else path
            if not page.exists():
                broken.append(f"{path.relative_to(ROOT)}: {target} does not exist")
            elif anchor and page.suffix == ".md" and anchor not in anchors(page):
                broken.append(f"{path.relative_to(ROOT)}: {target} has no heading #{anchor}")
    assert not broken, "\n".join(broken)


def test_slug_matches_mkdocs():
    assert slug("The game") == "the-game"
    assert slug("Choices where the paper is silent") == "choices-where-the-paper-is-silent"
    assert slug("psi, Psi and `L`") == "psi-psi-and-l"


# An absolute path of the machine that wrote a file: a home, a temporary folder, a Python environment.
MACHINE_PATH = re.compile(r"(?<![\w.~-])/(?:home|Users|tmp|work|root|mnt|private|var/folders)/|site-packages")


def committed_outputs() -> list[tuple[Path, str]]:
    """Every result a clone holds, as text: data files (JSON, CSV, Markdown) and the notebooks' outputs."""
    outputs = []
    for path in repo_files() + [p for p in _tracked(".json", ".csv")]:
        if path.suffix == ".ipynb":
            cells = json.loads(path.read_text())["cells"]
            text = json.dumps([c.get("outputs", []) for c in cells if c.get("cell_type") == "code"])
        elif path.suffix in {".json", ".csv", ".md"}:
            text = path.read_text(errors="replace")
        else:
            continue
        outputs.append((path, text))
    return outputs


def _tracked(*suffixes: str) -> list[Path]:
    out = subprocess.run(["git", "ls-files", "-z"], cwd=ROOT, capture_output=True, check=True).stdout.decode()
    return [ROOT / p for p in out.split("\0") if p and Path(p).suffix in suffixes and (ROOT / p).is_file()]


def test_no_committed_result_holds_a_machines_paths():
    hits = []
    for path, text in committed_outputs():
        for m in MACHINE_PATH.finditer(text):
            hits.append(f"{path.relative_to(ROOT)}: ...{text[max(0, m.start() - 40) : m.end() + 40]!r}...")
    assert not hits, "absolute paths of a machine in committed files (write them relative):\n" + "\n".join(hits)


def test_machine_paths_are_caught():
    for text in ("/home/me/runs", '"/tmp/lsrec"', "/work/sweeps/pendulum/runs", "lib/python3.11/site-packages/x"):
        assert MACHINE_PATH.search(text), text
    for text in ("runs/pendulum/runs/Pendulum-v1", ".../lsrec", "docs/protocol.md", "https://example.org/home/"):
        assert not MACHINE_PATH.search(text), text


def test_the_readme_is_a_front_page():
    # At most a screenful or three: what the project is, the two commands, a tour, the status, pointers into docs/.
    lines = (ROOT / "README.md").read_text().splitlines()
    assert len(lines) <= 160, f"README.md has {len(lines)} lines; move detail into docs/"
